"""Files written whole or not at all."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Any, IO, Iterator

from analysis.errors import WorkbenchError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_FILE_MODE = 0o666 & ~_umask()
"""The mode an ordinary new file gets (the process's umask applied)."""


@contextlib.contextmanager
def atomic_text(path: str | Path, *, newline: str | None = None,
                encoding: str = "utf-8") -> Iterator[IO[str]]:
    """Open a text file to write that replaces `path` only when the block ends well.

    The text goes to a temporary file beside `path`, flushed to disk and renamed
    over `path` at the end of the ``with`` block; on an error it is removed and
    `path` is left as it was.

    Raises
    ------
    WorkbenchError
        When the folder of `path` does not exist.

    Examples
    --------
    >>> with atomic_text(folder / "targets.csv", newline="") as fh:  # doctest: +SKIP
    ...     csv.writer(fh).writerow(["word", "phone"])
    """
    with _atomic(path, "w", newline=newline, encoding=encoding) as fh:
        yield fh


@contextlib.contextmanager
def atomic_binary(path: str | Path) -> Iterator[IO[bytes]]:
    """:func:`atomic_text` for binary files (C3D, glTF, ...): `path` is replaced only when
    the block ends well, and left as it was on an error.

    Raises
    ------
    WorkbenchError
        When the folder of `path` does not exist.
    """
    with _atomic(path, "wb") as fh:
        yield fh


@contextlib.contextmanager
def _atomic(path: str | Path, mode: str, **open_kwargs: Any) -> Iterator[IO]:
    path = Path(path)
    if not path.parent.is_dir():
        raise WorkbenchError(f"the folder to write {path.name} in does not exist",
                             path=path.parent)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    os.chmod(tmp, _FILE_MODE)       # mkstemp makes it private; a written file is not
    try:
        with os.fdopen(fd, mode, **open_kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
