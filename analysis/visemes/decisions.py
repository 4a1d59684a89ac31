"""A person's decisions about the visemes, kept as edits over the automatic clustering.

The clustering (:func:`analysis.visemes.clustering.cluster_realisations`) is an
automatic result, recomputed at will; a person's decisions are a list of edit
records in the project (``store.viseme_edits()``), applied in order every time
the visemes are read (:func:`apply_edits`), as corrections are over tracks. A
re-run of the targets or of the clustering never touches them; the last one can
be undone (:func:`undo`). Edits name realisations by identity (``"12.3"``, see
:mod:`analysis.visemes.realisations`) and visemes by name.

The edits (``op`` and its fields):

- ``move``: ``realisation`` joins viseme ``to`` (of the same phoneme; a new name makes a
  new viseme of it);
- ``exclude``: ``realisation`` (an outlier, a bad target) belongs to no viseme;
- ``merge``: viseme ``other`` joins ``viseme``, which keeps its name (or takes ``name``);
- ``split``: ``viseme`` becomes ``k`` visemes by K-means on its members (``runs`` fits from
  ``seed``, the smallest Davies-Bouldin index); the part with the earliest context keeps
  the name, the others take the phoneme's next free numbers (a phoneme's only viseme,
  named by the phoneme alone, becomes ``<phoneme>1``, ``<phoneme>2``...);
- ``rename``: ``viseme`` is called ``to``.

An edit that no longer applies (its realisation gone after the targets were found
again, its viseme renamed away) is skipped and reported, never dropped silently.
The functions :func:`move`, :func:`exclude`, :func:`merge`, :func:`split`,
:func:`rename` and :func:`undo` take the session's store; each checks its edit
against the current visemes (a :class:`WorkbenchError` names what is wrong) and
records it. The GUI calls the same.
"""

from __future__ import annotations

import re
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from analysis.errors import WorkbenchError

__all__ = ["VisemeSet", "apply_edits", "current_visemes", "move", "exclude", "merge", "split",
           "rename", "undo", "EDIT_OPS"]

EDIT_OPS = ("move", "exclude", "merge", "split", "rename")


@dataclass
class VisemeSet:
    """The visemes after a person's edits.

    Attributes
    ----------
    visemes : dict
        Name -> ``{"phoneme": str, "members": [ids]}``, in the clustering's order (new
        visemes after their phoneme's).
    assignments : list of dict
        The clustering's few-context vowels (``phone``, ``viseme``, ``distance_mm``,
        ``members``), members excluded by a person taken out.
    excluded : list of str
        Realisations a person excluded.
    applied : list of dict
        The edits applied, in order.
    skipped : list of (dict, str)
        Edits that no longer apply, and why.
    """

    visemes: dict[str, dict[str, Any]]
    assignments: list[dict[str, Any]] = field(default_factory=list)
    excluded: list[str] = field(default_factory=list)
    applied: list[dict[str, Any]] = field(default_factory=list)
    skipped: list[tuple[dict[str, Any], str]] = field(default_factory=list)

    def viseme_of(self, realisation: str) -> str | None:
        """The viseme a realisation belongs to (None: excluded, assigned or unknown)."""
        for name, v in self.visemes.items():
            if realisation in v["members"]:
                return name
        return None


def _phone_number(name: str, phoneme: str) -> int | None:
    m = re.fullmatch(re.escape(phoneme) + r"(\d+)", name)
    return int(m.group(1)) if m else None


def _apply(vs: VisemeSet, edit: dict[str, Any], reals: dict[str, Any],
           order: dict[str, int]) -> None:
    """Apply one edit to `vs` in place; raise WorkbenchError when it does not apply."""
    op = edit.get("op")

    def need(name: str) -> dict[str, Any]:
        if name not in vs.visemes:
            raise WorkbenchError(f"there is no viseme {name!r}")
        return vs.visemes[name]

    def drop_empty(name: str) -> None:
        if name in vs.visemes and not vs.visemes[name]["members"]:
            del vs.visemes[name]

    def insert_after_phoneme(name: str, entry: dict[str, Any]) -> None:
        items = list(vs.visemes.items())
        last = max((i for i, (_, v) in enumerate(items) if v["phoneme"] == entry["phoneme"]),
                   default=len(items) - 1)
        items.insert(last + 1, (name, entry))
        vs.visemes = dict(items)

    if op == "move":
        rid, to = str(edit.get("realisation")), str(edit.get("to"))
        src = vs.viseme_of(rid)
        if src is None:
            raise WorkbenchError(f"realisation {rid} is in no viseme (unknown, excluded or a "
                                 f"vowel assigned to the nearest)")
        phoneme = vs.visemes[src]["phoneme"]
        if to in vs.visemes and vs.visemes[to]["phoneme"] != phoneme:
            raise WorkbenchError(f"viseme {to!r} is of [{vs.visemes[to]['phoneme']}]; realisation "
                                 f"{rid} is of [{phoneme}]")
        if to == src:
            raise WorkbenchError(f"realisation {rid} is already in viseme {to!r}")
        vs.visemes[src]["members"].remove(rid)
        if to not in vs.visemes:
            insert_after_phoneme(to, {"phoneme": phoneme, "members": []})
        vs.visemes[to]["members"] = sorted(vs.visemes[to]["members"] + [rid], key=order.get)
        drop_empty(src)
    elif op == "exclude":
        rid = str(edit.get("realisation"))
        src = vs.viseme_of(rid)
        if src is not None:
            vs.visemes[src]["members"].remove(rid)
            drop_empty(src)
        else:
            holder = next((a for a in vs.assignments if rid in a["members"]), None)
            if holder is None:
                raise WorkbenchError(f"realisation {rid} is in no viseme (unknown or already "
                                     f"excluded)")
            holder["members"].remove(rid)
        vs.excluded.append(rid)
    elif op == "merge":
        a, b = str(edit.get("viseme")), str(edit.get("other"))
        va, vb = need(a), need(b)
        if a == b:
            raise WorkbenchError(f"cannot merge viseme {a!r} with itself")
        if va["phoneme"] != vb["phoneme"]:
            raise WorkbenchError(f"visemes {a!r} and {b!r} are of different phonemes "
                                 f"([{va['phoneme']}], [{vb['phoneme']}])")
        va["members"] = sorted(va["members"] + vb["members"], key=order.get)
        del vs.visemes[b]
        if edit.get("name") and edit["name"] != a:
            _apply(vs, {"op": "rename", "viseme": a, "to": edit["name"]}, reals, order)
    elif op == "split":
        from analysis.visemes.clustering import cluster_phoneme, order_clusters

        name, k = str(edit.get("viseme")), int(edit.get("k", 2))
        v = need(name)
        members = list(v["members"])
        if k < 2 or k > len(members):
            raise WorkbenchError(f"viseme {name!r} has {len(members)} members: it cannot be "
                                 f"split in {k}")
        missing = [m for m in members if m not in reals]
        if missing:
            raise WorkbenchError(f"no target for realisation {missing[0]}")
        x = np.array([reals[m].target for m in members])
        fit = cluster_phoneme(x, k_range=(k, k), runs=int(edit.get("runs", 40)),
                              seed=int(edit.get("seed", 0)), min_separation_mm=0.0)
        if fit.k != k:
            raise WorkbenchError(f"the members of viseme {name!r} do not make {k} distinct "
                                 f"clusters")
        labels = order_clusters(fit.labels, [(reals[m].left, reals[m].right) for m in members])
        phoneme = v["phoneme"]
        if name == phoneme:
            names = [f"{phoneme}{i + 1}" for i in range(k)]
            taken = [n for n in names if n in vs.visemes]
            if taken:
                raise WorkbenchError(f"cannot split {name!r}: {taken[0]!r} exists")
        else:
            used = [n for n in (_phone_number(n, phoneme) for n in vs.visemes) if n is not None]
            nxt = max(used, default=0) + 1
            names = [name] + [f"{phoneme}{nxt + i}" for i in range(k - 1)]
        items = []
        for n_, entry in vs.visemes.items():
            if n_ != name:
                items.append((n_, entry))
                continue
            for c, new in enumerate(names):
                items.append((new, {"phoneme": phoneme,
                                    "members": [m for m, lab in zip(members, labels) if lab == c]}))
        vs.visemes = dict(items)
    elif op == "rename":
        name, to = str(edit.get("viseme")), str(edit.get("to", "")).strip()
        need(name)
        if not to:
            raise WorkbenchError("a viseme needs a non-empty name")
        if to in vs.visemes:
            raise WorkbenchError(f"there is a viseme {to!r} already")
        vs.visemes = {(to if n_ == name else n_): e for n_, e in vs.visemes.items()}
        for a in vs.assignments:
            if a["viseme"] == name:
                a["viseme"] = to
    else:
        raise WorkbenchError(f"unknown viseme edit {op!r} (one of {', '.join(EDIT_OPS)})")


def apply_edits(clustering: dict[str, Any], edits: Sequence[dict[str, Any]],
                realisations: Sequence[Any] = ()) -> VisemeSet:
    """The visemes of a clustering record after a person's edits, in order.

    Parameters
    ----------
    clustering : dict
        The record of :func:`~analysis.visemes.clustering.cluster_realisations`.
    edits : sequence of dict
        ``store.viseme_edits()``.
    realisations : sequence of Realisation
        The targets' realisations (a split clusters its members' targets).

    Returns
    -------
    VisemeSet
        With the edits that no longer apply in ``skipped``, each with its reason.
    """
    reals = {r.id: r for r in realisations}
    order: dict[str, int] = {}
    for v in clustering.get("visemes", []):
        for m in v["members"]:
            order.setdefault(m, len(order))
    for a in clustering.get("assignments", []):
        for m in a["members"]:
            order.setdefault(m, len(order))
    for rid in reals:
        order.setdefault(rid, len(order))
    vs = VisemeSet(visemes={v["name"]: {"phoneme": v["phoneme"], "members": list(v["members"])}
                            for v in clustering.get("visemes", [])},
                   assignments=[{**a, "members": list(a["members"])}
                                for a in clustering.get("assignments", [])])
    for edit in edits:
        try:
            _apply(vs, edit, reals, order)
        except WorkbenchError as exc:
            vs.skipped.append((edit, exc.message))
        else:
            vs.applied.append(edit)
    return vs


# -- the decisions on a session's store ----------------------------------------------------

def _state(store) -> tuple[dict[str, Any], list[Any]]:
    from analysis.visemes.build import clustering_out_of_date, session_realisations

    clustering = store.get_clustering()
    if clustering is None:
        raise WorkbenchError("no viseme clustering yet: run `visemes cluster` first")
    if clustering_out_of_date(store):
        raise WorkbenchError("the viseme clustering is out of date (the targets changed since): "
                             "run `visemes cluster` again first; your decisions are kept")
    return clustering, session_realisations(store)


def current_visemes(store) -> VisemeSet:
    """The session's visemes: its clustering with a person's edits applied.

    Raises
    ------
    WorkbenchError
        When there is no clustering, or it is out of date.
    """
    clustering, reals = _state(store)
    return apply_edits(clustering, store.viseme_edits(), reals)


def _decide(store, edit: dict[str, Any]) -> dict[str, Any]:
    clustering, reals = _state(store)
    vs = apply_edits(clustering, list(store.viseme_edits()) + [edit], reals)
    if vs.skipped and vs.skipped[-1][0] is edit:
        raise WorkbenchError(vs.skipped[-1][1])
    edit = {**edit, "time": round(time.time(), 3)}
    store.add_viseme_edit(edit)
    return edit


def move(store, realisation: str, viseme: str) -> dict[str, Any]:
    """Move a realisation into another viseme of its phoneme (a new name: a new viseme).

    Returns
    -------
    dict
        The edit recorded.

    Raises
    ------
    WorkbenchError
        When the realisation is in no viseme, or the viseme is of another phoneme.
    """
    return _decide(store, {"op": "move", "realisation": str(realisation), "to": str(viseme)})


def exclude(store, realisation: str) -> dict[str, Any]:
    """Take a realisation (an outlier, a bad target) out of every viseme."""
    return _decide(store, {"op": "exclude", "realisation": str(realisation)})


def merge(store, viseme: str, other: str, *, name: str | None = None) -> dict[str, Any]:
    """Merge viseme `other` into `viseme` (same phoneme); the result is named `name` or `viseme`."""
    edit = {"op": "merge", "viseme": str(viseme), "other": str(other)}
    if name:
        edit["name"] = str(name)
    return _decide(store, edit)


def split(store, viseme: str, k: int = 2, *, seed: int = 0, runs: int = 40) -> dict[str, Any]:
    """Split a viseme in `k` by K-means on its members' targets (see the module's notes)."""
    return _decide(store, {"op": "split", "viseme": str(viseme), "k": int(k), "seed": int(seed),
                           "runs": int(runs)})


def rename(store, viseme: str, to: str) -> dict[str, Any]:
    """Give a viseme another name (not one in use)."""
    return _decide(store, {"op": "rename", "viseme": str(viseme), "to": str(to)})


def undo(store) -> dict[str, Any] | None:
    """Remove the last decision; returns it, or None when there was none."""
    return store.pop_viseme_edit()
