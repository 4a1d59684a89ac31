"""One writer per session across runs: an advisory lock on a file beside ``project.sqlite``.

A batch task holds the lock of its session while it runs the session's steps; a second run
(another ``visemes batch`` on the same corpus, here or on a cluster node seeing the same
folder) finds it held and skips that session, saying by whom it is held. The lock is the
operating system's (``fcntl.flock``, ``msvcrt.locking`` on Windows), so it is released
when its process ends however it ends: a crashed or killed run leaves no stale lock, and
the file left behind (naming the last holder) locks nothing.
"""

from __future__ import annotations

import os
import socket
import time
from contextlib import contextmanager
from pathlib import Path

from analysis.errors import WorkbenchError

__all__ = ["LOCK_NAME", "SessionBusy", "session_lock", "lock_holder"]

LOCK_NAME = "project.sqlite.lock"
"""The lock file, in the session folder."""


class SessionBusy(WorkbenchError):
    """Another process is writing this session."""


def lock_holder(folder: str | Path) -> str:
    """Who took the lock last (``pid N on HOST since TIME``), or ``''``."""
    try:
        return (Path(folder) / LOCK_NAME).read_text(encoding="utf-8").strip()
    except (OSError, UnicodeDecodeError):
        return ""


def _try_lock(fd: int) -> bool:
    try:
        import fcntl
    except ImportError:  # Windows
        import msvcrt
        try:
            msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
        except OSError:
            return False
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    return True


@contextmanager
def session_lock(folder: str | Path, *, wait: float = 0.0, poll: float = 0.2):
    """Hold the session's write lock for the block.

    Parameters
    ----------
    folder : str or Path
        The session folder.
    wait : float
        Seconds to wait for a lock held by another process (0: do not wait).
    poll : float
        Seconds between tries while waiting.

    Raises
    ------
    SessionBusy
        When another process holds the lock (after `wait`), naming it.
    WorkbenchError
        When the lock file cannot be created (a read-only folder).
    """
    path = Path(folder) / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise WorkbenchError(f"cannot create the session's lock {path}: {exc}") from None
    try:
        deadline = time.monotonic() + wait
        while not _try_lock(fd):
            if time.monotonic() >= deadline:
                holder = lock_holder(folder) or "another process"
                raise SessionBusy(f"another run is writing this session ({holder}): skipped")
            time.sleep(poll)
        me = (f"pid {os.getpid()} on {socket.gethostname()} since "
              f"{time.strftime('%Y-%m-%d %H:%M:%S')}\n").encode()
        os.ftruncate(fd, 0)
        os.pwrite(fd, me, 0) if hasattr(os, "pwrite") else os.write(fd, me)
        yield
    finally:
        os.close(fd)  # releases the lock
