"""Sessions given by URL (``file://``, ``memory://``, ``s3://``, ...): read through fsspec
into a local copy, the results written back.

SQLite must not be written over a network file system, so a worker copies the session to
a local cache folder, runs the steps there (its ``project.sqlite`` is local), then puts
back ``project.sqlite`` and the ``export`` folder. The recorded media are inputs and never
change: a file already in the cache at the same size is not fetched again; the project and
the manifest always are.
"""

from __future__ import annotations

import hashlib
import posixpath
import tempfile
from pathlib import Path

from analysis.errors import WorkbenchError

__all__ = ["is_url", "default_cache", "local_folder", "fetch", "publish", "lock_folder",
           "read_text", "exists", "join", "list_sessions"]

_ALWAYS = ("project.sqlite", "session.json")
_NEVER = ("project.sqlite.lock", "project.sqlite-wal", "project.sqlite-shm")


def is_url(folder: str | Path) -> bool:
    """Whether `folder` is a URL (``scheme://...``) rather than a local path."""
    return isinstance(folder, str) and "://" in folder


def _fs(url: str):
    try:
        import fsspec
    except ImportError:
        raise WorkbenchError("sessions given by URL need fsspec: pip install fsspec") from None
    try:
        return fsspec.core.url_to_fs(url)
    except (ValueError, ImportError) as exc:
        raise WorkbenchError(f"cannot open {url}: {exc}") from None


def default_cache() -> Path:
    """Where the local copies go by default: ``TMPDIR/visemes-sessions``."""
    return Path(tempfile.gettempdir()) / "visemes-sessions"


def local_folder(url: str, cache: str | Path | None = None) -> Path:
    """The local copy's folder of a session URL: ``CACHE/DIGEST/NAME``, a digest of the URL
    then its last part (the session's name, which the databases cite)."""
    digest = hashlib.sha1(url.encode("utf-8")).hexdigest()[:12]
    name = posixpath.basename(url.rstrip("/")) or "session"
    return Path(cache or default_cache()) / digest / name


def lock_folder(folder: str, local: Path) -> Path:
    """The folder whose lock guards the session: the real folder of a ``file://`` URL (every
    run on any machine seeing it), else the local copy (runs sharing this cache)."""
    if is_url(folder):
        fs, path = _fs(folder)
        if getattr(fs, "protocol", None) in ("file", ("file", "local")) or \
                type(fs).__name__ == "LocalFileSystem":
            return Path(path)
        return local
    return Path(folder)


def fetch(url: str, cache: str | Path | None = None) -> Path:
    """Copy the session at `url` into its local folder (:func:`local_folder`) and return it.

    Raises
    ------
    WorkbenchError
        When the URL holds no ``session.json`` or cannot be read.
    """
    fs, root = _fs(url)
    root = root.rstrip("/")
    local = local_folder(url, cache)
    try:
        if not fs.isfile(posixpath.join(root, "session.json")):
            raise WorkbenchError(f"no session.json at {url}")
        for remote, info in fs.find(root, detail=True).items():
            rel = posixpath.relpath(remote, root)
            if rel.split("/")[0] == "export" or posixpath.basename(rel) in _NEVER or \
                    rel.endswith(".part"):
                continue
            target = local / Path(*rel.split("/"))
            if rel not in _ALWAYS and target.is_file() and \
                    target.stat().st_size == info.get("size"):
                continue
            target.parent.mkdir(parents=True, exist_ok=True)
            part = target.with_name(target.name + ".part")
            fs.get_file(remote, str(part))
            part.replace(target)
    except OSError as exc:
        raise WorkbenchError(f"cannot read the session {url}: {exc}") from None
    if not any(posixpath.basename(p) == "project.sqlite" for p in fs.ls(root, detail=False)):
        (local / "project.sqlite").unlink(missing_ok=True)  # a stale copy of a removed project
    return local


def publish(local: Path, url: str) -> None:
    """Put the local copy's ``project.sqlite`` and ``export`` folder back at `url` (each
    file written beside its place, then moved over it)."""
    fs, root = _fs(url)
    root = root.rstrip("/")
    files = [local / "project.sqlite"] if (local / "project.sqlite").is_file() else []
    if (local / "export").is_dir():
        files += sorted(p for p in (local / "export").rglob("*") if p.is_file())
    try:
        for f in files:
            dest = posixpath.join(root, *f.relative_to(local).parts)
            fs.makedirs(posixpath.dirname(dest), exist_ok=True)
            fs.put_file(str(f), dest + ".part")
            fs.mv(dest + ".part", dest)
    except OSError as exc:
        raise WorkbenchError(f"cannot write the results back to {url}: {exc}") from None


def read_text(url: str) -> str:
    """The text of the file at `url`."""
    fs, path = _fs(url)
    with fs.open(path, "rb") as fh:
        return fh.read().decode("utf-8")


def exists(url: str) -> bool:
    """Whether there is a file at `url`."""
    fs, path = _fs(url)
    return fs.isfile(path)


def join(url: str, rel: str) -> str:
    """`rel` relative to the folder URL `url` (an absolute path or a URL as it is)."""
    if is_url(rel):
        return rel
    fs, path = _fs(url)
    return fs.unstrip_protocol(posixpath.normpath(posixpath.join(path, rel)))


def list_sessions(url: str) -> list[str] | None:
    """The session folders (holding ``session.json``) in the folder at `url`, by name; None
    when `url` is not a folder."""
    fs, path = _fs(url)
    if not fs.isdir(path):
        return None
    subs = sorted(p for p in fs.ls(path, detail=False)
                  if fs.isfile(posixpath.join(p, "session.json")))
    return [fs.unstrip_protocol(p) for p in subs]
