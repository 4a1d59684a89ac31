"""Segmentation model: tiers ``words`` and ``phones`` of intervals that tile the audio.

Each tier is a sequence of boundaries ``0 = t0 < t1 < ... < tn = duration`` and ``n`` labels;
silence is an interval labelled ``""``. Edits (move a boundary, split, merge, relabel, insert,
delete) keep the tiling by construction and are undoable. The store form is the dict of
truth.json's ``"segmentation"``: ``{"words": [[start_s, end_s, label], ...], "phones": [...]}``.

Beside the tiers, an automatic alignment leaves two optional records (store keys
``"aligner"`` and ``"confidence"``, absent from hand-made segmentations and from TextGrids): the
name of the aligner that produced it, and a confidence 0..1 for each phone boundary it placed,
stored as ``[[time_s, confidence], ...]``. Confidence is keyed by the boundary's time, so a
boundary a person moved has none (it is no longer the aligner's); :data:`DOUBTFUL` is the
level below which a boundary is worth a look.

The model knows no screen: views subscribe with :meth:`Segmentation.connect` and are called
with the name of the tier that changed after every edit, undo and redo.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from analysis.errors import WorkbenchError
from analysis.speech.inventory import SILENCE, unknown_ipa

__all__ = ["Interval", "Segmentation", "TIERS", "EPS", "DOUBTFUL", "save_segmentation",
           "load_segmentation"]

TIERS = ("words", "phones")
EPS = 1e-6
"""Two instants closer than this (seconds) are the same boundary."""
DOUBTFUL = 0.5
"""A boundary whose confidence is below this is doubtful (worth checking first)."""


@dataclass(frozen=True)
class Interval:
    """One labelled interval, seconds; ``label == ""`` is silence."""

    start: float
    end: float
    label: str

    @property
    def duration(self) -> float:
        """Length in seconds."""
        return self.end - self.start


class _Tier:
    __slots__ = ("times", "labels")

    def __init__(self, times: list[float], labels: list[str]):
        self.times = times
        self.labels = labels

    def copy(self) -> "_Tier":
        return _Tier(list(self.times), list(self.labels))

    def intervals(self) -> list[Interval]:
        t = self.times
        return [Interval(t[i], t[i + 1], lab) for i, lab in enumerate(self.labels)]


def _tier_from_intervals(name: str, rows: Iterable[Sequence[Any]], duration: float | None,
                         source: str | None) -> _Tier:
    """Tile a list of [start, end, label] rows, filling gaps with silence."""
    times = [0.0]
    labels: list[str] = []
    last_end = 0.0
    for i, row in enumerate(rows):
        try:
            start, end, label = float(row[0]), float(row[1]), row[2]
        except (TypeError, ValueError, IndexError):
            raise WorkbenchError(f"tier {name!r}, interval {i}: expected [start_s, end_s, "
                                 f"label], got {row!r}", path=source) from None
        if not isinstance(label, str):
            raise WorkbenchError(f"tier {name!r}, interval {i}: label {label!r} is not text",
                                 path=source)
        if not (math.isfinite(start) and math.isfinite(end)):
            raise WorkbenchError(f"tier {name!r}, interval {i}: time is not a number",
                                 path=source)
        if end - start <= EPS:
            raise WorkbenchError(f"tier {name!r}, interval {i} {label!r}: ends ({end:g} s) "
                                 f"at or before it starts ({start:g} s)", path=source)
        if start < last_end - EPS:
            raise WorkbenchError(f"tier {name!r}, interval {i} {label!r} at {start:g} s "
                                 f"overlaps the previous one (ends at {last_end:g} s)",
                                 path=source)
        if start < -EPS:
            raise WorkbenchError(f"tier {name!r}, interval {i}: starts before 0 s",
                                 path=source)
        if start > last_end + EPS:
            times.append(start)
            labels.append(SILENCE)
        elif start > last_end:
            start = last_end
        if labels and label == SILENCE and labels[-1] == SILENCE:
            times[-1] = end
        else:
            times.append(end)
            labels.append(label)
        last_end = end
    if duration is not None:
        if last_end > duration + 1e-3:
            raise WorkbenchError(f"tier {name!r} ends at {last_end:g} s, after the end of "
                                 f"the audio ({duration:g} s)", path=source)
        if duration > last_end + EPS:
            if labels and labels[-1] == SILENCE:
                times[-1] = duration
            else:
                times.append(duration)
                labels.append(SILENCE)
    if not labels:
        end = duration if duration is not None else 0.0
        if end <= 0:
            return _Tier([0.0], [])
        return _Tier([0.0, end], [SILENCE])
    return _Tier(times, labels)


class Segmentation:
    """Words and phones of one recording, with undoable edits.

    Parameters
    ----------
    words, phones : iterable of Interval or [start_s, end_s, label]
        Non-overlapping intervals in time order; gaps become silence (``""``).
    duration : float, optional
        Length of the audio in seconds; both tiers are extended to it. Default: the later
        end of the two tiers.
    aligner : str, optional
        Name of the automatic aligner that produced it (None: hand-made or imported).
    confidence : iterable of (time_s, confidence), optional
        Confidence 0..1 of the phone boundaries the aligner placed.
    warp_cost : float, optional
        For the eSpeak NG + DTW aligner: the mean frame distance along its warps (how far
        the recording sounds from the synthetic voice; near 0 for eSpeak NG's own speech).
        Kept in memory for the speaker-trained pass, not stored.

    Raises
    ------
    WorkbenchError
        On overlapping, reversed or unordered intervals, naming the tier and interval.

    Examples
    --------
    >>> seg = Segmentation([[0.1, 0.5, "papa"]],
    ...                    [[0.1, 0.2, "p"], [0.2, 0.3, "a"], [0.3, 0.4, "p"], [0.4, 0.5, "ɐ"]],
    ...                    duration=0.6)
    >>> [i.label for i in seg.intervals("words")]
    ['', 'papa', '']
    >>> seg.move_boundary("phones", 2, 0.25)
    >>> seg.intervals("phones")[2]
    Interval(start=0.25, end=0.3, label='a')
    >>> seg.undo(); seg.intervals("phones")[2].start
    0.2
    """

    def __init__(self, words: Iterable = (), phones: Iterable = (), *,
                 duration: float | None = None, source: str | None = None,
                 aligner: str | None = None, confidence: Iterable = (),
                 warp_cost: float | None = None):
        words = [_row(w) for w in words]
        phones = [_row(p) for p in phones]
        if duration is None:
            duration = max([0.0] + [_end(r) for r in words] + [_end(r) for r in phones])
        self._tiers = {"words": _tier_from_intervals("words", words, duration, source),
                       "phones": _tier_from_intervals("phones", phones, duration, source)}
        self._duration = float(duration)
        self._undo: list[tuple[str, dict[str, _Tier]]] = []
        self._redo: list[tuple[str, dict[str, _Tier]]] = []
        self._listeners: list[Callable[[str], None]] = []
        if aligner is not None and not isinstance(aligner, str):
            raise WorkbenchError(f"aligner {aligner!r} is not a name", path=source)
        self.aligner = aligner
        self.warp_cost = None if warp_cost is None else float(warp_cost)
        try:
            conf = np.array([[float(t), float(c)] for t, c in confidence],
                            dtype=np.float64).reshape(-1, 2)
        except (TypeError, ValueError):
            raise WorkbenchError("confidence must be [[time_s, confidence], ...]",
                                 path=source) from None
        if not np.all(np.isfinite(conf)) or np.any((conf[:, 1] < 0) | (conf[:, 1] > 1)):
            raise WorkbenchError("confidence values must be numbers in 0..1", path=source)
        self._confidence = conf[np.argsort(conf[:, 0], kind="stable")]

    # ---- reading ---------------------------------------------------------------------------
    @property
    def duration(self) -> float:
        """Length in seconds covered by both tiers."""
        return self._duration

    def intervals(self, tier: str) -> list[Interval]:
        """The intervals of `tier` (``"words"`` or ``"phones"``), tiling ``[0, duration]``."""
        return self._tier(tier).intervals()

    def boundaries(self, tier: str) -> np.ndarray:
        """(n_intervals + 1,) float ndarray: boundary times of `tier`, both ends included."""
        return np.array(self._tier(tier).times)

    def labels(self, tier: str) -> list[str]:
        """The labels of `tier`, one per interval (``""`` for silence)."""
        return list(self._tier(tier).labels)

    @property
    def words(self) -> list[Interval]:
        """The intervals of the words tier."""
        return self.intervals("words")

    @property
    def phones(self) -> list[Interval]:
        """The intervals of the phones tier."""
        return self.intervals("phones")

    def index_at(self, tier: str, time: float) -> int:
        """Index of the interval of `tier` containing `time` (the later one on a boundary)."""
        times = self._tier(tier).times
        i = int(np.searchsorted(times, time, side="right")) - 1
        return min(max(i, 0), len(times) - 2)

    def boundary_near(self, tier: str, time: float, tolerance: float) -> int | None:
        """Index of the interior boundary of `tier` nearest to `time` if it is within
        `tolerance` seconds (for picking a boundary to drag), else None."""
        times = np.asarray(self._tier(tier).times[1:-1])
        if times.size == 0:
            return None
        k = int(np.argmin(np.abs(times - time)))
        return k + 1 if abs(times[k] - time) <= tolerance else None

    def phones_of_word(self, index: int) -> list[Interval]:
        """The phones inside word interval `index` (silent phones excluded)."""
        w = self.intervals("words")[index]
        return [p for p in self.intervals("phones")
                if p.label and p.start >= w.start - EPS and p.end <= w.end + EPS]

    def confidence(self) -> np.ndarray:
        """(n_phone_intervals + 1,) confidence 0..1 of each boundary of the phones tier; NaN
        where none is known (the ends, a hand-made or a moved boundary)."""
        times = np.asarray(self._tier("phones").times)
        out = np.full(len(times), np.nan)
        conf = self._confidence
        if len(conf) == 0:
            return out
        k = np.clip(np.searchsorted(conf[:, 0], times), 1, len(conf)) - 1
        for cand in (k, np.minimum(k + 1, len(conf) - 1)):
            hit = np.abs(conf[cand, 0] - times) <= EPS
            out[hit] = conf[cand[hit], 1]
        out[0] = out[-1] = np.nan
        return out

    def confidence_points(self) -> np.ndarray:
        """(k, 2) the stored (time_s, confidence) pairs, in time order (a copy)."""
        return self._confidence.copy()

    def doubtful(self, threshold: float = DOUBTFUL) -> np.ndarray:
        """Indices of the phone boundaries whose confidence is below `threshold`, least
        confident first."""
        c = self.confidence()
        idx = np.flatnonzero(c < threshold)
        return idx[np.argsort(c[idx], kind="stable")]

    def to_dict(self) -> dict[str, list[list]]:
        """Store / truth.json form: ``{"words": [[s, e, label], ...], "phones": [...]}``,
        silences included, so the intervals tile the audio; plus ``"aligner"`` and
        ``"confidence"`` when an aligner set them."""
        out: dict = {name: [[i.start, i.end, i.label] for i in self.intervals(name)]
                     for name in TIERS}
        if self.aligner is not None:
            out["aligner"] = self.aligner
        if len(self._confidence):
            out["confidence"] = [[float(t), round(float(c), 4)] for t, c in self._confidence]
        return out

    @classmethod
    def from_dict(cls, data: dict, *, duration: float | None = None,
                  source: str | None = None) -> "Segmentation":
        """Build from the store form; missing tiers are empty (all silence).

        Raises
        ------
        WorkbenchError
            If `data` is not that form or its intervals overlap.
        """
        if not isinstance(data, dict) or not set(data) & set(TIERS):
            raise WorkbenchError("a segmentation is {\"words\": [...], \"phones\": [...]}",
                                 path=source)
        return cls(data.get("words", []), data.get("phones", []), duration=duration,
                   source=source, aligner=data.get("aligner"),
                   confidence=data.get("confidence", ()))

    def copy(self) -> "Segmentation":
        """An independent copy (without undo history or listeners)."""
        return Segmentation(self.intervals("words"), self.intervals("phones"),
                            duration=self._duration, aligner=self.aligner,
                            confidence=self._confidence, warp_cost=self.warp_cost)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Segmentation):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    def __repr__(self) -> str:
        return (f"Segmentation({len(self.labels('words'))} word intervals, "
                f"{len(self.labels('phones'))} phone intervals, {self._duration:.3f} s)")

    # ---- checks ----------------------------------------------------------------------------
    def problems(self, *, language: str | None = "pt-br") -> list[str]:
        """What is wrong with the segmentation, in words (empty when it is consistent).

        Reports phones that cross a word boundary or lie outside every word, words without
        phones, and (when `language` is given) phone labels outside that inventory.
        """
        out = []
        words = self.intervals("words")
        wt = np.array([w.start for w in words] + [self._duration])
        for p in self.intervals("phones"):
            if not p.label:
                continue
            inside = np.flatnonzero((wt > p.start + EPS) & (wt < p.end - EPS))
            if inside.size:
                out.append(f"phone {p.label!r} at {p.start:.3f}-{p.end:.3f} s crosses the "
                           f"word boundary at {wt[inside[0]]:.3f} s")
                continue
            w = words[self.index_at("words", 0.5 * (p.start + p.end))]
            if not w.label:
                out.append(f"phone {p.label!r} at {p.start:.3f}-{p.end:.3f} s is outside "
                           f"every word")
        for i, w in enumerate(words):
            if w.label and not self.phones_of_word(i):
                out.append(f"word {w.label!r} at {w.start:.3f}-{w.end:.3f} s has no phones")
        if language is not None:
            bad = unknown_ipa(self.labels("phones"), language=language)
            if bad:
                out.append("unknown phone labels: " + " ".join(repr(b) for b in bad))
        return out

    def check(self, *, language: str | None = "pt-br") -> None:
        """Raise WorkbenchError listing :meth:`problems`, if any."""
        found = self.problems(language=language)
        if found:
            raise WorkbenchError("segmentation: " + "; ".join(found))

    # ---- events ----------------------------------------------------------------------------
    def connect(self, callback: Callable[[str], None]) -> None:
        """Call ``callback(tier)`` after every change (``tier`` is ``"words"``, ``"phones"``
        or ``"all"``)."""
        self._listeners.append(callback)

    def disconnect(self, callback: Callable[[str], None]) -> None:
        """Stop calling `callback` (given to :meth:`connect`)."""
        self._listeners.remove(callback)

    def _emit(self, tier: str) -> None:
        for cb in list(self._listeners):
            cb(tier)

    # ---- edits -----------------------------------------------------------------------------
    def _tier(self, name: str) -> _Tier:
        try:
            return self._tiers[name]
        except KeyError:
            raise WorkbenchError(f"no tier {name!r} (tiers are words and phones)") from None

    def _index(self, tier: _Tier, index: int, what: str = "interval") -> int:
        n = len(tier.labels)
        if not -n <= index < n:
            raise WorkbenchError(f"no {what} {index} (the tier has {n})")
        return index % n

    def _snapshot(self, description: str) -> None:
        self._undo.append((description, {k: t.copy() for k, t in self._tiers.items()}))
        self._redo.clear()

    def _commit(self, description: str, tier: str, new: dict[str, _Tier]) -> None:
        self._snapshot(description)
        self._tiers.update(new)
        self._emit(tier)

    def accept_boundary(self, boundary: int) -> None:
        """Mark phone boundary `boundary` (1..n-1) as checked by a person: its confidence
        becomes 1, so it no longer counts as doubtful.

        Raises
        ------
        WorkbenchError
            If the boundary is an end of the audio.
        """
        times = self._tier("phones").times
        if not 1 <= boundary <= len(times) - 2:
            raise WorkbenchError(f"phone boundary {boundary} cannot be accepted (interior "
                                 f"boundaries are 1..{len(times) - 2})")
        t = float(times[boundary])
        conf = self._confidence
        kept = conf[np.abs(conf[:, 0] - t) > EPS] if len(conf) else conf.reshape(0, 2)
        conf = np.vstack([kept, [[t, 1.0]]])
        self._confidence = conf[np.argsort(conf[:, 0], kind="stable")]

    def move_boundary(self, tier: str, boundary: int, time: float, *,
                      linked: bool = True) -> None:
        """Move interior boundary `boundary` (1..n-1, between intervals boundary-1 and
        boundary) of `tier` to `time`.

        With `linked`, a boundary of the other tier at the same instant moves with it (a word
        edge and the phone edge on it stay together).

        Raises
        ------
        WorkbenchError
            If the boundary is an end of the audio, or `time` is not strictly between its
            neighbours (in both tiers when linked).
        """
        t = self._tier(tier).copy()
        n = len(t.times) - 1
        if not 1 <= boundary <= n - 1:
            raise WorkbenchError(f"boundary {boundary} of tier {tier!r} cannot move (interior "
                                 f"boundaries are 1..{n - 1})")
        old = t.times[boundary]
        new = {tier: t}
        _move(t, boundary, time, tier)
        if linked:
            other = "phones" if tier == "words" else "words"
            o = self._tier(other).copy()
            k = _find(o.times, old)
            if k is not None and 0 < k < len(o.times) - 1:
                _move(o, k, time, other)
                new[other] = o
        self._commit(f"move {tier} boundary", "all" if len(new) > 1 else tier, new)

    def split(self, tier: str, index: int, time: float, *, left: str | None = None,
              right: str | None = None) -> None:
        """Split interval `index` of `tier` at `time`; the halves keep its label unless
        `left` / `right` are given."""
        t = self._tier(tier).copy()
        index = self._index(t, index)
        a, b = t.times[index], t.times[index + 1]
        if not a + EPS < time < b - EPS:
            raise WorkbenchError(f"cannot split {tier} interval {index} ({a:.3f}-{b:.3f} s) "
                                 f"at {time:.3f} s: outside it")
        label = t.labels[index]
        t.times.insert(index + 1, float(time))
        t.labels[index:index + 1] = [label if left is None else left,
                                     label if right is None else right]
        self._commit(f"split {tier} interval", tier, {tier: t})

    def merge(self, tier: str, index: int, *, label: str | None = None) -> None:
        """Merge interval `index` with the next one. The label is `label`, or the two labels
        joined (Praat's rule; one empty label gives the other)."""
        t = self._tier(tier).copy()
        index = self._index(t, index)
        if index + 1 >= len(t.labels):
            raise WorkbenchError(f"{tier} interval {index} is the last one: nothing to merge "
                                 f"it with")
        joined = t.labels[index] + t.labels[index + 1] if label is None else label
        del t.times[index + 1]
        t.labels[index:index + 2] = [joined]
        self._commit(f"merge {tier} intervals", tier, {tier: t})

    def relabel(self, tier: str, index: int, label: str) -> None:
        """Give interval `index` of `tier` the label `label` (no-op when unchanged)."""
        t = self._tier(tier)
        index = self._index(t, index)
        if not isinstance(label, str):
            raise WorkbenchError(f"label {label!r} is not text")
        if t.labels[index] == label:
            return
        t = t.copy()
        t.labels[index] = label
        self._commit(f"relabel {tier} interval", tier, {tier: t})

    def insert(self, tier: str, start: float, end: float, label: str) -> int:
        """Insert interval [`start`, `end`] labelled `label` inside one existing interval
        (usually a silence), splitting it. Returns the new interval's index.

        Raises
        ------
        WorkbenchError
            If the span is empty or crosses an existing boundary.
        """
        t = self._tier(tier).copy()
        if not end - start > EPS:
            raise WorkbenchError(f"cannot insert an interval ending ({end:.3f} s) before it "
                                 f"starts ({start:.3f} s)")
        if start < -EPS or end > self._duration + EPS:
            raise WorkbenchError(f"interval {start:.3f}-{end:.3f} s is outside the audio "
                                 f"(0-{self._duration:.3f} s)")
        i = self.index_at(tier, start + EPS)
        a, b = t.times[i], t.times[i + 1]
        if end > b + EPS:
            raise WorkbenchError(f"interval {start:.3f}-{end:.3f} s crosses the {tier} "
                                 f"boundary at {b:.3f} s")
        host = t.labels[i]
        times, labels = [], []
        if start > a + EPS:
            times.append(float(start))
            labels.append(host)
        labels.append(label)
        if end < b - EPS:
            times.append(float(end))
            labels.append(host)
        t.times[i + 1:i + 1] = times
        t.labels[i:i + 1] = labels
        self._commit(f"insert {tier} interval", tier, {tier: t})
        return i + (1 if start > a + EPS else 0)

    def delete(self, tier: str, index: int) -> None:
        """Delete interval `index`: it becomes silence, joined with silent neighbours."""
        t = self._tier(tier).copy()
        index = self._index(t, index)
        t.labels[index] = SILENCE
        if index + 1 < len(t.labels) and t.labels[index + 1] == SILENCE:
            del t.times[index + 1]
            del t.labels[index + 1]
        if index > 0 and t.labels[index - 1] == SILENCE:
            del t.times[index]
            del t.labels[index]
        self._commit(f"delete {tier} interval", tier, {tier: t})

    def replace(self, tier: str, intervals: Iterable, *, description: str = "replace") -> None:
        """Replace a whole tier (e.g. with an automatic alignment), undoably."""
        t = _tier_from_intervals(tier, [_row(r) for r in intervals], self._duration, None)
        self._tier(tier)
        self._commit(description, tier, {tier: t})

    # ---- undo / redo -----------------------------------------------------------------------
    @property
    def can_undo(self) -> bool:
        """Whether there is an edit to undo."""
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        """Whether there is an undone edit to redo."""
        return bool(self._redo)

    def undo_text(self) -> str:
        """Description of the edit :meth:`undo` would revert (``""`` if none)."""
        return self._undo[-1][0] if self._undo else ""

    def redo_text(self) -> str:
        """Description of the edit :meth:`redo` would re-apply (``""`` if none)."""
        return self._redo[-1][0] if self._redo else ""

    def clear_history(self) -> None:
        """Forget every edit to undo or redo (for an editor that keeps its own history)."""
        self._undo.clear()
        self._redo.clear()

    def undo(self) -> None:
        """Revert the last edit (no-op when there is none)."""
        if not self._undo:
            return
        description, state = self._undo.pop()
        self._redo.append((description, self._tiers))
        self._tiers = state
        self._emit("all")

    def redo(self) -> None:
        """Re-apply the last undone edit (no-op when there is none)."""
        if not self._redo:
            return
        description, state = self._redo.pop()
        self._undo.append((description, self._tiers))
        self._tiers = state
        self._emit("all")


def _row(r: Any) -> list:
    if isinstance(r, Interval):
        return [r.start, r.end, r.label]
    return list(r) if isinstance(r, (list, tuple)) else r


def _end(r: Any) -> float:
    try:
        return float(r[1])
    except (TypeError, ValueError, IndexError):
        return 0.0


def _find(times: list[float], t: float) -> int | None:
    i = int(np.argmin(np.abs(np.asarray(times) - t)))
    return i if abs(times[i] - t) <= EPS else None


def _move(t: _Tier, k: int, time: float, name: str) -> None:
    lo, hi = t.times[k - 1], t.times[k + 1]
    if not lo + EPS < time < hi - EPS:
        raise WorkbenchError(f"{name} boundary cannot move to {time:.3f} s: it must stay "
                             f"between {lo:.3f} and {hi:.3f} s")
    t.times[k] = float(time)


def save_segmentation(store, segmentation: Segmentation, name: str = "current", *,
                      keep_previous: bool = True, log: str | None = None) -> None:
    """Store `segmentation` in the project (``store.put_segmentation``, store form).

    With `keep_previous`, a different segmentation already stored under `name` is kept
    under ``"previous"`` (a re-run never silently loses a person's corrections). `log` is
    written to the project's history (step ``segment``).
    """
    data = segmentation.to_dict()
    if keep_previous:
        old = store.get_segmentation(name)
        if old is not None and old != data:
            store.put_segmentation(old, "previous")
    store.put_segmentation(data, name)
    if log:
        store.log("segment", log)


def load_segmentation(store, *, name: str = "current",
                      duration: float | None = None) -> Segmentation | None:
    """The project's segmentation, or None if there is none yet."""
    data = store.get_segmentation(name)
    if data is None:
        return None
    return Segmentation.from_dict(data, duration=duration, source="project.sqlite")
