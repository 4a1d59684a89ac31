"""Subcommands of ``visemes``: one module a step, each with ``register(subparsers)``.

A module adds its parser with ``subparsers.add_parser(NAME, help=..., description=...)``
and ``set_defaults(func=run)``; ``run(args)`` returns an exit code (or None for 0) and
raises :class:`~analysis.errors.WorkbenchError` for bad input. A command on a session
starts with :func:`open_session`.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from analysis.session.manifest import Session
    from analysis.session.store import ProjectStore


def check_output_folder(path: str | Path | None, what: str) -> None:
    """Refuse to start a command whose output file `path` (if given) has no folder to go in.

    Raises
    ------
    WorkbenchError
        "the folder to write `what` in does not exist", naming the folder.
    """
    from analysis.errors import WorkbenchError

    if path and not Path(path).parent.is_dir():
        raise WorkbenchError(f"the folder to write {what} in does not exist",
                             path=Path(path).parent)


@contextmanager
def open_session(folder: str | Path, *, writes: Mapping[str, str | Path | None] | None = None
                 ) -> Iterator[tuple[Session, ProjectStore]]:
    """The prologue of a command on a session: check, load, open its project store.

    Parameters
    ----------
    folder : str or Path
        The session folder (holding ``session.json``).
    writes : mapping of str to path, optional
        ``{what: path}`` of the files the command will write (None: not asked
        for); each one's folder must exist (:func:`check_output_folder`), before
        anything is read.

    Yields
    ------
    session : Session
    store : ProjectStore
        Open for the ``with`` block, closed after it.
    """
    from analysis.session.manifest import load_session
    from analysis.session.store import open_store

    for what, path in (writes or {}).items():
        check_output_folder(path, what)
    session = load_session(folder)
    with open_store(session) as store:
        yield session, store
