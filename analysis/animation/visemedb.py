"""The viseme database as the synthesis reads it.

Synthesis needs, per viseme, its phoneme, the (left, right) contexts it was found in,
its 12-D target (x, y, z of P1..P4 in the head frame, mm), its relative timing (Section
3.6) and its member count; and, for the whole database, the rest positions of P1..P4 and
the TMJ centre at rest. :class:`VisemeSet` holds exactly that; :func:`load_database`
reads it from a ``visemes.json`` and :func:`from_realisations` builds it from phone
realisations grouped by viseme (simulator truth, or any labelled targets).
"""

from __future__ import annotations

import math

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from analysis.markers import FIDUCIALS
from analysis.visemes.database import DatabaseError

__all__ = ["Viseme", "VisemeSet", "DatabaseError", "load_database", "from_realisations",
           "DEFAULT_DATABASE"]

DEFAULT_DATABASE = Path(__file__).resolve().parents[2] / "resources" / "default_visemes.json"
"""The database shipped with the workbench (built on the full simulated corpus)."""

_MARKERS = FIDUCIALS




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
    except (TypeError, ValueError, OverflowError):     # an int beyond a float too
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
        value = value.get("relative", value.get("mean"))
    try:
        number = float(value) if isinstance(value, (int, float)) and not isinstance(
            value, bool) else math.nan
    except OverflowError:       # an int beyond a float
        number = math.inf
    if not math.isfinite(number):
        _fail(path, f"{where}: the relative timing must be a number, found {value!r}")
    return number


def parse_database(data: Any, *, path: str | Path | None = None) -> VisemeSet:
    """A :class:`VisemeSet` from the content of a ``visemes.json`` (already validated).

    Reads the fields synthesis needs (``docs/formats.md``): ``rest`` (P1..P4),
    ``tmj_centre.point``, and per viseme ``name``, ``phoneme``, ``phones``, ``target``,
    ``timing.relative``, ``contexts`` (left, right) and ``members``. Each entry of
    ``assignments`` (a vowel seen in few contexts given the nearest vocalic viseme, Section
    3.5) becomes a viseme of that vowel named ``"<viseme>/<phone>"``, with the target of the
    viseme it is assigned to and its own timing and contexts.

    Raises
    ------
    DatabaseError
        Naming the first field that is missing or malformed, or a database without a TMJ
        centre (synthesis needs it for Eqs. 2-7).
    """
    if not isinstance(data, Mapping):
        _fail(path, "a viseme database is a JSON object")
    for key in ("rest", "tmj_centre", "visemes"):
        if key not in data:
            _fail(path, f"missing field {key!r}")
    rest = _vector(data["rest"], 12, "rest", path).reshape(4, 3)
    centre = data["tmj_centre"]
    if centre is None:
        _fail(path, "tmj_centre: the database has no TMJ centre at rest, which the jaw model "
                    "(Eqs. 2-7) needs: mark or enter it ('visemes tmj') and rebuild the database")
    if isinstance(centre, Mapping):
        centre = centre.get("point", centre.get("centre"))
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
        visemes[name] = _entry(v, name, phoneme, _vector(v["target"], 12, f"{where}.target", path),
                               where, path)
    for i, a in enumerate(data.get("assignments") or []):
        where = f"assignments[{i}]"
        if not isinstance(a, Mapping) or a.get("viseme") not in visemes or not a.get("phone"):
            _fail(path, f"{where}: expected a phone and the name of a viseme of the database")
        name = f"{a['viseme']}/{a['phone']}"
        visemes[name] = _entry(dict(a, phones=[a["phone"]]), name, a["phone"],
                               visemes[a["viseme"]].target, where, path)
    return VisemeSet(visemes, rest, centre, source=str(path) if path else "")


def _entry(v: Mapping[str, Any], name: str, phoneme: str, target: np.ndarray, where: str,
           path) -> Viseme:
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
    return Viseme(name=name, phoneme=phoneme, target=target,
                  timing=_timing(v["timing"], f"{where}.timing", path),
                  contexts=tuple(_context(c, f"{where}.contexts", path) for c in contexts),
                  members=int(members), phones=tuple(phones))


def load_database(path: str | Path | None = None) -> VisemeSet:
    """Read a viseme database (``visemes.json``); the shipped default when `path` is None.

    The file is read and validated against its schema by
    :func:`analysis.visemes.database.read_database`.

    Raises
    ------
    DatabaseError
        A missing or unreadable file, invalid JSON, or a field that fails the schema.
    """
    from analysis.visemes.database import read_database

    path = Path(path) if path is not None else DEFAULT_DATABASE
    if not path.exists() and path == DEFAULT_DATABASE:
        raise DatabaseError("the shipped viseme database is missing: name one (visemes.json)",
                            path=path)
    return parse_database(read_database(path), path=path)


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


def to_dict(db: VisemeSet, *, fps: float = 50.0, source: str = "") -> dict[str, Any]:
    """A schema-valid ``visemes.json`` document of a :class:`VisemeSet` (tests, benchmarks).

    Clustering fields say that the visemes were grouped, not clustered; member ids are
    made up (``"<viseme>#<k>"``); spreads are zero.
    """
    from analysis.markers import TARGET_COLUMNS
    from analysis.visemes.database import DATABASE_VERSION, HEAD_FRAME, validate_database
    from analysis.visemes.tables import GROUP_OF, context_label

    entries = []
    for v in db.visemes.values():
        if "/" in v.name:
            continue
        n_ctx = max(len(v.contexts), 1)
        counts = [v.members // n_ctx + (1 if k < v.members % n_ctx else 0) for k in range(n_ctx)]
        contexts = [{"left": c[0], "right": c[1], "label": context_label(v.phoneme, c[0], c[1]),
                     "count": max(n, 1)} for c, n in zip(v.contexts or [(None, None)], counts)]
        entries.append({"name": v.name, "phoneme": v.phoneme, "phones": list(v.phones),
                        "group": " + ".join(dict.fromkeys(GROUP_OF.get(p, p) for p in v.phones)),
                        "contexts": contexts, "target": [float(x) for x in v.target],
                        "target_std": [0.0] * 12,
                        "timing": {"relative": float(v.timing), "std": 0.0, "n": max(v.members, 1)},
                        "members": [f"{v.name}#{k}" for k in range(max(v.members, 1))]})
    data = {"format": "visemes-database", "version": DATABASE_VERSION, "software": "visemes-workbench",
            "speaker": None,
            "sessions": [{"id": None, "folder": source or db.source or "", "fps": float(fps),
                          "words": 0, "realisations": sum(v.members for v in db.visemes.values()),
                          "targets_digest": ""}],
            "corpus": {"prompts": [], "language": "pt-br"},
            "units": {"length": "mm", "time": "s"}, "head_frame": dict(HEAD_FRAME),
            "markers": list(_MARKERS), "target_layout": list(TARGET_COLUMNS),
            "rest": dict({m: [float(x) for x in db.rest[i]] for i, m in enumerate(_MARKERS)},
                         source=source or "given"),
            "tmj_centre": {"point": [float(x) for x in db.tmj_centre], "source": "entered",
                           "error_mm": None},
            "clustering": {"method": "grouped by a given viseme label (not clustered)",
                           "k_range": [1, 1], "runs": 1, "seed": 0, "noise_mm": None,
                           "min_separation_mm": 0.0, "separation_factor": 0.0, "phonemes": {}},
            "visemes": entries, "assignments": [], "excluded": [],
            "edits": {"applied": [], "skipped": []}}
    validate_database(data)
    return data
