"""One writer per session across runs: an advisory lock on a file beside ``project.sqlite``.

A batch task holds the lock of its session while it runs the session's steps; a second run
(another ``visemes batch`` on the same corpus, here or on a cluster node seeing the same
folder) finds it held and skips that session, saying by whom it is held. The lock is the
operating system's (``fcntl.flock``, ``msvcrt.locking`` on Windows), so it is released
when its process ends however it ends: a crashed or killed run leaves no stale lock, and
the file left behind (naming the last holder) locks nothing.

The window takes the same lock for as long as it shows a session open for writing
(:func:`hold_session`): a batch run skips a session open in the window, and the window opens
one a batch run is writing read-only, saying so.
"""

from __future__ import annotations

import os
import socket
import threading
import time
from contextlib import contextmanager
from pathlib import Path

from analysis.errors import WorkbenchError

__all__ = ["LOCK_NAME", "SessionBusy", "SessionLock", "session_lock", "hold_session", "Hold",
           "lock_holder"]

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


class SessionLock:
    """The session's write lock as an object: :meth:`acquire` it, :meth:`release` it (or use
    it as a context manager).

    Parameters
    ----------
    folder : str or Path
        The session folder.
    who : str
        What holds it, written after the process in the lock file (``'the window'``), so
        that a run finding the session busy can say by whom.
    """

    def __init__(self, folder: str | Path, *, who: str = ""):
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self.who = who
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        """Whether this object holds the lock."""
        return self._fd is not None

    def acquire(self, wait: float = 0.0, poll: float = 0.2) -> "SessionLock":
        """Take the lock, waiting up to `wait` seconds for another holder, trying every
        `poll` seconds.

        Raises
        ------
        SessionBusy
            When another holder keeps it (after `wait`), naming it.
        WorkbenchError
            When the lock file cannot be created (a read-only folder).
        """
        if self._fd is not None:
            return self
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise WorkbenchError(f"cannot create the session's lock {self.path}: {exc}") \
                from None
        try:
            deadline = time.monotonic() + wait
            while not _try_lock(fd):
                if time.monotonic() >= deadline:
                    holder = lock_holder(self.folder) or "another process"
                    raise SessionBusy(f"another run is writing this session ({holder}): "
                                      "skipped")
                time.sleep(poll)
            me = (f"pid {os.getpid()} on {socket.gethostname()} since "
                  f"{time.strftime('%Y-%m-%d %H:%M:%S')}"
                  f"{', ' + self.who if self.who else ''}\n").encode()
            os.ftruncate(fd, 0)
            os.pwrite(fd, me, 0) if hasattr(os, "pwrite") else os.write(fd, me)
        except BaseException:
            os.close(fd)
            raise
        self._fd = fd
        return self

    def release(self) -> None:
        """Let the lock go (nothing when not held)."""
        if self._fd is not None:
            fd, self._fd = self._fd, None
            os.close(fd)  # releases the lock

    def __enter__(self) -> "SessionLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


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
    lock = SessionLock(folder).acquire(wait, poll)
    try:
        yield
    finally:
        lock.release()


_held: dict[str, list] = {}
_held_guard = threading.Lock()


class Hold:
    """This process's share of a session's lock taken by :func:`hold_session`."""

    def __init__(self, key: str):
        self._key: str | None = key

    def release(self) -> None:
        """Give this share back; the lock goes when the process's last share does."""
        if self._key is None:
            return
        key, self._key = self._key, None
        with _held_guard:
            entry = _held[key]
            entry[1] -= 1
            if entry[1] == 0:
                entry[0].release()
                del _held[key]

    def __del__(self) -> None:  # a share forgotten without release() goes with its owner
        self.release()


def hold_session(folder: str | Path, *, who: str = "") -> Hold:
    """Take the session's lock for as long as this process keeps it open (the window).

    Shared inside the process: the window opening again a session it shows already gets
    a second share of the lock it holds, not "busy". Another process (a batch run) finds
    the session busy while any share is held, and :func:`session_lock` in this process too.

    Raises
    ------
    SessionBusy
        When another holder keeps the lock, naming it.
    WorkbenchError
        When the lock file cannot be created (a read-only folder).
    """
    key = str((Path(folder) / LOCK_NAME).resolve())
    with _held_guard:
        if key in _held:
            _held[key][1] += 1
        else:
            _held[key] = [SessionLock(folder, who=who).acquire(), 1]
    return Hold(key)
