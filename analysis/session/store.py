"""The project store ``project.sqlite``: everything a person or the pipeline produced.

One SQLite file per session with a versioned schema (``PRAGMA user_version``)
and forward migrations. Every write runs in one transaction, so a crash or a
``kill -9`` in the middle of a write leaves the last committed state readable.

Two generic tables carry most results: ``documents`` (JSON, e.g. calibration,
segmentation, viseme database) and ``arrays`` (numpy arrays as ``.npy``
blobs, e.g. 2D tracks, 3D trajectories). Manual work that must never be
overwritten by a re-run lives in its own tables: ``corrections`` (a person's
2D marker edits) and ``labels`` (2D positions placed by hand).

Examples
--------
>>> import tempfile, numpy as np
>>> from pathlib import Path
>>> with ProjectStore(Path(tempfile.mkdtemp()) / "project.sqlite") as store:
...     store.put_document("calibration", "left", {"P": [[1, 0, 0, 0]] * 3})
...     store.get_document("calibration", "left")["P"][0]
[1, 0, 0, 0]
"""

from __future__ import annotations

import io
import json
import os
import sqlite3
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from analysis.errors import DamagedStoreError, StoreError
from analysis.markers import TRACK_FLAGS

SCHEMA_VERSION = 1

# MIGRATIONS[v] takes a store of schema v to v + 1.
MIGRATIONS: dict[int, str] = {
    0: """
    CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
    CREATE TABLE documents (
        kind TEXT NOT NULL, name TEXT NOT NULL, data TEXT NOT NULL,
        updated REAL NOT NULL, PRIMARY KEY (kind, name));
    CREATE TABLE arrays (
        kind TEXT NOT NULL, name TEXT NOT NULL, data BLOB NOT NULL,
        meta TEXT NOT NULL DEFAULT '{}', updated REAL NOT NULL, PRIMARY KEY (kind, name));
    CREATE TABLE corrections (
        view TEXT NOT NULL, frame INTEGER NOT NULL, marker TEXT NOT NULL,
        u REAL, v REAL, updated REAL NOT NULL, PRIMARY KEY (view, frame, marker));
    CREATE TABLE labels (
        view TEXT NOT NULL, frame INTEGER NOT NULL, marker TEXT NOT NULL,
        u REAL NOT NULL, v REAL NOT NULL, source TEXT NOT NULL DEFAULT 'manual',
        updated REAL NOT NULL, PRIMARY KEY (view, marker));
    CREATE TABLE log (
        id INTEGER PRIMARY KEY AUTOINCREMENT, time REAL NOT NULL,
        step TEXT NOT NULL, message TEXT NOT NULL);
    """,
}

#: Document kinds the pipeline writes; ``visemes info`` reports them in this order.
KNOWN_KINDS = ("calibration", "tracks", "trajectories", "segmentation", "targets", "clustering",
               "viseme_edits", "visemes")


@dataclass(frozen=True)
class Correction:
    """A person's edit of one marker in one frame of one view (NaN u, v: marked absent)."""

    view: str
    frame: int
    marker: str
    u: float
    v: float


TRACK_CHUNK = 16384
"""Frames of a view's tracks per stored row (:meth:`ProjectStore.put_tracks`)."""


def _encode_array(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.asarray(array), allow_pickle=False)
    return buf.getvalue()


def _decode_array(blob: bytes) -> np.ndarray:
    return np.load(io.BytesIO(blob), allow_pickle=False)


class ProjectStore:
    """Read and write a session's ``project.sqlite``.

    Parameters
    ----------
    path : str or Path
        The database file; created (with the current schema) if absent.
    readonly : bool
        Open without creating, migrating or writing anything: needs no write access
        (in a folder that cannot be written, the file is read as it is, SQLite's
        ``immutable``: a write-ahead log left by a crashed writer is not seen).
    check : bool
        Run SQLite's ``PRAGMA quick_check`` first (it reads the whole file: about 16 ms for the tracks of a
        4806-frame session, 0.45 s per 100 MB; see
        ``benchmarks/bench_store.py``).
    damaged_ok : bool
        With `readonly`: open a store that fails the check anyway, for a look at what
        can be read (:attr:`damaged` says why).

    Raises
    ------
    DamagedStoreError
        When the file fails the integrity check (``visemes repair`` rebuilds it).
    StoreError
        When the file is not an SQLite database, has a schema newer than this
        program knows, or must be written and cannot be.
    """

    def __init__(self, path: str | Path, *, readonly: bool = False, check: bool = True,
                 damaged_ok: bool = False):
        self.path = Path(path)
        self._lock = threading.RLock()
        self.readonly = readonly
        #: Why the store failed its integrity check (opened anyway with `damaged_ok`), or None.
        self.damaged: str | None = None
        if readonly and not self.path.exists():
            raise StoreError("project file not found", path=self.path)
        if not readonly and str(path) != ":memory:" and not _writable(self.path):
            raise StoreError(_READ_ONLY_MESSAGE, path=self.path)
        try:
            if readonly:
                # a folder we cannot write holds no -shm file for us: read the file as it is
                uri = self.path.resolve().as_uri() + "?mode=ro"
                if not _writable(self.path):
                    uri += "&immutable=1"
                self._conn = sqlite3.connect(uri, uri=True, check_same_thread=False,
                                             isolation_level=None, timeout=30)
            else:
                self._conn = sqlite3.connect(self.path, check_same_thread=False,
                                             isolation_level=None, timeout=30)
            self._conn.execute("PRAGMA synchronous=FULL")
            if not readonly:
                self._conn.execute("PRAGMA journal_mode=WAL")
            version = self._conn.execute("PRAGMA user_version").fetchone()[0]
            if version > SCHEMA_VERSION:
                raise StoreError(
                    f"project schema version {version} is newer than this program "
                    f"understands ({SCHEMA_VERSION}); update the workbench", path=self.path)
            if version < SCHEMA_VERSION:
                if readonly:
                    raise StoreError(f"project schema version {version} needs migrating "
                                     f"to {SCHEMA_VERSION}; open it writable", path=self.path)
                self._migrate(version)
            self._conn.execute("SELECT count(*) FROM documents").fetchone()
            if check:
                problem = _quick_check(self._conn)
                if problem != "ok":
                    self._found_damage(problem, damaged_ok and readonly)
        except sqlite3.DatabaseError as exc:
            if "malformed" in str(exc):
                try:
                    self._found_damage(str(exc), damaged_ok and readonly)
                    return
                except StoreError:
                    self._conn.close()
                    raise
            if hasattr(self, "_conn"):
                self._conn.close()
            raise StoreError(f"not a readable project file ({exc})", path=self.path) from None
        except StoreError:
            self._conn.close()
            raise

    def _found_damage(self, problem: str, keep_open: bool) -> None:
        message = (f"the project file is damaged (SQLite: {problem.splitlines()[0]}): run "
                   f"`visemes repair {self.path.parent}` to move it aside and rebuild what can "
                   "be read; nothing is computed into it")
        if not keep_open:
            raise DamagedStoreError(message, path=self.path)
        self.damaged = message

    def check_writable(self, what: str = "this step") -> None:
        """Refuse to start a job that would write into a store that cannot take it.

        A long job (tracking a session) checks before it starts that the store is
        healthy and writable, instead of losing its work on the write at the end.

        Raises
        ------
        StoreError
            When the store is open read-only, is damaged, or cannot be written
            (read-only file or folder, a lock held by another program...).
        """
        if self.readonly:
            raise StoreError(f"the project file is open read-only: {what} needs to write "
                             "into it", path=self.path)
        if self.damaged:
            raise DamagedStoreError(self.damaged, path=self.path)
        with self._lock:
            try:
                self._conn.execute("BEGIN IMMEDIATE")
                self._conn.execute("ROLLBACK")
                problem = _quick_check(self._conn)
            except sqlite3.DatabaseError as exc:
                if "malformed" in str(exc):
                    self._found_damage(str(exc), False)
                raise StoreError(f"cannot write the project file ({exc}): {what} would "
                                 "lose its work", path=self.path) from None
        if problem != "ok":
            self._found_damage(problem, False)

    # -- lifecycle -----------------------------------------------------------
    def close(self) -> None:
        with self._lock:
            self._conn.close()
            self._closed = True

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` was called."""
        return getattr(self, "_closed", False)

    def __enter__(self) -> "ProjectStore":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def schema_version(self) -> int:
        return int(self._conn.execute("PRAGMA user_version").fetchone()[0])

    def _migrate(self, version: int) -> None:
        with self.transaction() as cur:
            for v in range(version, SCHEMA_VERSION):
                for statement in MIGRATIONS[v].split(";"):
                    if statement.strip():
                        cur.execute(statement)
            cur.execute(f"PRAGMA user_version={SCHEMA_VERSION}")
            cur.execute("INSERT OR REPLACE INTO meta VALUES ('created', ?)", (str(time.time()),))

    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Cursor]:
        """One atomic write: everything inside commits together or not at all."""
        if self.readonly:
            raise StoreError("the project file is open read-only: this change needs to write "
                             "into it", path=self.path)
        with self._lock:
            cur = self._conn.cursor()
            try:
                cur.execute("BEGIN IMMEDIATE")
            except sqlite3.DatabaseError as exc:
                raise StoreError(f"cannot write the project file ({exc})"
                                 + (": " + _READ_ONLY_MESSAGE if self.readonly
                                    or not _writable(self.path) else ""),
                                 path=self.path) from None
            try:
                yield cur
            except sqlite3.DatabaseError as exc:
                cur.execute("ROLLBACK")
                raise StoreError(f"cannot write the project file ({exc})",
                                 path=self.path) from None
            except BaseException:
                cur.execute("ROLLBACK")
                raise
            else:
                try:
                    cur.execute("COMMIT")
                except sqlite3.DatabaseError as exc:
                    cur.execute("ROLLBACK")
                    raise StoreError(f"cannot write the project file ({exc})",
                                     path=self.path) from None

    # -- documents -----------------------------------------------------------
    def put_document(self, kind: str, name: str, data: Any, *, text: str | None = None) -> None:
        """Store a JSON-serialisable `data` under (`kind`, `name`), replacing any previous.

        `text`: `data` encoded already, as ``json.dumps(data, ensure_ascii=False,
        allow_nan=True)`` gives it (e.g. by ``analysis.session.json_rows.RowsEncoder``),
        stored as it is instead of encoding `data` again.
        """
        if text is None:
            text = json.dumps(data, ensure_ascii=False, allow_nan=True)
        with self.transaction() as cur:
            cur.execute("INSERT OR REPLACE INTO documents VALUES (?, ?, ?, ?)",
                        (kind, name, text, time.time()))

    def get_document(self, kind: str, name: str, default: Any = None) -> Any:
        with self._lock:
            row = self._conn.execute("SELECT data FROM documents WHERE kind=? AND name=?",
                                     (kind, name)).fetchone()
        return default if row is None else json.loads(row[0])

    def delete_document(self, kind: str, name: str) -> None:
        with self.transaction() as cur:
            cur.execute("DELETE FROM documents WHERE kind=? AND name=?", (kind, name))

    def document_names(self, kind: str) -> list[str]:
        with self._lock:
            rows = self._conn.execute("SELECT name FROM documents WHERE kind=? ORDER BY name",
                                      (kind,)).fetchall()
        return [r[0] for r in rows]

    # -- arrays --------------------------------------------------------------
    def put_arrays(self, kind: str, arrays: dict[str, np.ndarray],
                   meta: dict[str, Any] | None = None) -> None:
        """Store several arrays of one result (e.g. ``{"uv": ..., "flags": ...}``) atomically.

        Each array is stored under name ``"<kind>/<key>"``-style key `key` of `kind`;
        `meta` (JSON) is attached to every one of them.
        """
        text = json.dumps(meta or {}, ensure_ascii=False)
        now = time.time()
        with self.transaction() as cur:
            cur.execute("DELETE FROM arrays WHERE kind=?", (kind,))
            for key, arr in arrays.items():
                cur.execute("INSERT INTO arrays VALUES (?, ?, ?, ?, ?)",
                            (kind, key, _encode_array(arr), text, now))

    def get_arrays(self, kind: str) -> tuple[dict[str, np.ndarray], dict[str, Any]] | None:
        """The arrays stored under `kind` and their metadata, or None."""
        with self._lock:
            rows = self._conn.execute("SELECT name, data, meta FROM arrays WHERE kind=?",
                                      (kind,)).fetchall()
        if not rows:
            return None
        return {r[0]: _decode_array(r[1]) for r in rows}, json.loads(rows[0][2])

    def array_kinds(self) -> list[str]:
        with self._lock:
            rows = self._conn.execute("SELECT DISTINCT kind FROM arrays ORDER BY kind").fetchall()
        return [r[0] for r in rows]

    # -- typed conveniences used by the pipeline ------------------------------
    def put_calibration(self, view: str, calibration: dict[str, Any]) -> None:
        self.put_document("calibration", view, calibration)

    def get_calibration(self, view: str) -> dict[str, Any] | None:
        return self.get_document("calibration", view)

    def put_tracks(self, view: str, uv: np.ndarray, flags: np.ndarray,
                   meta: dict[str, Any] | None = None, *, chunk: int = TRACK_CHUNK) -> None:
        """Automatic 2D tracks of one view: `uv` (n_frames, n_markers, 2), `flags` (n_frames, n_markers).

        Longer than `chunk` frames, they are stored (one transaction) in rows of `chunk`
        frames (names ``uv@<first frame>``, ``flags@<first frame>``), each encoded in
        turn, so that storing them takes a chunk's memory, not the recording's.
        """
        self.put_track_rows(view, uv.shape[0], lambda a, b: (uv[a:b], flags[a:b]), meta,
                            chunk=chunk)

    def put_track_rows(self, view: str, n_frames: int,
                       rows: Callable[[int, int], tuple[np.ndarray, np.ndarray]],
                       meta: dict[str, Any] | None = None, *, chunk: int = TRACK_CHUNK) -> None:
        """:meth:`put_tracks` of tracks read a chunk at a time: ``rows(a, b)`` gives the
        ``(uv, flags)`` of frames ``a..b - 1`` (e.g. from a
        :class:`~analysis.capture.track_file.TrackFile`), one chunk's memory at a time."""
        kind = f"tracks/{view}"
        n = int(n_frames)
        if n <= chunk:
            uv, flags = rows(0, n)
            self.put_arrays(kind, {"uv": uv, "flags": flags}, meta)
            return
        text = json.dumps(meta or {}, ensure_ascii=False)
        now = time.time()
        with self.transaction() as cur:
            cur.execute("DELETE FROM arrays WHERE kind=?", (kind,))
            for a in range(0, n, chunk):
                for key, arr in zip(("uv", "flags"), rows(a, min(n, a + chunk))):
                    cur.execute("INSERT INTO arrays VALUES (?, ?, ?, ?, ?)",
                                (kind, f"{key}@{a:09d}", _encode_array(arr), text, now))

    def _track_chunks(self, kind: str) -> tuple[dict, list[int | None]] | None:
        """The meta of a view's stored tracks and the first frame of each of its chunks
        (``[None]``: stored whole), without reading them."""
        with self._lock:
            rows = self._conn.execute("SELECT name, meta FROM arrays WHERE kind=?",
                                      (kind,)).fetchall()
        if not rows:
            return None
        names = {r[0] for r in rows}
        starts = [None] if "uv" in names else sorted(
            int(n.split("@")[1]) for n in names if n.startswith("uv@"))
        return json.loads(rows[0][1]), starts

    def _track_chunk(self, kind: str, first: int | None) -> tuple[np.ndarray, np.ndarray]:
        """The uv and flags of the chunk starting at frame `first` (None: stored whole)."""
        suffix = "" if first is None else f"@{first:09d}"
        with self._lock:
            got = dict(self._conn.execute(
                "SELECT name, data FROM arrays WHERE kind=? AND name IN (?, ?)",
                (kind, "uv" + suffix, "flags" + suffix)).fetchall())
        return _decode_array(got["uv" + suffix]), _decode_array(got["flags" + suffix])

    def _track_arrays(self, kind: str, dtype) -> tuple[np.ndarray, np.ndarray, dict] | None:
        """A view's stored tracks (`dtype` positions), its chunks (:meth:`put_tracks`)
        read one at a time into the arrays."""
        got = self._track_chunks(kind)
        if got is None:
            return None
        meta, starts = got
        if starts == [None]:
            uv, flags = self._track_chunk(kind, None)
            return np.array(uv, dtype=dtype), np.array(flags, dtype=np.uint8), meta
        last_uv, last_fl = self._track_chunk(kind, starts[-1])
        total = starts[-1] + last_uv.shape[0]
        uv = np.empty((total,) + last_uv.shape[1:], dtype=dtype)
        flags = np.empty((total,) + last_fl.shape[1:], dtype=np.uint8)
        uv[starts[-1]:], flags[starts[-1]:] = last_uv, last_fl
        del last_uv, last_fl
        for a, b in zip(starts[:-1], starts[1:]):
            uv[a:b], flags[a:b] = self._track_chunk(kind, a)
        return uv, flags, meta

    def get_tracks(self, view: str, *, corrected: bool = True,
                   markers: tuple[str, ...] | None = None, dtype=float
                   ) -> tuple[np.ndarray, np.ndarray, dict[str, Any]] | None:
        """2D tracks of one view, by session frame, with a person's corrections applied.

        Returns
        -------
        uv : (n_frames, n_markers, 2) ndarray
            Distorted pixel positions, NaN where the marker is missing.
        flags : (n_frames, n_markers) uint8 ndarray
            Bit field of :data:`analysis.markers.TRACK_FLAGS`.
        meta : dict
            As stored by the tracker; ``meta["markers"]`` names the columns.

        Corrections for a marker not in ``meta["markers"]`` are ignored; a
        correction outside the tracked frame range is ignored too. `dtype`: of `uv`
        (float32 halves a long recording's memory).
        """
        got = self._track_arrays(f"tracks/{view}", dtype)
        if got is None:
            return None
        uv, flags, meta = got
        if corrected:
            _correct(self.corrections(view), uv, flags, list(meta.get("markers", markers or ())))
        return uv, flags, meta

    def track_meta(self, view: str) -> dict[str, Any] | None:
        """The meta of a view's stored tracks (:meth:`get_tracks`), read without them."""
        with self._lock:
            row = self._conn.execute("SELECT meta FROM arrays WHERE kind=? LIMIT 1",
                                     (f"tracks/{view}",)).fetchone()
        return None if row is None else json.loads(row[0])

    def iter_tracks(self, view: str, *, corrected: bool = True,
                    markers: tuple[str, ...] | None = None, dtype=float
                    ) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        """:meth:`get_tracks` a stored chunk at a time (nothing when there are none).

        Yields
        ------
        first : int
            Session frame of the chunk's first row.
        uv, flags : ndarray
            The chunk's rows, as :meth:`get_tracks` gives them.
        """
        kind = f"tracks/{view}"
        got = self._track_chunks(kind)
        if got is None:
            return
        meta, starts = got
        names = list(meta.get("markers", markers or ()))
        fixes = self.corrections(view) if corrected else []
        for a in starts:
            uv, flags = self._track_chunk(kind, a)
            uv, flags = np.array(uv, dtype=dtype), np.array(flags, dtype=np.uint8)
            first = a or 0
            if fixes:
                _correct(fixes, uv, flags, names, first)
            yield first, uv, flags

    def put_segmentation(self, segmentation: dict[str, Any], name: str = "current", *,
                         text: str | None = None) -> None:
        """Store a segmentation's store form (`text`: it encoded already, see
        :meth:`put_document`)."""
        self.put_document("segmentation", name, segmentation, text=text)

    def get_segmentation(self, name: str = "current") -> dict[str, Any] | None:
        return self.get_document("segmentation", name)

    def put_targets(self, targets: list[dict[str, Any]]) -> None:
        self.put_document("targets", "current", targets)

    def get_targets(self) -> list[dict[str, Any]] | None:
        return self.get_document("targets", "current")

    def put_visemes(self, database: dict[str, Any]) -> None:
        self.put_document("visemes", "current", database)

    def get_visemes(self) -> dict[str, Any] | None:
        return self.get_document("visemes", "current")

    def put_clustering(self, clustering: dict[str, Any]) -> None:
        """The automatic clustering of the targets into visemes (a person's edits are apart)."""
        self.put_document("clustering", "current", clustering)

    def get_clustering(self) -> dict[str, Any] | None:
        return self.get_document("clustering", "current")

    # -- a person's viseme decisions: applied on read over the clustering -------
    def viseme_edits(self) -> list[dict[str, Any]]:
        """A person's decisions about the visemes, oldest first (never touched by a re-run)."""
        return self.get_document("viseme_edits", "current", [])

    def add_viseme_edit(self, edit: dict[str, Any]) -> None:
        """Append one decision (read and written in one transaction)."""
        with self.transaction() as cur:
            row = cur.execute("SELECT data FROM documents WHERE kind='viseme_edits' AND "
                              "name='current'").fetchone()
            edits = [] if row is None else json.loads(row[0])
            edits.append(edit)
            cur.execute("INSERT OR REPLACE INTO documents VALUES ('viseme_edits', 'current', ?, ?)",
                        (json.dumps(edits, ensure_ascii=False), time.time()))

    def pop_viseme_edit(self) -> dict[str, Any] | None:
        """Remove and return the last decision (undo); None when there is none."""
        with self.transaction() as cur:
            row = cur.execute("SELECT data FROM documents WHERE kind='viseme_edits' AND "
                              "name='current'").fetchone()
            edits = [] if row is None else json.loads(row[0])
            if not edits:
                return None
            last = edits.pop()
            cur.execute("INSERT OR REPLACE INTO documents VALUES ('viseme_edits', 'current', ?, ?)",
                        (json.dumps(edits, ensure_ascii=False), time.time()))
        return last

    # -- manual corrections and labels ----------------------------------------
    def put_correction(self, view: str, frame: int, marker: str, u: float, v: float) -> None:
        """Record a person's edit; NaN `u`, `v` mark the marker as absent in that frame."""
        with self.transaction() as cur:
            cur.execute("INSERT OR REPLACE INTO corrections VALUES (?, ?, ?, ?, ?, ?)",
                        (view, int(frame), marker, _nullable(u), _nullable(v), time.time()))

    def delete_correction(self, view: str, frame: int, marker: str) -> None:
        with self.transaction() as cur:
            cur.execute("DELETE FROM corrections WHERE view=? AND frame=? AND marker=?",
                        (view, int(frame), marker))

    def corrections(self, view: str | None = None) -> list[Correction]:
        sql = "SELECT view, frame, marker, u, v FROM corrections"
        args: tuple = ()
        if view is not None:
            sql += " WHERE view=?"
            args = (view,)
        with self._lock:
            rows = self._conn.execute(sql + " ORDER BY view, frame, marker", args).fetchall()
        return [Correction(r[0], r[1], r[2], _nan(r[3]), _nan(r[4])) for r in rows]

    def put_labels(self, view: str, frame: int, positions: dict[str, tuple[float, float]],
                   source: str = "manual") -> None:
        """Hand-placed 2D positions of markers in one frame of one view (replaces that view's)."""
        now = time.time()
        with self.transaction() as cur:
            cur.execute("DELETE FROM labels WHERE view=?", (view,))
            for marker, (u, v) in positions.items():
                cur.execute("INSERT INTO labels VALUES (?, ?, ?, ?, ?, ?, ?)",
                            (view, int(frame), marker, float(u), float(v), source, now))

    def set_label(self, view: str, frame: int, marker: str, u: float, v: float,
                  source: str = "manual") -> None:
        with self.transaction() as cur:
            cur.execute("INSERT OR REPLACE INTO labels VALUES (?, ?, ?, ?, ?, ?, ?)",
                        (view, int(frame), marker, float(u), float(v), source, time.time()))

    def labels(self, view: str) -> tuple[int | None, dict[str, tuple[float, float]]]:
        """(frame, {marker: (u, v)}) of the labels placed in `view`; (None, {}) if none."""
        with self._lock:
            rows = self._conn.execute("SELECT frame, marker, u, v FROM labels WHERE view=?",
                                      (view,)).fetchall()
        if not rows:
            return None, {}
        return int(rows[0][0]), {r[1]: (r[2], r[3]) for r in rows}

    # -- log and summary ------------------------------------------------------
    def log(self, step: str, message: str) -> None:
        with self.transaction() as cur:
            cur.execute("INSERT INTO log (time, step, message) VALUES (?, ?, ?)",
                        (time.time(), step, message))

    def history(self) -> list[tuple[float, str, str]]:
        with self._lock:
            return [tuple(r) for r in self._conn.execute(
                "SELECT time, step, message FROM log ORDER BY id").fetchall()]

    def summary(self) -> dict[str, list[str]]:
        """What has been computed: ``{kind: [names]}`` over documents and arrays."""
        out: dict[str, list[str]] = {}
        with self._lock:
            for kind, name in self._conn.execute(
                    "SELECT kind, name FROM documents ORDER BY kind, name"):
                out.setdefault(kind, []).append(name)
            for kind, name in self._conn.execute("SELECT kind, name FROM arrays ORDER BY kind, name"):
                out.setdefault(kind, []).append(name)
            n_corr = self._conn.execute("SELECT count(*) FROM corrections").fetchone()[0]
            n_auto, n_lab = self._conn.execute(
                "SELECT coalesce(sum(source = 'automatic'), 0), count(*) FROM labels"
            ).fetchone()
        if n_corr:
            out["corrections"] = [f"{n_corr} manual edits"]
        if n_lab:   # identified without labels (source 'automatic') is not placed by hand
            out["labels"] = [", ".join(f"{n} {what}" for n, what in (
                (n_lab - n_auto, "hand-placed points"), (n_auto, "identified automatically"))
                if n)]
        return out


_READ_ONLY_MESSAGE = ("writing needs write access to the project file and its folder (another "
                      "user's session?): copy the session folder to compute into it; "
                      "`visemes info` only reads")


def _correct(corrections: list[Correction], uv: np.ndarray, flags: np.ndarray,
             names: list[str], first: int = 0) -> None:
    """`corrections` applied to rows ``first..`` of a view's tracks (in place)."""
    for c in corrections:
        if c.marker in names and 0 <= c.frame - first < uv.shape[0]:
            j = names.index(c.marker)
            uv[c.frame - first, j] = (c.u, c.v)
            flags[c.frame - first, j] = TRACK_FLAGS["manual"] | (
                TRACK_FLAGS["missing"] if np.isnan(c.u) else 0)


def _quick_check(conn: sqlite3.Connection) -> str:
    """``"ok"``, or the first problem SQLite's ``quick_check`` finds."""
    rows = [r[0] for r in conn.execute("PRAGMA quick_check(3)").fetchall()]
    problems = [r for r in rows if not r.startswith("*** in database")]
    return "ok" if rows == ["ok"] else (problems or rows)[0]


def _writable(path: Path) -> bool:
    """Whether `path` (existing or to be created) and its folder can be written."""
    folder = path.parent if str(path.parent) else Path(".")
    return os.access(folder, os.W_OK | os.X_OK) and (not path.exists()
                                                      or os.access(path, os.W_OK))


def _nullable(x: float) -> float | None:
    x = float(x)
    return None if np.isnan(x) else x


def _nan(x: float | None) -> float:
    return float("nan") if x is None else float(x)


def open_store(session_or_path: Any, *, readonly: bool = False) -> ProjectStore:
    """Open the store of a :class:`~analysis.session.manifest.Session` or a path."""
    path = getattr(session_or_path, "project_path", session_or_path)
    return ProjectStore(path, readonly=readonly)


@dataclass
class RepairReport:
    """What :func:`repair_store` kept of a damaged store and what it could not read."""

    path: Path
    damaged_copy: Path
    kept: dict[str, int]        # table -> rows copied into the new store
    unreadable: dict[str, int]  # table -> rows (or pages of rows) that could not be read
    results: list[str]          # "kind/name" of the documents and arrays kept

    def lines(self) -> list[str]:
        """The report in words, one line a fact."""
        out = [f"moved the damaged file to {self.damaged_copy.name}",
               "kept: " + ", ".join(f"{n} {t}" for t, n in self.kept.items())]
        lost = {t: n for t, n in self.unreadable.items() if n}
        out.append("could not read: " + (", ".join(f"{n} {t}" for t, n in lost.items())
                                         if lost else "nothing (every row was read)"))
        kinds = sorted({r.split("/")[0] for r in self.results})
        missing = [k for k in ("calibration", "tracks", "trajectories", "segmentation",
                               "targets") if k not in kinds]
        out.append("results kept: " + (", ".join(self.results) or "none"))
        if missing:
            out.append("not in the rebuilt project (compute again if the session had them): "
                       + ", ".join(missing))
        return out


_TABLES = {"meta": "key, value", "documents": "kind, name, data, updated",
           "arrays": "kind, name, data, meta, updated",
           "corrections": "view, frame, marker, u, v, updated",
           "labels": "view, frame, marker, u, v, source, updated",
           "log": "id, time, step, message"}


def _salvage(conn: sqlite3.Connection, table: str, columns: str,
             max_failures: int = 2000) -> tuple[list[tuple], int]:
    """The rows of `table` that can be read, in rowid order, and how many reads failed."""
    rows: list[tuple] = []
    last, failed, run = 0, 0, 0
    while run < max_failures:
        try:
            for row in conn.execute(f"SELECT rowid, {columns} FROM {table} WHERE rowid > ? "
                                    "ORDER BY rowid", (last,)):
                rows.append(tuple(row[1:]))
                last, run = row[0], 0
            return rows, failed
        except sqlite3.DatabaseError:
            failed, run, last = failed + 1, run + 1, last + 1
    return rows, failed


def _valid(table: str, row: tuple) -> bool:
    try:
        if table == "documents":
            json.loads(row[2])
        elif table == "arrays":
            _decode_array(row[2])
            json.loads(row[3])
    except (ValueError, TypeError, OSError, EOFError):
        return False
    return True


def _rebuild(path: Path, dest: Path) -> tuple[dict[str, int], dict[str, int], list[str]]:
    """Copy every row of `path` that can be read into a new store at `dest`."""
    kept: dict[str, int] = {}
    unreadable: dict[str, int] = {}
    salvaged: dict[str, list[tuple]] = {}
    try:
        src = sqlite3.connect(path.resolve().as_uri() + "?mode=ro"
                              + ("" if _writable(path) else "&immutable=1"), uri=True)
    except sqlite3.DatabaseError as exc:
        raise StoreError(f"not a readable project file ({exc})", path=path) from None
    try:
        for table, columns in _TABLES.items():
            rows, failed = _salvage(src, table, columns)
            good = [r for r in rows if _valid(table, r)]
            salvaged[table] = good
            kept[table] = len(good)
            unreadable[table] = failed + len(rows) - len(good)
    finally:
        src.close()
    for extra in (dest, Path(f"{dest}-wal"), Path(f"{dest}-shm")):
        extra.unlink(missing_ok=True)
    store = ProjectStore(dest, check=False)
    try:
        with store.transaction() as cur:
            for table, rows in salvaged.items():
                if table == "meta":
                    rows = [r for r in rows if r[0] != "created"]
                for row in rows:
                    marks = ", ".join("?" * len(row))
                    cur.execute(f"INSERT OR REPLACE INTO {table} ({_TABLES[table]}) "
                                f"VALUES ({marks})", row)
            cur.execute("INSERT INTO log (time, step, message) VALUES (?, 'repair', ?)",
                        (time.time(), f"rebuilt from a damaged {path.name} "
                                      f"({sum(unreadable.values())} unreadable rows)"))
        store._conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    finally:
        store.close()
    for suffix in ("-wal", "-shm"):
        Path(f"{dest}{suffix}").unlink(missing_ok=True)
    results = [f"{r[0]}/{r[1]}" for r in salvaged["documents"]] + sorted(
        {f"{r[0]}" for r in salvaged["arrays"]})
    return kept, unreadable, results


def look_at_damaged(path: str | Path) -> ProjectStore:
    """A read-only look at a damaged store: what can be read, copied into a temporary
    store (the damaged file is only read); :attr:`ProjectStore.damaged` says why, and the
    copy is deleted when the store closes.
    """
    import shutil
    import tempfile

    path = Path(path)
    folder = Path(tempfile.mkdtemp(prefix="visemes-look-"))
    try:
        _rebuild(path, folder / path.name)
        store = ProjectStore(folder / path.name, readonly=True)
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    try:
        ProjectStore(path, readonly=True).close()
    except DamagedStoreError as exc:
        store.damaged = exc.message
    except StoreError:
        pass
    store.path = path
    close = store.close

    def close_and_clean() -> None:
        close()
        shutil.rmtree(folder, ignore_errors=True)

    store.close = close_and_clean
    return store


def repair_store(path: str | Path) -> RepairReport:
    """Rebuild a damaged ``project.sqlite`` from what can still be read.

    Every table is read row by row past the damaged pages; documents that are not
    JSON and arrays that do not decode are left out. The new store is written
    beside the old one first, then the damaged file (and its ``-wal``) is moved
    aside as ``project.sqlite.damaged-<time>`` and the new one takes its place:
    nothing is deleted.

    Raises
    ------
    StoreError
        When the file does not exist, or its folder cannot be written.
    """
    path = Path(path)
    if not path.is_file():
        raise StoreError("project file not found", path=path)
    if not _writable(path):
        raise StoreError("repairing " + _READ_ONLY_MESSAGE, path=path)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    fresh = path.with_name(f".{path.name}.rebuilt-{stamp}")
    kept, unreadable, results = _rebuild(path, fresh)
    damaged = path.with_name(f"{path.name}.damaged-{stamp}")
    os.replace(path, damaged)
    for suffix in ("-wal", "-shm"):
        side = Path(f"{path}{suffix}")
        if side.exists():
            os.replace(side, Path(f"{damaged}{suffix}"))
    os.replace(fresh, path)
    return RepairReport(path, damaged, kept, unreadable, results)
