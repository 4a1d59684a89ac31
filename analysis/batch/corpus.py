"""The corpus manifest: which sessions, and whose (``docs/formats.md``, "Corpus manifest")."""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

from analysis.batch import remote
from analysis.errors import ManifestError, WorkbenchError

__all__ = ["CorpusEntry", "Corpus", "load_corpus"]


@dataclass(frozen=True)
class CorpusEntry:
    """One session of the corpus.

    Attributes
    ----------
    name : str
        Unique name of the session in the corpus (its folder's name, made unique).
    folder : Path or str
        The session folder (holding ``session.json``), or its URL (a str,
        ``scheme://...``: read through fsspec, :mod:`analysis.batch.remote`).
    speaker : str
        The speaker id; sessions of one speaker make one database.
    """

    name: str
    folder: Path | str
    speaker: str


@dataclass(frozen=True)
class Corpus:
    """The sessions of a corpus, and where its results go by default."""

    entries: tuple[CorpusEntry, ...]
    root: Path

    def speakers(self) -> dict[str, list[CorpusEntry]]:
        """The entries of each speaker, in corpus order."""
        out: dict[str, list[CorpusEntry]] = {}
        for e in self.entries:
            out.setdefault(e.speaker, []).append(e)
        return out


def _speaker_of(folder: Path | str) -> str | None:
    try:
        text = (remote.read_text(remote.join(folder, "session.json")) if remote.is_url(folder)
                else (folder / "session.json").read_text(encoding="utf-8"))
        data = json.loads(text)
    except (OSError, ValueError, WorkbenchError):
        return None
    speaker = data.get("speaker") if isinstance(data, dict) else None
    return str(speaker) if speaker not in (None, "") else None


def _unique(names: list[str]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for n in names:
        seen[n] = seen.get(n, 0) + 1
        out.append(n if seen[n] == 1 else f"{n}-{seen[n]}")
    return out


def _entries(rows: list[tuple[str, str | None]], base: Path | str,
             path: Path | str) -> tuple[CorpusEntry, ...]:
    folders: list[Path | str] = []
    speakers = []
    for i, (folder, speaker) in enumerate(rows, 1):
        if not str(folder).strip():
            raise ManifestError(f"session {i} has no folder", path=path)
        if remote.is_url(folder) or remote.is_url(base):
            url = remote.join(base, folder) if remote.is_url(base) else folder
            if not remote.exists(remote.join(url, "session.json")):
                raise ManifestError(f"session {i}: no session.json at {url}", path=path)
            f: Path | str = url.rstrip("/")
        else:
            f = Path(folder)
            f = f if f.is_absolute() else base / f
            if not (f / "session.json").is_file():
                raise ManifestError(f"session {i}: no session.json in {f}", path=path)
            f = f.resolve()
        folders.append(f)
        speakers.append(speaker or _speaker_of(f) or "unknown")
    if not folders:
        raise ManifestError("the corpus lists no session", path=path)
    names = _unique([f.rsplit("/", 1)[-1] if isinstance(f, str) else f.name for f in folders])
    return tuple(CorpusEntry(n, f, s) for n, f, s in zip(names, folders, speakers))


def load_corpus(path: str | Path) -> Corpus:
    """Read a corpus: a folder of session folders, or a ``.json`` / ``.csv`` manifest.

    A folder: every sub-folder holding a ``session.json``, in name order, each session's
    speaker its ``session.json`` ``"speaker"`` (``"unknown"`` when it has none). A JSON
    file: ``{"sessions": [{"folder": ..., "speaker": ...}, ...]}`` (or just the list; a
    plain string is a folder). A CSV file: columns ``folder`` and ``speaker`` (optional).
    Relative folders are relative to the manifest's folder. The corpus, and any session of a
    manifest, may be a URL that fsspec reads (``file://``, ``memory://``, ``s3://``...); the
    results of a corpus given by URL go to the working folder by default (its ``root``).

    Raises
    ------
    ManifestError
        When the corpus cannot be read, lists no session, or names a folder that is not a
        session.
    """
    if remote.is_url(str(path)):
        return _load_url(str(path))
    path = Path(path)
    if path.is_dir():
        if (path / "session.json").is_file():
            raise ManifestError("this is one session, not a corpus (give the folder that "
                                "holds the session folders)", path=path)
        subs = sorted(p for p in path.iterdir() if (p / "session.json").is_file())
        return Corpus(_entries([(str(p), None) for p in subs], path, path), path.resolve())
    if not path.is_file():
        raise ManifestError("no such corpus (a folder of sessions, corpus.json or corpus.csv)",
                            path=path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ManifestError(f"the corpus cannot be read: {exc}", path=path) from None
    return Corpus(_entries(_rows(text, path.suffix.lower(), path), path.parent, path),
                  path.parent.resolve())


def _load_url(url: str) -> Corpus:
    url = url.rstrip("/")
    try:
        subs = remote.list_sessions(url)
        if subs is not None:
            if remote.exists(remote.join(url, "session.json")):
                raise ManifestError("this is one session, not a corpus", path=url)
            return Corpus(_entries([(s, None) for s in subs], url, url), Path.cwd())
        if not remote.exists(url):
            raise ManifestError("no such corpus (a folder of sessions, corpus.json or "
                                "corpus.csv)", path=url)
        text = remote.read_text(url)
    except (OSError, UnicodeDecodeError, WorkbenchError) as exc:
        if isinstance(exc, ManifestError):
            raise
        raise ManifestError(f"the corpus cannot be read: {exc}", path=url) from None
    base = url.rsplit("/", 1)[0]
    return Corpus(_entries(_rows(text, "." + url.rsplit(".", 1)[-1].lower(), url), base, url),
                  Path.cwd())


def _rows(text: str, suffix: str, path: Path | str) -> list[tuple[str, str | None]]:
    rows: list[tuple[str, str | None]] = []
    if suffix == ".json":
        try:
            data = json.loads(text)
        except ValueError as exc:
            raise ManifestError(f"not JSON: {exc}", path=path) from None
        items = data.get("sessions") if isinstance(data, dict) else data
        if not isinstance(items, list):
            raise ManifestError("expected {\"sessions\": [...]} or a list", path=path)
        for i, item in enumerate(items, 1):
            if isinstance(item, str):
                rows.append((item, None))
            elif isinstance(item, dict) and isinstance(item.get("folder"), str):
                sp = item.get("speaker")
                rows.append((item["folder"], None if sp in (None, "") else str(sp)))
            else:
                raise ManifestError(f"session {i}: expected a folder or "
                                    "{\"folder\": ..., \"speaker\": ...}", path=path)
    elif suffix == ".csv":
        reader = csv.DictReader(text.splitlines())
        if not reader.fieldnames or "folder" not in reader.fieldnames:
            raise ManifestError("the CSV needs a 'folder' column (and optionally 'speaker')",
                                path=path)
        for row in reader:
            rows.append(((row.get("folder") or "").strip(),
                         (row.get("speaker") or "").strip() or None))
    else:
        raise ManifestError("a corpus file is .json or .csv", path=path)
    return rows
