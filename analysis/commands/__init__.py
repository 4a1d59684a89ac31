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


#: The project's tables that hold results or a person's work (the rest: its schema, a log).
_CONTENT_TABLES = ("documents", "arrays", "corrections", "labels")


def _holds_nothing(path: Path) -> bool:
    """Whether the project file at `path` holds no result, correction or label."""
    import sqlite3

    try:
        conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    except sqlite3.Error:
        return False
    try:
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        return not any(conn.execute(f"SELECT 1 FROM {t} LIMIT 1").fetchone()   # noqa: S608
                       for t in _CONTENT_TABLES if t in tables)
    except sqlite3.Error:
        return False
    finally:
        conn.close()


@contextmanager
def project_removed_if_unused(session: Session) -> Iterator[None]:
    """Remove the session's ``project.sqlite`` if this ``with`` block made it and failed
    before anything was stored in it (nothing half-written is left behind).

    A project that existed before the block is never touched; one the block made and
    stored something in (what an interrupted track kept, to resume from) is kept.
    Enter it before the store is opened and leave it after the store is closed.
    """
    path = session.project_path
    existed = path.exists()
    try:
        yield
    except BaseException:
        if not existed and path.is_file() and _holds_nothing(path):
            for extra in ("", "-wal", "-shm", "-journal"):
                Path(f"{path}{extra}").unlink(missing_ok=True)
        raise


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
        Open for the ``with`` block, closed after it. A project file the block made is
        removed when the block fails before storing anything (:func:`project_removed_if_unused`).
    """
    from analysis.session.manifest import load_session
    from analysis.session.store import open_store

    for what, path in (writes or {}).items():
        check_output_folder(path, what)
    session = load_session(folder)
    with project_removed_if_unused(session), open_store(session) as store:
        yield session, store
