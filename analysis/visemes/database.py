"""The viseme database ``visemes.json``: what synthesis reads (Sections 3.4-3.6).

One JSON document per speaker, versioned, with a JSON Schema
(``resources/visemes.schema.json``) that every read and every write is validated
against (:func:`validate_database`): a file that does not conform is refused with
the JSON path of the first field at fault (``$.visemes[3].target: ...``). The
fields are described in ``docs/formats.md``. It is written indented, keys sorted,
so that a person can read it and a version control system can diff it.

:func:`build_database` assembles it from realisations and their visemes (the
clustering with a person's edits applied); :func:`table_rows` gives it in the form
of the paper's Tables 1 and 2 (viseme, contexts), which :func:`format_table` prints
and :func:`write_table_csv` writes.
"""

from __future__ import annotations

import csv
import json
from collections import Counter
from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from analysis.errors import WorkbenchError
from analysis.markers import FIDUCIALS, TARGET_COLUMNS
from analysis.session.files import atomic_text

__all__ = ["DATABASE_VERSION", "SCHEMA_PATH", "DatabaseError", "validate_database",
           "read_database", "write_database", "build_database", "table_rows", "format_table",
           "write_table_csv", "TABLE_COLUMNS", "HEAD_FRAME"]

DATABASE_VERSION = 1
SCHEMA_PATH = Path(__file__).resolve().parents[2] / "resources" / "visemes.schema.json"

HEAD_FRAME = {"x": "lateral, positive towards the speaker's left",
              "y": "up", "z": "forward, out of the face",
              "origin": "the helmet frame in which helmet.json gives R1..R15"}

TABLE_COLUMNS = ("table", "viseme", "phoneme", "contexts", "members", "relative_instant",
                 "relative_std")
"""Columns of the table CSV (:func:`write_table_csv`)."""


class DatabaseError(WorkbenchError):
    """A viseme database that does not conform to its schema, or cannot be read."""


@lru_cache(maxsize=1)
def _validator():
    import jsonschema

    schema = json.loads(SCHEMA_PATH.read_text(encoding="utf-8"))
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def validate_database(data: Any, *, path: str | Path | None = None) -> None:
    """Check `data` against ``resources/visemes.schema.json``.

    Raises
    ------
    DatabaseError
        Naming the JSON path of the first field at fault and what is wrong with it,
        e.g. ``$.visemes[0].target: [1, 2] is too short``.

    Examples
    --------
    >>> try:
    ...     validate_database({"format": "visemes-database", "version": 2})
    ... except DatabaseError as exc:
    ...     print(exc)
    $.version: 1 was expected
    """
    import jsonschema

    errors = list(_validator().iter_errors(data))
    if not errors:
        return
    # a file of another version is refused for that, before any of its fields
    version = [e for e in errors if list(e.absolute_path) == ["version"]]
    error = version[0] if version else jsonschema.exceptions.best_match(errors)
    while error.validator == "oneOf" and error.context:
        error = max(error.context, key=lambda e: len(e.absolute_path))
    message = error.message
    raise DatabaseError(f"{error.json_path}: {message}", path=path)


def read_database(path: str | Path) -> dict[str, Any]:
    """Read and validate a ``visemes.json``.

    Raises
    ------
    DatabaseError
        When the file cannot be read, is not JSON, or does not conform (the field named).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise DatabaseError(f"cannot read the viseme database: {exc.strerror}", path=path) from None
    except UnicodeDecodeError as exc:
        raise DatabaseError(f"not UTF-8 text (byte {exc.start}): a viseme database is UTF-8 "
                            "JSON", path=path) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DatabaseError(f"not valid JSON: {exc.msg}", path=path, line=exc.lineno) from None
    validate_database(data, path=path)
    return data


def dumps(data: dict[str, Any]) -> str:
    """The text of a database: indented, keys sorted, UTF-8 symbols as they are."""
    return json.dumps(data, indent=1, sort_keys=True, ensure_ascii=False, allow_nan=False) + "\n"


def write_database(path: str | Path, data: dict[str, Any]) -> Path:
    """Validate `data` and write it to `path` atomically (nothing written when invalid)."""
    path = Path(path)
    validate_database(data)
    with atomic_text(path) as fh:
        fh.write(dumps(data))
    return path


def _r(values, digits: int = 4) -> list[float]:
    return [round(float(v), digits) for v in np.asarray(values, dtype=float).ravel()]


def _contexts(members: Sequence[Any]) -> list[dict[str, Any]]:
    from analysis.visemes.clustering import context_key
    from analysis.visemes.tables import context_label

    counts = Counter((m.phone, m.left, m.right) for m in members)
    rows = [{"left": left, "right": right, "label": context_label(phone, left, right),
             "count": n} for (phone, left, right), n in counts.items()]
    return sorted(rows, key=lambda c: (context_key(c["left"], c["right"]), c["label"]))


def _timing(members: Sequence[Any]) -> dict[str, Any]:
    from analysis.visemes.timing import relative_instants, viseme_timing

    rel = relative_instants([m.target_s for m in members], [m.start_s for m in members],
                            [m.end_s for m in members])
    return viseme_timing(rel).to_dict()


def _group(phones: Sequence[str]) -> str:
    from analysis.visemes.tables import GROUP_OF

    groups = list(dict.fromkeys(GROUP_OF.get(p, p) for p in phones))
    return " + ".join(groups)


def build_database(clustering: dict[str, Any], visemes, realisations: Sequence[Any], *,
                   sessions: Sequence[dict[str, Any]], speaker: str | None,
                   corpus: dict[str, Any], rest: dict[str, Any],
                   tmj_centre: dict[str, Any] | None,
                   skipped_session: Sequence[str | None] | None = None) -> dict[str, Any]:
    """The database of a clustering with a person's edits applied.

    Parameters
    ----------
    clustering : dict
        :func:`~analysis.visemes.clustering.cluster_realisations`'s record.
    visemes : VisemeSet
        :func:`~analysis.visemes.decisions.apply_edits` of it.
    realisations : sequence of Realisation
        Every realisation the clustering used, with its target.
    sessions : sequence of dict
        ``{"id", "folder", "fps", "words", "realisations", "targets_digest"}`` each.
    speaker : str or None
    corpus : dict
        ``{"prompts": [...], "language": str or None}``.
    rest : dict
        ``{"P1": [x, y, z], ..., "P4": [...], "source": str, "frames": int}``.
    tmj_centre : dict or None
        :meth:`analysis.visemes.tmj_centre.TMJCentre.to_dict`, or None when unknown.
    skipped_session : sequence, optional
        The session of each of ``visemes.skipped`` (several sessions pooled).

    Returns
    -------
    dict
        Valid against the schema (checked).
    """
    reals = {r.id: r for r in realisations}
    missing = [m for v in visemes.visemes.values() for m in v["members"] if m not in reals]
    if missing:
        raise WorkbenchError(f"the visemes name realisation {missing[0]}, which has no target")
    from analysis.visemes.clustering import _rank

    out_visemes = []
    assigned: dict[str, list[str]] = {}
    for a in visemes.assignments:
        assigned.setdefault(a["viseme"], []).append(a["phone"])
    for name, v in sorted(visemes.visemes.items(),
                          key=lambda kv: (_rank(kv[1]["phoneme"]), _natural(kv[0]))):
        members = [reals[m] for m in v["members"]]
        x = np.array([m.target for m in members])
        phones = sorted({m.phone for m in members}, key=_rank)
        entry = {"name": name, "phoneme": v["phoneme"], "phones": phones,
                 "group": _group(phones), "contexts": _contexts(members),
                 "target": _r(x.mean(axis=0)), "target_std": _r(x.std(axis=0)),
                 "timing": _timing(members), "members": [m.id for m in members]}
        if name in assigned:
            entry["also_for"] = assigned[name]
        out_visemes.append(entry)
    assignments = []
    for a in visemes.assignments:
        members = [reals[m] for m in a["members"] if m in reals]
        if not members:
            continue
        assignments.append({"phone": a["phone"], "viseme": a["viseme"],
                            "distance_mm": float(a["distance_mm"]), "contexts": _contexts(members),
                            "timing": _timing(members), "members": [m.id for m in members]})
    settings = clustering["settings"]
    skipped_session = list(skipped_session or [None] * len(visemes.skipped))
    db = {
        "format": "visemes-database", "version": DATABASE_VERSION,
        "software": "visemes-workbench",
        "speaker": speaker, "sessions": list(sessions), "corpus": corpus,
        "units": {"length": "mm", "time": "s"}, "head_frame": dict(HEAD_FRAME),
        "markers": list(FIDUCIALS), "target_layout": list(TARGET_COLUMNS),
        "rest": rest, "tmj_centre": tmj_centre,
        "clustering": {
            "method": "k-means per phoneme, smallest Davies-Bouldin index over the runs and "
                      "over k; a k >= 2 only when its centroids are more than min_separation_mm "
                      "apart (Section 3.5)",
            "k_range": [settings["k_min"], settings["k_max"]], "runs": settings["runs"],
            "seed": settings["seed"], "noise_mm": clustering["noise_mm"],
            "min_separation_mm": clustering["min_separation_mm"],
            "separation_factor": settings["separation_factor"],
            "phonemes": clustering["phonemes"]},
        "visemes": out_visemes, "assignments": assignments,
        "excluded": list(visemes.excluded),
        "edits": {"applied": list(visemes.applied),
                  "skipped": [{"edit": e, "reason": why, "session": s}
                              for (e, why), s in zip(visemes.skipped, skipped_session)]},
    }
    validate_database(db)
    return db


def _natural(name: str) -> tuple:
    digits = "".join(ch for ch in name if ch.isdigit())
    return (name.rstrip("0123456789"), int(digits) if digits else 0, name)


# -- the paper's tables -----------------------------------------------------------------------

def table_rows(db: dict[str, Any]) -> list[dict[str, Any]]:
    """The database as the paper's Tables 1 (vocalic) and 2 (consonantal).

    Returns
    -------
    list of dict
        ``{"table": 1 or 2, "viseme", "phoneme", "contexts", "members", "relative_instant",
        "relative_std"}``, vocalic visemes first; ``contexts`` is ``"all"`` for a phoneme's
        only viseme and the members' contexts as the tables write them (``"[pi] [pa]"``)
        otherwise, followed by the vowels assigned to it (``"+ [e]"``).
    """
    from analysis.speech.inventory import is_vowel

    count = Counter(v["phoneme"] for v in db["visemes"])
    rows = []
    for v in db["visemes"]:
        vocalic = all(is_vowel(p) for p in v["phones"])
        contexts = "all" if count[v["phoneme"]] == 1 else " ".join(
            f"[{c['label']}]" for c in v["contexts"])
        if v.get("also_for"):
            contexts += " + " + " ".join(f"[{p}]" for p in v["also_for"])
        rows.append({"table": 1 if vocalic else 2, "viseme": v["name"], "phoneme": v["phoneme"],
                     "contexts": contexts, "members": len(v["members"]),
                     "relative_instant": v["timing"]["relative"],
                     "relative_std": v["timing"]["std"]})
    return sorted(rows, key=lambda r: r["table"])


def format_table(db: dict[str, Any]) -> str:
    """The two tables as text, one viseme a line (``viseme  contexts``), with timing."""
    rows = table_rows(db)
    lines = []
    for table, title in ((1, "Table 1: vocalic visemes"), (2, "Table 2: consonantal visemes")):
        part = [r for r in rows if r["table"] == table]
        if not part:
            continue
        lines.append(title)
        width = max(len(r["viseme"]) for r in part) + 2
        for r in part:
            lines.append(f"  ⟨{r['viseme']}⟩".ljust(width + 4) + f"{r['contexts']}   "
                         f"(n={r['members']}, instant {r['relative_instant']:+.2f} "
                         f"± {r['relative_std']:.2f})")
    for a in db.get("assignments", []):
        lines.append(f"  [{a['phone']}] → ⟨{a['viseme']}⟩ (nearest, {a['distance_mm']:.2f} mm)")
    return "\n".join(lines)


def write_table_csv(path: str | Path, db: dict[str, Any]) -> Path:
    """Write :func:`table_rows` as CSV (:data:`TABLE_COLUMNS`), atomically."""
    path = Path(path)
    with atomic_text(path, newline="") as fh:
        w = csv.writer(fh)
        w.writerow(TABLE_COLUMNS)
        for r in table_rows(db):
            w.writerow([r["table"], r["viseme"], r["phoneme"], r["contexts"], r["members"],
                        f"{r['relative_instant']:.4f}", f"{r['relative_std']:.4f}"])
    return path
