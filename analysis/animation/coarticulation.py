"""Trajectories of P1..P4 from chosen visemes: the paper's method and the Cohen-Massaro baseline.

**The paper's method (Section 3.7).** Every phone contributes its context-dependent
viseme's 12-D target at its instant (``start + timing x duration``, Section 3.6); the
rest posture is a target before the first phone, after the last and in pauses; the
trajectory is the Hermite cubic of Eq. (1) between consecutive targets
(:func:`analysis.animation.hermite.hermite`, zero derivative at each).

Rest targets (:func:`paper_knots`): :data:`REST_S` (0.24 s) before a run of speech's
first phone starts and after its last ends (the simulated speaker leaves and reaches
rest 0.18-0.3 s from a word's edge); in a pause too short for both, one rest target at
its middle when the pause is at least :data:`MIN_PAUSE_S` long, none otherwise (the
mouth does not close in a short pause). Targets closer than :data:`MIN_GAP_S` are moved
apart (later ones later).

**The Cohen-Massaro model** (Cohen and Massaro 1993, the paper's ref. [16]). Every phone
has one context-independent target ``T_k`` for its phoneme ``k`` and a dominance
function centred at its target instant ``c``,

    ``D(t) = alpha_k exp(-theta_k |t - c|^power)``, ``theta_k`` anticipatory before
    ``c``, carry-over after it,

pauses a rest target (with the rest posture fixed) at the same rest instants; the
trajectory is the dominance-weighted average ``sum D_s T_s / sum D_s``. Its parameters
(``alpha``, two ``theta`` per phoneme, the targets, one ``power``) are fitted by least
squares (:func:`fit_cohen_massaro`): the targets in closed form (ridge towards the
database's mean viseme of the phoneme) inside a Levenberg-Marquardt-type search over
the dominance parameters (scipy's ``least_squares``, variable projection).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from analysis.animation.hermite import hermite
from analysis.animation.timeline import TimedPhone
from analysis.animation.visemedb import VisemeSet
from analysis.errors import WorkbenchError

__all__ = ["REST_S", "MIN_PAUSE_S", "MIN_GAP_S", "paper_knots", "paper_trajectory",
           "CohenMassaro", "cm_segments", "cm_trajectory", "fit_cohen_massaro", "REST_KEY"]

REST_S = 0.24
"""Seconds from a run of speech's edge to the rest posture."""

MIN_PAUSE_S = 0.15
"""A pause shorter than this keeps no rest target."""

MIN_GAP_S = 0.02
"""Targets are kept at least this far apart, s."""

REST_KEY = "rest"
"""The phoneme key of rest targets in the Cohen-Massaro model."""


def _runs(phones: Sequence[TimedPhone]) -> list[list[TimedPhone]]:
    """Runs of phones with a target, split at pauses."""
    runs: list[list[TimedPhone]] = [[]]
    for p in phones:
        if p.is_pause:
            if runs[-1]:
                runs.append([])
        elif np.isfinite(p.target_s):
            runs[-1].append(p)
    return [r for r in runs if r]


def _pauses_between(phones: Sequence[TimedPhone], a: float, b: float) -> float:
    """Total pause duration between instants a and b."""
    return sum(max(0.0, min(p.end_s, b) - max(p.start_s, a)) for p in phones if p.is_pause)


def knot_events(phones: Sequence[TimedPhone], *, rest_s: float = REST_S,
                min_pause_s: float = MIN_PAUSE_S,
                min_gap_s: float = MIN_GAP_S) -> list[tuple[float, str, str]]:
    """Target instants in order, as ``(time_s, phone, viseme)``; rest targets have viseme
    ``"rest"`` and phone ``""``."""
    runs = _runs(phones)
    events: list[list] = []
    for i, run in enumerate(runs):
        first, last = run[0], run[-1]
        before = min(first.start_s - rest_s, first.target_s - min_gap_s)
        if i == 0:
            events.append([before, "", "rest"])
        else:
            prev = runs[i - 1][-1]
            after_prev = max(prev.end_s + rest_s, prev.target_s + min_gap_s)
            if before - after_prev >= min_gap_s:
                events.append([after_prev, "", "rest"])
                events.append([before, "", "rest"])
            elif _pauses_between(phones, prev.end_s, first.start_s) >= min_pause_s:
                mid = 0.5 * (prev.end_s + first.start_s)
                lo, hi = prev.target_s + min_gap_s, first.target_s - min_gap_s
                if lo <= mid <= hi:
                    events.append([mid, "", "rest"])
        for p in run:
            events.append([p.target_s, p.phone, p.viseme])
        if i == len(runs) - 1:
            events.append([max(last.end_s + rest_s, last.target_s + min_gap_s), "", "rest"])
    for k in range(1, len(events)):
        events[k][0] = max(events[k][0], events[k - 1][0] + min_gap_s)
    return [tuple(e) for e in events]


def paper_knots(phones: Sequence[TimedPhone], db: VisemeSet, **options) -> tuple[np.ndarray, np.ndarray]:
    """Knots of the paper's trajectory: target instants ``(k,)`` and 12-D targets ``(k, 12)``.

    Parameters
    ----------
    phones : sequence of TimedPhone
        With visemes and target instants chosen
        (:func:`analysis.animation.choice.choose_visemes`).
    db : VisemeSet
    **options
        ``rest_s``, ``min_pause_s``, ``min_gap_s`` (module defaults).

    Raises
    ------
    WorkbenchError
        When no phone has a target.
    """
    events = knot_events(phones, **options)
    if not any(v != "rest" for _, _, v in events):
        raise WorkbenchError("no phone has a viseme in the database: nothing to animate")
    rest = db.rest.reshape(12)
    t = np.array([e[0] for e in events])
    v = np.array([rest if e[2] == "rest" else db.visemes[e[2]].target for e in events])
    return t, v


def paper_trajectory(phones: Sequence[TimedPhone], db: VisemeSet, times: np.ndarray,
                     **options) -> np.ndarray:
    """P1..P4 at `times` by the paper's method (Section 3.7, Eq. 1), ``(n, 4, 3)`` mm."""
    t, v = paper_knots(phones, db, **options)
    return hermite(t, v, np.asarray(times, dtype=float)).reshape(-1, 4, 3)


# ---- Cohen-Massaro ---------------------------------------------------------------------------

@dataclass
class CohenMassaro:
    """Fitted parameters of the Cohen-Massaro dominance model.

    Attributes
    ----------
    keys : list of str
        Phoneme keys (database phonemes, plus :data:`REST_KEY`).
    targets : (n_keys, 12) ndarray
        Context-independent targets, mm (the rest key's is the rest posture).
    alpha : (n_keys,) ndarray
        Dominance magnitudes.
    theta_before, theta_after : (n_keys,) ndarray
        Decay rates before (anticipation) and after (carry-over) the target instant, 1/s^power.
    power : float
        The exponent ``c`` of ``|t - centre|``.
    rms_mm : float
        RMS residual of the fit, mm per channel.
    """

    keys: list[str]
    targets: np.ndarray
    alpha: np.ndarray
    theta_before: np.ndarray
    theta_after: np.ndarray
    power: float = 1.0
    rms_mm: float = float("nan")
    index: dict[str, int] = field(default_factory=dict, repr=False)

    def __post_init__(self):
        self.index = {k: i for i, k in enumerate(self.keys)}

    def to_dict(self) -> dict:
        """JSON form (``save``/``load``)."""
        return {"model": "cohen-massaro", "keys": self.keys, "targets": self.targets.tolist(),
                "alpha": self.alpha.tolist(), "theta_before": self.theta_before.tolist(),
                "theta_after": self.theta_after.tolist(), "power": self.power,
                "rms_mm": self.rms_mm}

    @classmethod
    def from_dict(cls, data: dict, *, path=None) -> "CohenMassaro":
        """Parameters from :meth:`to_dict`'s form."""
        try:
            keys = [str(k) for k in data["keys"]]
            n = len(keys)
            arr = {k: np.asarray(data[k], dtype=float) for k in
                   ("targets", "alpha", "theta_before", "theta_after")}
            if arr["targets"].shape != (n, 12) or any(arr[k].shape != (n,) for k in
                                                       ("alpha", "theta_before", "theta_after")):
                raise ValueError("array sizes do not match the keys")
            return cls(keys, arr["targets"], arr["alpha"], arr["theta_before"],
                       arr["theta_after"], float(data["power"]), float(data.get("rms_mm", "nan")))
        except (KeyError, TypeError, ValueError) as exc:
            raise WorkbenchError(f"not Cohen-Massaro parameters: {exc}", path=path) from None

    def save(self, path: str | Path) -> Path:
        """Write the parameters as JSON (atomically)."""
        from analysis.session.files import atomic_text

        path = Path(path)
        with atomic_text(path) as fh:
            fh.write(json.dumps(self.to_dict(), indent=1) + "\n")
        return path

    @classmethod
    def load(cls, path: str | Path) -> "CohenMassaro":
        """Read parameters written by :meth:`save`."""
        path = Path(path)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise WorkbenchError(f"cannot read Cohen-Massaro parameters: {exc}", path=path) from None
        return cls.from_dict(data, path=path)


@dataclass(frozen=True)
class Segments:
    """The dominance segments of a timeline: centres ``(s,)`` and phoneme keys."""

    centres: np.ndarray
    keys: list[str]


def cm_segments(phones: Sequence[TimedPhone], db: VisemeSet, **options) -> Segments:
    """The segments of the Cohen-Massaro model: every phone with a target (keyed by the
    phoneme of its viseme) and the rest targets of :func:`knot_events`."""
    events = knot_events(phones, **options)
    keys = [REST_KEY if v == "rest" else db.visemes[v].phoneme for _, _, v in events]
    return Segments(np.array([e[0] for e in events]), keys)


def _pairs(centres: np.ndarray, times: np.ndarray, reach_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(frame, segment) index pairs within `reach_s` of each other (sorted centres)."""
    order = np.argsort(centres)
    c = centres[order]
    lo = np.searchsorted(c, times - reach_s, side="left")
    hi = np.searchsorted(c, times + reach_s, side="right")
    counts = hi - lo
    frame = np.repeat(np.arange(len(times)), counts)
    offset = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    return frame, order[np.repeat(lo, counts) + offset]


REACH_S = 0.6
"""Dominance is neglected beyond this distance from a segment's centre, s."""


def _weights(model_alpha, model_tb, model_ta, power, key_index, frame, seg, dt, n_frames,
             n_keys) -> np.ndarray:
    """Normalised dominance weights per (frame, key): ``(n_frames, n_keys)``."""
    k = key_index[seg]
    theta = np.where(dt < 0, model_tb[k], model_ta[k])
    d = model_alpha[k] * np.exp(-theta * np.abs(dt) ** power)
    total = np.bincount(frame, weights=d, minlength=n_frames)
    flat = np.bincount(frame * n_keys + k, weights=d / np.maximum(total[frame], 1e-300),
                       minlength=n_frames * n_keys)
    return flat.reshape(n_frames, n_keys)


def cm_trajectory(model: CohenMassaro, segments: Segments, times: np.ndarray) -> np.ndarray:
    """P1..P4 at `times` by the Cohen-Massaro model, ``(n, 4, 3)`` mm.

    Raises
    ------
    WorkbenchError
        For a segment whose phoneme the model was not fitted on.
    """
    times = np.asarray(times, dtype=float)
    missing = sorted({k for k in segments.keys if k not in model.index})
    if missing:
        raise WorkbenchError("the Cohen-Massaro parameters have no phoneme "
                             + ", ".join(f"[{k}]" for k in missing))
    key_index = np.array([model.index[k] for k in segments.keys])
    frame, seg = _pairs(segments.centres, times, REACH_S)
    dt = times[frame] - segments.centres[seg]
    w = _weights(model.alpha, model.theta_before, model.theta_after, model.power, key_index,
                 frame, seg, dt, len(times), len(model.keys))
    out = w @ model.targets
    lone = w.sum(axis=1) == 0       # no segment in reach: the nearest one holds
    if lone.any():
        near = np.argmin(np.abs(times[lone, None] - segments.centres[None]), axis=1)
        out[lone] = model.targets[key_index[near]]
    return out.reshape(-1, 4, 3)


def fit_cohen_massaro(examples: Sequence[tuple[Segments, np.ndarray, np.ndarray]], db: VisemeSet,
                      *, ridge: float = 1e-3, max_nfev: int = 30,
                      start: CohenMassaro | None = None) -> CohenMassaro:
    """Fit the Cohen-Massaro parameters by least squares to trajectories.

    Parameters
    ----------
    examples : sequence of (Segments, times (n,), values (n, 12))
        Each a stretch of speech: its segments (:func:`cm_segments`), sample instants and
        the measured P1..P4 there (head frame, mm).
    db : VisemeSet
        Gives the phoneme keys, the rest posture and the starting targets (the mean of
        each phoneme's visemes, weighted by members).
    ridge : float
        Weight of the pull of the targets towards those starting values (relative to the
        number of samples), which keeps phonemes seen rarely well posed.
    max_nfev : int
        Budget of function evaluations of the search over dominance parameters (each
        also costs a finite-difference Jacobian).
    start : CohenMassaro, optional
        Parameters to start the search from (a fit on more data); phonemes it lacks start
        from the defaults.

    Returns
    -------
    CohenMassaro
    """
    from scipy.optimize import least_squares
    from threadpoolctl import threadpool_limits

    keys = [REST_KEY] + sorted({k for s, _, _ in examples for k in s.keys if k != REST_KEY})
    index = {k: i for i, k in enumerate(keys)}
    n_keys = len(keys)
    t0 = np.zeros((n_keys, 12))
    t0[0] = db.rest.reshape(12)
    for k in keys[1:]:
        vs = db.of_phoneme(k)
        if not vs:
            raise WorkbenchError(f"no viseme of [{k}] in the database to start the fit from")
        m = np.array([v.members for v in vs], dtype=float)
        t0[index[k]] = (np.array([v.target for v in vs]) * m[:, None]).sum(0) / m.sum()
    frames, segs, dts, ys, kis = [], [], [], [], []
    base = 0
    seg_base = 0
    for s, times, values in examples:
        times = np.asarray(times, dtype=float)
        f, g = _pairs(s.centres, times, REACH_S)
        frames.append(f + base)
        segs.append(g + seg_base)
        dts.append(times[f] - s.centres[g])
        kis.append(np.array([index[k] for k in s.keys]))
        ys.append(np.asarray(values, dtype=float).reshape(len(times), 12))
        base += len(times)
        seg_base += len(s.keys)
    frame, seg, dt = np.concatenate(frames), np.concatenate(segs), np.concatenate(dts)
    key_index, y = np.concatenate(kis), np.concatenate(ys)
    n = len(y)
    lam = ridge * n / max(n_keys, 1)
    free = np.arange(1, n_keys)

    def unpack(x):
        alpha = np.exp(np.concatenate([[0.0], x[:n_keys - 1]]))
        tb = np.exp(x[n_keys - 1:2 * n_keys - 1])
        ta = np.exp(x[2 * n_keys - 1:3 * n_keys - 1])
        power = float(np.exp(x[-1]))
        return alpha, tb, ta, power

    def solve(x):
        alpha, tb, ta, power = unpack(x)
        w = _weights(alpha, tb, ta, power, key_index, frame, seg, dt, n, n_keys)
        rhs = y - w[:, :1] * t0[:1]          # the rest target is fixed
        wf = w[:, free]
        a = wf.T @ wf + lam * np.eye(len(free))
        b = wf.T @ rhs + lam * t0[free]
        targets = t0.copy()
        targets[free] = np.linalg.solve(a, b)
        return w, targets

    def residual(x):
        w, targets = solve(x)
        r = (w @ targets - y).ravel()
        return np.concatenate([r, np.sqrt(lam) * (targets[free] - t0[free]).ravel()])

    x0 = np.concatenate([np.zeros(n_keys - 1), np.full(n_keys, np.log(12.0)),
                         np.full(n_keys, np.log(12.0)), [0.0]])
    if start is not None:
        for i, k in enumerate(keys):
            j = start.index.get(k)
            if j is None:
                continue
            if i > 0:
                x0[i - 1] = np.log(start.alpha[j] / start.alpha[start.index.get(REST_KEY, 0)])
            x0[n_keys - 1 + i] = np.log(start.theta_before[j])
            x0[2 * n_keys - 1 + i] = np.log(start.theta_after[j])
        x0[-1] = np.log(start.power)
    lo = np.concatenate([np.full(n_keys - 1, -4.0), np.full(2 * n_keys, np.log(0.5)),
                         [np.log(0.5)]])
    hi = np.concatenate([np.full(n_keys - 1, 4.0), np.full(2 * n_keys, np.log(400.0)),
                         [np.log(2.5)]])
    x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
    with threadpool_limits(1):      # small matrices: BLAS threads only contend
        sol = least_squares(residual, x0, bounds=(lo, hi), x_scale=1.0, max_nfev=max_nfev,
                            method="trf")
        w, targets = solve(sol.x)
    alpha, tb, ta, power = unpack(sol.x)
    rms = float(np.sqrt(np.mean((w @ targets - y) ** 2)))
    return CohenMassaro(keys, targets, alpha, tb, ta, power, rms)
