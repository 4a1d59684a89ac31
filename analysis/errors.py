"""Exceptions the command line turns into one-line messages (exit code 2)."""

from __future__ import annotations

from pathlib import Path


class WorkbenchError(ValueError):
    """A problem with the user's input: a file, a setting, a request.

    Parameters
    ----------
    message : str
        What is wrong, in words a lab technician understands.
    path : str or Path, optional
        The file the problem is in; it is prefixed to the message.
    line : int, optional
        1-based line number in `path`, where known.
    """

    def __init__(self, message: str, *, path: str | Path | None = None, line: int | None = None):
        self.message = message
        self.path = Path(path) if path is not None else None
        self.line = line
        super().__init__(str(self))

    def __str__(self) -> str:
        where = ""
        if self.path is not None:
            where = f"{self.path}"
            if self.line is not None:
                where += f":{self.line}"
            where += ": "
        return where + self.message


class ManifestError(WorkbenchError):
    """``session.json`` (or a file it names) is missing or malformed."""


class StoreError(WorkbenchError):
    """``project.sqlite`` cannot be opened, is of a newer schema, or is corrupt."""


class DamagedStoreError(StoreError):
    """``project.sqlite`` fails SQLite's integrity check: refused for computing into."""


class Cancelled(Exception):
    """A long computation was cancelled through its progress callback."""
