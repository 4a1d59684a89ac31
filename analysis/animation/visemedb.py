"""The viseme database as the synthesis reads it.

Synthesis needs, per viseme, its phoneme, the (left, right) contexts it was found in,
its 12-D target (x, y, z of P1..P4 in the head frame, mm), its relative timing (Section
3.6) and its member count; and, for the whole database, the rest positions of P1..P4 and
the TMJ centre at rest. :class:`VisemeSet` holds exactly that; :func:`load_database`
reads it from a ``visemes.json`` and :func:`from_realisations` builds it from phone
realisations grouped by viseme (simulator truth, or any labelled targets).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from analysis.errors import WorkbenchError

__all__ = ["Viseme", "VisemeSet", "DatabaseError", "load_database", "from_realisations",
           "DEFAULT_DATABASE"]

DEFAULT_DATABASE = Path(__file__).resolve().parents[2] / "resources" / "default_visemes.json"
"""The database shipped with the workbench (built on the full simulated corpus)."""

_MARKERS = ("P1", "P2", "P3", "P4")


class DatabaseError(WorkbenchError):
    """A viseme database that is missing, malformed or lacks a field synthesis needs."""


@dataclass(frozen=True)
class Viseme:
    """One context-dependent viseme.

    Attributes
    ----------
    name : str
        ``"p1"``, ``"a"``...
    phoneme : str
        IPA of the phone it belongs to (``"p"``, ``"ɾ"``...).
    target : (12,) ndarray
        x, y, z of P1..P4 in the head frame, mm.
    timing : float
        Mean relative instant of its targets in the phone interval (0 at the acoustic
        start, 1 at the end; negative before the onset, as bilabial closures).
    contexts : tuple of (str or None, str or None)
        The (left, right) neighbours it was found with (None at a word's edge).
    members : int
        Number of realisations in its cluster.
    phones : tuple of str
        Every phone it stands for (the paper's /r/ is word-initial [ɣ] and medial [ɾ]);
        ``(phoneme,)`` when not given.
    """

    name: str
    phoneme: str
    target: np.ndarray
    timing: float
    contexts: tuple[tuple[str | None, str | None], ...] = ()
    members: int = 1
    phones: tuple[str, ...] = ()

    def __post_init__(self):
        if not self.phones:
            object.__setattr__(self, "phones", (self.phoneme,))


@dataclass
class VisemeSet:
    """The visemes of one speaker, with rest positions and the TMJ centre.

    Attributes
    ----------
    visemes : dict of str to Viseme
        By name.
    rest : (4, 3) ndarray
        P1..P4 at rest (mouth closed), head frame, mm.
    tmj_centre : (3,) ndarray
        The TMJ centre at rest, C(t0).
    source : str
        Where it came from.
    """

    visemes: dict[str, Viseme]
    rest: np.ndarray
    tmj_centre: np.ndarray
    source: str = ""
    _by_phoneme: dict[str, list[Viseme]] = field(default_factory=dict, repr=False)

    def __post_init__(self):
        by: dict[str, list[Viseme]] = {}
        for v in self.visemes.values():
            for p in v.phones:
                by.setdefault(p, []).append(v)
        self._by_phoneme = by

    @property
    def phonemes(self) -> set[str]:
        """The phonemes the database holds visemes of."""
        return set(self._by_phoneme)

    def of_phoneme(self, phoneme: str) -> list[Viseme]:
        """The visemes of `phoneme` (empty when it has none)."""
        return list(self._by_phoneme.get(phoneme, ()))

    def without(self, names: Iterable[str]) -> "VisemeSet":
        """A copy without the named visemes."""
        drop = set(names)
        return VisemeSet({k: v for k, v in self.visemes.items() if k not in drop},
                         self.rest, self.tmj_centre, self.source)


def _fail(path, message: str) -> None:
    raise DatabaseError(message, path=path)


def _vector(value: Any, n: int, where: str, path) -> np.ndarray:
    if isinstance(value, Mapping):
        try:
            value = [c for m in _MARKERS for c in value[m]]
        except (KeyError, TypeError):
            _fail(path, f"{where}: expected P1..P4 each with [x, y, z]")
    try:
        a = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        _fail(path, f"{where}: expected {n} numbers, found {value!r}")
    if a.size != n or not np.all(np.isfinite(a)):
        _fail(path, f"{where}: expected {n} finite numbers, found {a.size}")
    return a


def _context(c: Any, where: str, path) -> tuple[str | None, str | None]:
    if isinstance(c, Mapping):
        c = (c.get("left"), c.get("right"))
    if not isinstance(c, (list, tuple)) or len(c) != 2 or not all(
            x is None or isinstance(x, str) for x in c):
        _fail(path, f"{where}: a context is [left, right] (strings or null), found {c!r}")
    return (c[0] or None, c[1] or None)


def _timing(value: Any, where: str, path) -> float:
    if isinstance(value, Mapping):
        value = value.get("mean", value.get("relative"))
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        _fail(path, f"{where}: the relative timing must be a number, found {value!r}")
    return float(value)


def parse_database(data: Any, *, path: str | Path | None = None) -> VisemeSet:
    """A :class:`VisemeSet` from the JSON content of a ``visemes.json``.

    Reads the fields synthesis needs: ``rest`` (P1..P4 each [x, y, z], or 12 numbers),
    ``tmj_centre`` ([x, y, z], or an object with ``centre``), and ``visemes`` (a list, or an
    object by name) whose entries hold ``name``, ``phoneme``, ``target`` (12 numbers or
    P1..P4), ``timing`` (a number or ``{"mean": ...}``), ``contexts`` (``[left, right]`` or
    ``{"left", "right"}``) and ``members`` (a count or a list).

    Raises
    ------
    DatabaseError
        Naming the first field that is missing or malformed.
    """
    if not isinstance(data, Mapping):
        _fail(path, "a viseme database is a JSON object")
    for key in ("rest", "tmj_centre", "visemes"):
        if key not in data:
            _fail(path, f"missing field {key!r}")
    rest = _vector(data["rest"], 12, "rest", path).reshape(4, 3)
    centre = data["tmj_centre"]
    if isinstance(centre, Mapping):
        centre = centre.get("centre", centre.get("position"))
    centre = _vector(centre, 3, "tmj_centre", path)
    raw = data["visemes"]
    if isinstance(raw, Mapping):
        raw = [dict(v, name=v.get("name", k)) if isinstance(v, Mapping) else v
               for k, v in raw.items()]
    if not isinstance(raw, list) or not raw:
        _fail(path, "visemes: expected a non-empty list")
    visemes: dict[str, Viseme] = {}
    for i, v in enumerate(raw):
        where = f"visemes[{i}]"
        if not isinstance(v, Mapping):
            _fail(path, f"{where}: expected an object")
        for key in ("name", "phoneme", "target", "timing"):
            if key not in v:
                _fail(path, f"{where}: missing field {key!r}")
        name, phoneme = v["name"], v["phoneme"]
        if not isinstance(name, str) or not name or not isinstance(phoneme, str) or not phoneme:
            _fail(path, f"{where}: name and phoneme must be non-empty strings")
        if name in visemes:
            _fail(path, f"{where}: viseme {name!r} appears twice")
        where = f"visemes[{i}] ({name})"
        contexts = v.get("contexts", [])
        if not isinstance(contexts, list):
            _fail(path, f"{where}.contexts: expected a list")
        phones = v.get("phones", [phoneme])
        if not isinstance(phones, list) or not all(isinstance(p, str) and p for p in phones):
            _fail(path, f"{where}.phones: expected a list of IPA labels")
        members = v.get("members", len(contexts) or 1)
        if isinstance(members, list):
            members = len(members)
        if isinstance(members, bool) or not isinstance(members, int) or members < 0:
            _fail(path, f"{where}.members: expected a count, found {members!r}")
        visemes[name] = Viseme(name=name, phoneme=phoneme,
                               target=_vector(v["target"], 12, f"{where}.target", path),
                               timing=_timing(v["timing"], f"{where}.timing", path),
                               contexts=tuple(_context(c, f"{where}.contexts", path)
                                              for c in contexts),
                               members=int(members), phones=tuple(phones))
    return VisemeSet(visemes, rest, centre, source=str(path) if path else "")


def load_database(path: str | Path | None = None) -> VisemeSet:
    """Read a viseme database (``visemes.json``); the shipped default when `path` is None.

    Raises
    ------
    DatabaseError
        A missing or unreadable file, invalid JSON, or a field that fails the schema.
    """
    path = Path(path) if path is not None else DEFAULT_DATABASE
    try:
        from analysis.visemes import database as _db  # the database module of issue 11
    except ImportError:
        _db = None
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise DatabaseError(f"cannot read the viseme database: {exc.strerror}",
                            path=path) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DatabaseError(f"not valid JSON: {exc.msg}", path=path, line=exc.lineno) from None
    validate = getattr(_db, "validate_database", None) if _db is not None else None
    if validate is not None:
        try:
            validate(data)
        except WorkbenchError as exc:
            raise DatabaseError(exc.message, path=path) from None
    return parse_database(data, path=path)


def from_realisations(realisations: Iterable[Mapping[str, Any]], *, rest: np.ndarray,
                      tmj_centre: np.ndarray, source: str = "realisations") -> VisemeSet:
    """Visemes from phone realisations labelled with their viseme.

    Each viseme's target is the mean of its members' 12-D targets, its timing the mean
    of ``(target_s - start_s) / (end_s - start_s)``, its contexts the distinct
    (left, right) pairs of its members.

    Parameters
    ----------
    realisations : iterable of mapping
        With ``phone``, ``left``, ``right``, ``viseme``, ``start_s``, ``end_s``,
        ``target_s`` and ``target`` (12 numbers), as ``truth.json`` ``realisations``.
    rest : (4, 3) ndarray
    tmj_centre : (3,) ndarray
    source : str
    """
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for r in realisations:
        groups.setdefault(r["viseme"], []).append(r)
    visemes = {}
    for name, rs in groups.items():
        phonemes = {r["phone"] for r in rs}
        phoneme = max(phonemes, key=lambda p: sum(r["phone"] == p for r in rs))
        rel = [(r["target_s"] - r["start_s"]) / max(r["end_s"] - r["start_s"], 1e-9) for r in rs]
        contexts = tuple(dict.fromkeys((r.get("left") or None, r.get("right") or None)
                                       for r in rs))
        visemes[name] = Viseme(name=name, phoneme=phoneme,
                               target=np.mean([np.asarray(r["target"], float) for r in rs], axis=0),
                               timing=float(np.mean(rel)), contexts=contexts, members=len(rs),
                               phones=tuple(sorted(phonemes, key=lambda p: p != phoneme)))
    return VisemeSet(visemes, np.asarray(rest, float).reshape(4, 3),
                     np.asarray(tmj_centre, float).reshape(3), source=source)


def to_json(db: VisemeSet) -> dict[str, Any]:
    """The fields :func:`parse_database` reads, as JSON-ready data (tests and benchmarks)."""
    return {"version": 1, "units": "mm", "frame": "head",
            "rest": {m: db.rest[i].tolist() for i, m in enumerate(_MARKERS)},
            "tmj_centre": db.tmj_centre.tolist(),
            "visemes": [{"name": v.name, "phoneme": v.phoneme, "target": v.target.tolist(),
                         "timing": {"mean": v.timing}, "members": v.members,
                         "phones": list(v.phones),
                         "contexts": [list(c) for c in v.contexts]}
                        for v in db.visemes.values()]}
