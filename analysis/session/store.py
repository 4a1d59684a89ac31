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
import sqlite3
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from analysis.errors import StoreError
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
        Open without creating or migrating anything.

    Raises
    ------
    StoreError
        When the file is not an SQLite database, is corrupt, or has a schema
        newer than this program knows.
    """

    def __init__(self, path: str | Path, *, readonly: bool = False):
        self.path = Path(path)
        self._lock = threading.RLock()
        if readonly and not self.path.exists():
            raise StoreError("project file not found", path=self.path)
        try:
            if readonly:
                uri = f"file:{self.path}?mode=ro"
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
        except sqlite3.DatabaseError as exc:
            if hasattr(self, "_conn"):
                self._conn.close()
            raise StoreError(f"not a readable project file ({exc})", path=self.path) from None

    # -- lifecycle -----------------------------------------------------------
    def close(self) -> None:
        with self._lock:
            self._conn.close()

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
        with self._lock:
            cur = self._conn.cursor()
            cur.execute("BEGIN IMMEDIATE")
            try:
                yield cur
            except BaseException:
                cur.execute("ROLLBACK")
                raise
            else:
                cur.execute("COMMIT")

    # -- documents -----------------------------------------------------------
    def put_document(self, kind: str, name: str, data: Any) -> None:
        """Store a JSON-serialisable `data` under (`kind`, `name`), replacing any previous."""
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
                   meta: dict[str, Any] | None = None) -> None:
        """Automatic 2D tracks of one view: `uv` (n_frames, n_markers, 2), `flags` (n_frames, n_markers)."""
        self.put_arrays(f"tracks/{view}", {"uv": uv, "flags": flags}, meta)

    def get_tracks(self, view: str, *, corrected: bool = True,
                   markers: tuple[str, ...] | None = None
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
        correction outside the tracked frame range is ignored too.
        """
        got = self.get_arrays(f"tracks/{view}")
        if got is None:
            return None
        arrays, meta = got
        uv = np.array(arrays["uv"], dtype=float)
        flags = np.array(arrays["flags"], dtype=np.uint8)
        if corrected:
            names = list(meta.get("markers", markers or ()))
            for c in self.corrections(view):
                if c.marker in names and 0 <= c.frame < uv.shape[0]:
                    j = names.index(c.marker)
                    uv[c.frame, j] = (c.u, c.v)
                    flags[c.frame, j] = TRACK_FLAGS["manual"] | (
                        TRACK_FLAGS["missing"] if np.isnan(c.u) else 0)
        return uv, flags, meta

    def put_segmentation(self, segmentation: dict[str, Any], name: str = "current") -> None:
        self.put_document("segmentation", name, segmentation)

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
            n_lab = self._conn.execute("SELECT count(*) FROM labels").fetchone()[0]
        if n_corr:
            out["corrections"] = [f"{n_corr} manual edits"]
        if n_lab:
            out["labels"] = [f"{n_lab} hand-placed points"]
        return out


def _nullable(x: float) -> float | None:
    x = float(x)
    return None if np.isnan(x) else x


def _nan(x: float | None) -> float:
    return float("nan") if x is None else float(x)


def open_store(session_or_path: Any, *, readonly: bool = False) -> ProjectStore:
    """Open the store of a :class:`~analysis.session.manifest.Session` or a path."""
    path = getattr(session_or_path, "project_path", session_or_path)
    return ProjectStore(path, readonly=readonly)
