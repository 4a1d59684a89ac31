"""Articulatory targets (Section 3.4): the first stationary point of each phone.

For each phone interval, extended by the two previous frames, the one of the 12
coordinates (x, y, z of P1..P4 in the head frame) with the greatest displacement
decides; its first stationary point (derivative zero) inside the interval is the
phone's articulatory target, and the 12 coordinates at that instant are its value
(Fig. 4 draws them as dots on P4's trajectory during [ˈpapɐ]).

:func:`find_targets` works on arrays; :func:`targets_session` runs it on a
session's stored trajectories and segmentation and stores the records
(``store.put_targets``); :func:`write_targets_csv` writes ``targets.csv``.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from analysis.errors import WorkbenchError
from analysis.markers import AXES, FIDUCIALS, TARGET_COLUMNS, TRACK_FLAGS
from analysis.progress import Progress, report
from analysis.session.files import atomic_text
from analysis.speech.inventory import SILENCE

__all__ = ["Target", "Unresolved", "TargetSearch", "find_targets", "targets_session",
           "write_targets_csv", "export_targets", "viseme_names", "CSV_COLUMNS"]

CSV_COLUMNS = (["word", "phone", "left", "right", "start_s", "end_s", "target_s", "marker", "axis"]
               + list(TARGET_COLUMNS) + ["viseme", "filled"])
"""Columns of ``targets.csv`` (``docs/formats.md``), a public interface."""

_EPS = 1e-9


@dataclass(frozen=True)
class Target:
    """The articulatory target of one phone realisation.

    Attributes
    ----------
    word, word_index : str, int
        The word the phone is in and its position among the session's words
        (pauses not counted); ``""`` and -1 for a phone outside every word.
    phone : str
        IPA label.
    left, right : str or None
        The neighbour phones within the word; None at the word's edges.
    start_s, end_s : float
        The acoustic interval, s.
    target_s : float
        Instant of the target, s (sub-frame).
    frame : int
        Session frame nearest `target_s`.
    marker, axis : str
        The fiducial and coordinate that decided (greatest displacement).
    target : tuple of 12 float
        x, y, z of P1, P2, P3, P4 at `target_s`, head frame, mm.
    stationary : bool
        True when the deciding coordinate has a stationary point in the interval;
        False when it has none and the target is its least-speed instant there.
    filled : tuple of str
        The fiducials whose positions around the target were not all measured:
        bridged over a short gap by the search (``max_gap_frames``), or flagged
        ``filled`` or ``uncertain`` in the trajectories. Empty for a target made
        of measured positions only.
    """

    word: str
    word_index: int
    phone: str
    left: str | None
    right: str | None
    start_s: float
    end_s: float
    target_s: float
    frame: int
    marker: str
    axis: str
    target: tuple[float, ...]
    stationary: bool
    filled: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """The record stored in the project: the fields, `target` as a list of 12 floats."""
        record = asdict(self)
        record["target"] = [float(v) for v in self.target]
        record["filled"] = list(self.filled)
        return record

    @classmethod
    def from_dict(cls, record: dict[str, Any]) -> "Target":
        """The inverse of :meth:`to_dict`."""
        return cls(**{**record, "target": tuple(float(v) for v in record["target"]),
                      "filled": tuple(record.get("filled", ()))})


@dataclass(frozen=True)
class Unresolved:
    """A phone that got no target, and why."""

    word: str
    word_index: int
    phone: str
    start_s: float
    end_s: float
    reason: str


@dataclass
class TargetSearch:
    """What :func:`find_targets` found.

    Attributes
    ----------
    targets : list of Target
        In time order.
    unresolved : list of Unresolved
        Phones without a target (missing trajectory samples, outside the recording).
    n_silence : int
        Pause intervals skipped.
    """

    targets: list[Target]
    unresolved: list[Unresolved]
    n_silence: int

    def records(self) -> list[dict[str, Any]]:
        """The targets as the project's records (``store.put_targets``)."""
        return [t.to_dict() for t in self.targets]


def _word_of(phones: list[tuple[float, float, str]],
             words: list[tuple[float, float, str]]) -> list[int]:
    """Index (among non-pause words) of the word holding each phone's midpoint; -1 if none."""
    spoken = [w for w in words if w[2].strip() != SILENCE]
    starts = np.array([w[0] for w in spoken])
    ends = np.array([w[1] for w in spoken])
    mid = np.array([(p[0] + p[1]) / 2 for p in phones])
    if not spoken or not phones:
        return [-1] * len(phones)
    j = np.searchsorted(starts, mid, side="right") - 1
    inside = (j >= 0) & (mid < ends[np.clip(j, 0, None)])
    return [int(k) if ok else -1 for k, ok in zip(j, inside)]


def _rows(rows: Sequence[Sequence[Any]], tier: str) -> list[tuple[float, float, str]]:
    out = []
    for i, r in enumerate(rows):
        try:
            out.append((float(r[0]), float(r[1]), str(r[2])))
        except (TypeError, ValueError, IndexError):
            raise WorkbenchError(f"{tier} interval {i}: expected [start_s, end_s, label], "
                                 f"got {r!r}") from None
    return out


def _frames_text(frames: np.ndarray) -> str:
    lo, hi = int(frames.min()), int(frames.max())
    return f"frame {lo}" if lo == hi else f"frames {lo}-{hi}"


_LOCAL_SAMPLES = 4
"""Samples on each side of a turn that its local model (:func:`_turn_instant`) fits."""
_LOCAL_REACH = 2.0
"""How far from the frame where the samples turn the local model may place the turn,
frames: noise moves that frame (on trajectories tracked from the simulated full corpus,
within 1 frame of the planted instants 94.0 % with a reach of 1 frame, 96.2 % with 2;
95.6 against 93.4 % on another seed's truth with 0.05 mm of noise added)."""
_GRID_STEP = 0.05
"""Spacing of the first search for the local model's vertex, frames."""


def _two_sided_basis(offsets: np.ndarray, t0: np.ndarray) -> np.ndarray:
    """Design matrices of the two-sided model for each ``t0``: ``(n_t0, n_samples, 5)``."""
    tau = offsets[None, :] - np.atleast_1d(t0)[:, None]
    left = tau < 0
    tau2, tau3 = tau ** 2, tau ** 3
    return np.stack([np.ones_like(tau), np.where(left, tau2, 0.0), np.where(left, tau3, 0.0),
                     np.where(left, 0.0, tau2), np.where(left, 0.0, tau3)], axis=2)


def _two_sided_residual(offsets: np.ndarray, y: np.ndarray, t0: np.ndarray) -> np.ndarray:
    """Least-squares residual (sum of squares) of the two-sided model at each ``t0``."""
    basis = _two_sided_basis(offsets, t0)
    bt = basis.transpose(0, 2, 1)
    coef = np.linalg.solve(bt @ basis + 1e-12 * np.eye(5), bt @ y[:, None])
    return np.square((basis @ coef)[..., 0] - y).sum(axis=1)


def _turn_instant(series: np.ndarray, k: int, centre: float, half: float) -> float | None:
    """Sub-frame instant (frames) of a turn near frame `k` of `series`, from a local model.

    The model is the paper's Eq. (1) seen from a target: on each side of the
    stationary instant ``t0`` the trajectory is a cubic with zero slope there,
    ``x = v + b * tau**2 + c * tau**3`` (``tau = t - t0``), with its own ``b, c``
    on each side, so a fast approach and a slow release (a lopsided turn) are
    both followed. It is fitted by least squares to the ``2 * _LOCAL_SAMPLES + 1``
    samples around `k` (linear in ``v, b, c`` for a fixed ``t0``) for ``t0`` on a
    grid of ``_GRID_STEP`` frames within `half` of ``k + centre``, then on a grid
    50 times finer around the best, placed between its finest neighbours by a
    parabola through their residuals. None
    when a sample there is missing or outside the recording (the caller then
    keeps the three-sample estimate).
    """
    w = _LOCAL_SAMPLES
    if k - w < 0 or k + w >= len(series):
        return None
    y = series[k - w:k + w + 1]
    if not np.isfinite(y).all():
        return None
    offsets = np.arange(-w, w + 1, dtype=float)
    coarse = np.arange(centre - half, centre + half + _GRID_STEP / 2, _GRID_STEP)
    best = coarse[int(np.argmin(_two_sided_residual(offsets, y, coarse)))]
    fine = best + np.linspace(-_GRID_STEP, _GRID_STEP, 101)
    r = _two_sided_residual(offsets, y, fine)
    j = int(np.clip(np.argmin(r), 1, len(r) - 2))
    den = r[j - 1] - 2 * r[j] + r[j + 1]
    step = fine[1] - fine[0]
    shift = 0.5 * (r[j - 1] - r[j + 1]) / den * step if den > 0 else 0.0
    return float(k + fine[j] + np.clip(shift, -step, step))


def _first_stationary(x: np.ndarray, k0: int, k1: int, t_lo: float, t_hi: float,
                      fps: float, series: np.ndarray | None = None) -> float | None:
    """First instant in [t_lo, t_hi] where the samples ``x`` change direction.

    ``x`` holds frames ``k0 - 1 .. k1 + 1`` (NaN where unknown), so a sign
    change of the first difference at frame ``k`` (``d[k-1] * d[k] <= 0``) can be
    seen at the interval's first and last frames too. The instant is that of
    the local two-sided model (:func:`_turn_instant`) fitted to `series` (the
    whole coordinate, frame-indexed) around ``k``, within ``_LOCAL_REACH`` frames
    of the parabola's vertex; where it cannot be fitted, the
    vertex of the parabola through frames ``k - 1, k, k + 1`` (within half a
    frame of ``k``; it leans towards the slow side of a lopsided turn).
    """
    d = np.diff(x)                                   # d[i] = x[i + 1] - x[i]
    d1, d2 = d[:-1], d[1:]                           # around frames k0 .. k1
    turn = np.flatnonzero((d1 * d2 <= 0) & np.isfinite(d1) & np.isfinite(d2))
    for i in turn:
        den = d1[i] - d2[i]
        offset = 0.5 * (d1[i] + d2[i]) / den if den != 0 else 0.0
        u = None if series is None else _turn_instant(series, k0 + i, offset, _LOCAL_REACH)
        t = (k0 + i + offset if u is None else u) / fps
        if t_lo - _EPS <= t <= t_hi + _EPS:
            return float(t)
    return None


def _slowest(x: np.ndarray, k0: int, k1: int, t_lo: float, t_hi: float, fps: float,
             series: np.ndarray | None = None) -> float:
    """Where a coordinate that never turns in the interval comes closest to stopping.

    ``x`` holds frames ``k0 - 1 .. k1 + 1`` (NaN where unknown); the first
    difference ``d[k] = x[k+1] - x[k]`` is the speed at ``k + 1/2``. The first
    local minimum of |d| (the coordinate touching zero speed without turning),
    inside [t_lo, t_hi], placed by the local two-sided model
    (:func:`_turn_instant`, which also describes a pass through zero speed)
    fitted to `series` around it, or where that cannot be fitted by the vertex
    of the parabola through the three differences around it; failing that,
    the end of the interval where |d| is smaller (the coordinate's extreme there).
    """
    d = np.diff(x)                                   # speed at frames k0 - 1/2 .. k1 + 1/2
    s = np.abs(d)
    for i in range(1, len(d) - 1):
        if np.isfinite(s[i - 1:i + 2]).all() and s[i] < s[i - 1] and s[i] <= s[i + 1]:
            den = d[i - 1] - 2 * d[i] + d[i + 1]
            offset = float(np.clip(0.5 * (d[i - 1] - d[i + 1]) / den, -0.5, 0.5)) if den else 0.0
            u = k0 - 0.5 + i + offset
            k = int(round(u))
            refined = None if series is None else _turn_instant(series, k, u - k, _LOCAL_REACH)
            for v in ((refined, u) if refined is not None else (u,)):
                if t_lo - _EPS <= v / fps <= t_hi + _EPS:
                    return v / fps
    inner = np.abs(np.diff(x[1:-1]))
    return (k0 if inner[0] <= inner[-1] else k1) / fps


def _fill_short_gaps(coords: np.ndarray, max_gap: int) -> tuple[np.ndarray, np.ndarray]:
    """Bridge runs of at most `max_gap` missing frames in each column of ``coords`` (n, k).

    The least-squares cubic through up to four measured samples on each side of
    the gap (linear when fewer than four in all); gaps at the ends of the recording and
    longer ones stay NaN. Returns the bridged copy and where it bridged.
    """
    out = coords.copy()
    bridged = np.zeros(coords.shape, dtype=bool)
    if max_gap < 1:
        return out, bridged
    n = len(coords)
    for c in np.flatnonzero(~np.isfinite(coords).all(axis=0)):
        ok = np.isfinite(coords[:, c])
        edges = np.flatnonzero(np.diff(np.r_[1, ok.astype(np.int8), 1]))
        for a, b in zip(edges[::2], edges[1::2]):    # frames a .. b-1 missing
            if b - a > max_gap or a == 0 or b == n:
                continue
            near = np.r_[np.flatnonzero(ok[:a])[-4:], b + np.flatnonzero(ok[b:])[:4]]
            frames = np.arange(a, b)
            if len(near) >= 4:
                poly = np.polynomial.Polynomial.fit(near, coords[near, c], 3)
                out[frames, c] = poly(frames)
            else:
                out[frames, c] = np.interp(frames, near, coords[near, c])
            bridged[frames, c] = True
    return out, bridged


def _value_at(coords: np.ndarray, u: float) -> np.ndarray:
    """The coordinates at sub-frame instant `u` (frames): the cubic through the four
    frames around it (Lagrange), linear between the two nearest where one of those
    is missing or outside the recording."""
    n = len(coords)
    f = min(int(np.floor(u)), n - 2)
    a = u - f
    if f >= 1 and f + 2 < n and np.isfinite(coords[f - 1:f + 3]).all():
        w = np.array([-a * (a - 1) * (a - 2) / 6, (a + 1) * (a - 1) * (a - 2) / 2,
                      -(a + 1) * a * (a - 2) / 2, (a + 1) * a * (a - 1) / 6])
        return w @ coords[f - 1:f + 3]
    if a == 0.0:
        return coords[f].copy()                     # on a frame: its neighbour may be missing
    return (1 - a) * coords[f] + a * coords[f + 1]


def find_targets(head: np.ndarray, markers: Sequence[str], fps: float,
                 phones: Sequence[Sequence[Any]], words: Sequence[Sequence[Any]] = (), *,
                 fiducials: Sequence[str] = FIDUCIALS, extend_frames: int = 2,
                 flags: np.ndarray | None = None, max_gap_frames: int = 8) -> TargetSearch:
    """Articulatory target of every phone: the first stationary point (Section 3.4).

    The phone interval ``[start_s, end_s)`` covers session frames ``k_a .. k_b``
    (``k / fps`` inside it); it is extended to start `extend_frames` frames
    earlier, at ``k_a - extend_frames``, to catch plosives whose closure comes
    before their sound. Among the 12 coordinates the one with the greatest
    displacement (max - min over those frames) decides. Its first stationary
    point there is a sign change of the first difference at some frame ``k``
    (``d[k-1] * d[k] <= 0``, ``d[k] = x[k+1] - x[k]``; the frames just outside
    the interval serve as neighbours), kept when it falls inside
    ``[(k_a - extend_frames) / fps, end_s]``. When the coordinate does not turn
    there (it moves one way all through), ``stationary`` is False and the target
    is where it comes closest to stopping: the first local minimum of |d| (a
    zero of the derivative that the samples only approach; ``d[k]`` is the
    speed at ``k + 1/2``); failing that, the end of the interval where it is
    slower, i.e. the coordinate's extreme there.

    Between frames, a turn (or a pass through zero speed) is placed by a local
    model fitted to the nine samples around it: on each side of the instant a
    cubic with zero slope there, each side with its own shape (the Hermite
    cubic of Eq. 1 seen from a target), so that a fast approach and a slow
    release are both followed. The three-sample parabola used before leans
    towards the slow side of such a lopsided turn (word-final vowels came out
    13 ms late on the simulator); it remains the estimate where a sample of the
    nine is missing. The 12 values at ``target_s`` are the cubic through the
    four frames around it (linear next to a missing frame).

    Gaps of at most `max_gap_frames` missing frames are bridged for the search
    (a cubic through the measured samples around them); the target then
    names the fiducials concerned in ``filled``, as it names those whose
    positions near it the trajectories flag ``filled`` or ``uncertain``
    (`flags`), so that no interpolated or doubtful position feeds a target
    unannounced. Longer gaps leave the phone unresolved, with the reason.

    Parameters
    ----------
    head : (n_frames, n_markers, 3) ndarray
        Marker positions in the head frame, mm, per session frame; NaN where missing.
    markers : sequence of str
        Names of the columns of `head`.
    fps : float
        Frame rate: session frame k is at k / fps s.
    phones : sequence of [start_s, end_s, ipa]
        The phone tier; pauses (label ``""``) are skipped and counted.
    words : sequence of [start_s, end_s, label]
        The word tier: a phone belongs to the word holding its midpoint, and its
        `left` / `right` are its neighbours in that word (None at the word's edges),
        as truth.json's "realisations".
    fiducials : sequence of 4 str
        The markers whose x, y, z make the 12-D target, in order.
    extend_frames : int
        Frames by which each interval is extended backwards (the paper's two).
    flags : (n_frames, n_markers) ndarray of int, optional
        The trajectories' quality bits (:data:`~analysis.markers.TRACK_FLAGS`).
    max_gap_frames : int
        Longest run of missing frames the search bridges (0: none). The default,
        8 (160 ms at 50 frames/s), gave every phone of the simulated full corpus
        a target through the pipeline (7 of 366 had none with no bridging); the
        bridged ones there were within 1 frame in 82 % of cases, against 93 %
        for all.

    Returns
    -------
    TargetSearch
        The targets, the phones left without one (a missing trajectory sample in
        the interval, or an interval outside the recording) with the reason, and
        the number of pauses skipped.

    Raises
    ------
    WorkbenchError
        When a fiducial is not among `markers`, `head` is not (n, m, 3), or `fps`
        is not positive.

    References
    ----------
    De Martino, Magalhães, Violaro (2006), Section 3.4 and Fig. 4.

    Examples
    --------
    >>> t = np.arange(50) / 50.0
    >>> head = np.zeros((50, 4, 3))
    >>> head[:, 3, 1] = -5.0 * np.cos(2 * np.pi * (t - 0.3))   # P4 y lowest at 0.3 s
    >>> found = find_targets(head, ["P1", "P2", "P3", "P4"], 50.0,
    ...                      [[0.0, 0.2, ""], [0.2, 0.5, "a"]], [[0.2, 0.5, "pa"]])
    >>> tg = found.targets[0]
    >>> (tg.marker, tg.axis, round(tg.target_s, 3), tg.stationary, found.n_silence)
    ('P4', 'y', 0.3, True, 1)
    """
    head = np.asarray(head, dtype=float)
    if head.ndim != 3 or head.shape[2] != 3:
        raise WorkbenchError(f"trajectories must be (n_frames, n_markers, 3), got {head.shape}")
    if not fps > 0:
        raise WorkbenchError(f"frame rate must be positive, got {fps!r}")
    markers = list(markers)
    if len(markers) != head.shape[1]:
        raise WorkbenchError(f"{len(markers)} marker names for {head.shape[1]} trajectory columns")
    missing = [m for m in fiducials if m not in markers]
    if missing:
        raise WorkbenchError(f"the trajectories hold no {', '.join(missing)} "
                             f"(markers: {', '.join(markers)})")
    fiducials = tuple(fiducials)
    n = head.shape[0]
    columns = [markers.index(m) for m in fiducials]
    measured = head[:, columns, :].reshape(n, 3 * len(fiducials))
    coords, bridged = _fill_short_gaps(measured, int(max_gap_frames))
    doubtful = bridged.reshape(n, len(fiducials), 3).any(axis=2)
    if flags is not None:
        flags = np.asarray(flags)
        if flags.shape != head.shape[:2]:
            raise WorkbenchError(f"flags must be (n_frames, n_markers) = {head.shape[:2]}, "
                                 f"got {flags.shape}")
        doubtful |= (flags[:, columns] & (TRACK_FLAGS["filled"] | TRACK_FLAGS["uncertain"]
                                          | TRACK_FLAGS["doubtful"])) > 0
    padded = np.full((n + 2, coords.shape[1]), np.nan)
    padded[1:-1] = coords                            # padded[k + 1] is frame k
    phone_rows = _rows(phones, "phones")
    word_rows = _rows(words, "words")
    spoken_words = [w for w in word_rows if w[2].strip() != SILENCE]
    speech = [p for p in phone_rows if p[2].strip() != SILENCE]
    owner = _word_of(speech, word_rows)
    targets: list[Target] = []
    unresolved: list[Unresolved] = []
    for i, ((start, end, ipa), w) in enumerate(zip(speech, owner)):
        word = spoken_words[w][2] if w >= 0 else ""
        left = speech[i - 1][2] if i > 0 and w >= 0 and owner[i - 1] == w else None
        right = speech[i + 1][2] if i + 1 < len(speech) and w >= 0 and owner[i + 1] == w else None
        k_a = math.ceil(start * fps - _EPS)
        k_b = math.ceil(end * fps - _EPS) - 1
        k0, k1 = max(k_a - extend_frames, 0), min(k_b, n - 1)

        def skip(reason: str) -> None:
            unresolved.append(Unresolved(word, w, ipa, start, end, reason))

        if k1 - k0 < 1:
            skip(f"fewer than two frames of trajectories in the interval (frames "
                 f"{k_a - extend_frames}-{k_b}, recording has {n})")
            continue
        window = coords[k0:k1 + 1]
        bad = ~np.isfinite(window)
        if bad.any():
            rows, cols = np.nonzero(bad)
            names = sorted({fiducials[c // 3] for c in cols})
            skip(f"no 3D position of {', '.join(names)} in {_frames_text(rows + k0)}"
                 + (f" (a gap longer than {max_gap_frames} frames)" if max_gap_frames > 0 else ""))
            continue
        c = int(np.argmax(np.ptp(window, axis=0)))
        x = padded[k0:k1 + 3, c]                     # frames k0 - 1 .. k1 + 1
        t = _first_stationary(x, k0, k1, k0 / fps, end, fps, coords[:, c])
        stationary = t is not None
        if t is None:
            t = _slowest(x, k0, k1, k0 / fps, end, fps, coords[:, c])
        u = t * fps
        value = _value_at(coords, u)
        if not np.isfinite(value).all():
            names = sorted({fiducials[c // 3] for c in np.flatnonzero(~np.isfinite(value))})
            skip(f"no 3D position of {', '.join(names)} next to the target at {t:.3f} s "
                 f"(frame {u:.1f}), beside a gap longer than {max_gap_frames} frames")
            continue
        near = slice(max(min(k0, int(u) - _LOCAL_SAMPLES), 0),
                     min(max(k1, int(u) + _LOCAL_SAMPLES + 1), n - 1) + 1)
        filled = tuple(m for j, m in enumerate(fiducials) if doubtful[near, j].any())
        targets.append(Target(word=word, word_index=w, phone=ipa, left=left, right=right,
                              start_s=start, end_s=end, target_s=float(t),
                              frame=int(round(u)), marker=fiducials[c // 3], axis=AXES[c % 3],
                              target=tuple(float(v) for v in value), stationary=stationary,
                              filled=filled))
    return TargetSearch(targets=targets, unresolved=unresolved,
                        n_silence=len(phone_rows) - len(speech))


# -- the step on a session -------------------------------------------------------------

def targets_session(session, store, *, extend_frames: int = 2,
                    progress: Progress = None) -> TargetSearch:
    """Find the targets of a session's stored trajectories and segmentation and store them.

    Stores ``store.put_targets(search.records())`` (replacing earlier ones) and a
    line in the project's history.

    Parameters
    ----------
    session : Session
    store : ProjectStore
        Holding ``trajectories`` (the ``head`` array) and the ``current`` segmentation.
    extend_frames : int
        As in :func:`find_targets`.
    progress : callable, optional
        ``progress(done, total)``; returning False cancels (:class:`~analysis.errors.Cancelled`).

    Returns
    -------
    TargetSearch

    Raises
    ------
    WorkbenchError
        When the project holds no trajectories (run ``visemes reconstruct``) or no
        segmentation (run ``visemes segment``).
    """
    report(progress, 0, 2)
    got = store.get_arrays("trajectories")
    if got is None or "head" not in got[0]:
        raise WorkbenchError("no 3D trajectories: triangulate first (`visemes reconstruct`, "
                             "or Triangulate in the window's calibration panel)",
                             path=session.project_path)
    seg = store.get_segmentation()
    if not seg or not any(str(p[2]).strip() for p in seg.get("phones", [])):
        raise WorkbenchError("no phone segmentation: run `visemes segment` first",
                             path=session.project_path)
    arrays, meta = got
    search = find_targets(arrays["head"], meta.get("markers", session.markers),
                          float(meta.get("fps", session.fps)), seg["phones"], seg.get("words", []),
                          extend_frames=extend_frames, flags=arrays.get("flags"))
    report(progress, 1, 2)
    store.put_targets(search.records())
    store.log("targets", f"{len(search.targets)} targets "
              f"({sum(not t.stationary for t in search.targets)} without a stationary point, "
              f"{sum(bool(t.filled) for t in search.targets)} near filled positions), "
              f"{len(search.unresolved)} phones without one, {search.n_silence} pauses skipped")
    if progress is not None:
        progress(2, 2)
    return search


def write_targets_csv(path: str | Path, records: Sequence[dict[str, Any]]) -> Path:
    """Write ``targets.csv`` (:data:`CSV_COLUMNS`, one row per target record), atomically.

    ``viseme`` is the record's ``viseme`` when it has one (after clustering), else empty;
    ``filled`` names the fiducials whose positions near the target were filled, uncertain or
    doubtful, separated by spaces (empty when every one was measured).
    """
    path = Path(path)
    with atomic_text(path, newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for r in records:
            w.writerow([r["word"], r["phone"], r["left"] or "", r["right"] or "",
                        f"{r['start_s']:.6f}", f"{r['end_s']:.6f}", f"{r['target_s']:.6f}",
                        r["marker"], r["axis"]] + [f"{v:.4f}" for v in r["target"]]
                       + [r.get("viseme") or "", " ".join(r.get("filled") or ())])
    return path


def viseme_names(store, records: Sequence[dict[str, Any]]) -> list[str | None]:
    """The viseme of each target record after clustering and a person's edits (None where
    there is no clustering, it is out of date, or the record is outside every word)."""
    from analysis.visemes.build import clustering_out_of_date, session_realisations
    from analysis.visemes.decisions import apply_edits

    clustering = store.get_clustering()
    if clustering is None or clustering_out_of_date(store):
        return [None] * len(records)
    reals = session_realisations(store)
    visemes = apply_edits(clustering, list(store.viseme_edits()), reals)
    name_of = {m: name for name, v in visemes.visemes.items() for m in v["members"]}
    name_of.update({m: a["viseme"] for a in visemes.assignments for m in a["members"]})
    ids = iter(r.id for r in reals)
    return [name_of.get(next(ids)) if int(r["word_index"]) >= 0 else None for r in records]


def export_targets(session, store, out_dir: str | Path) -> list[Path]:
    """Write ``targets.csv`` into `out_dir` if the project holds targets (else nothing).

    The ``viseme`` column holds each target's viseme when the project holds a clustering
    made from these targets (after a person's decisions), else it is empty.
    """
    records = store.get_targets()
    if not records:
        return []
    records = [{**r, "viseme": name} for r, name in zip(records, viseme_names(store, records))]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [write_targets_csv(out / "targets.csv", records)]
