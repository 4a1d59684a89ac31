"""Planted context-dependent visemes and the face-marker trajectories they drive.

Each phone realisation gets the viseme that the paper's Tables 1 and 2 give
its context (``/work/shared/paper/tables.md``), a target instant relative to
its acoustic interval (bilabial closures before the acoustic onset, Section
3.4) and realisation noise. A viseme is planted as a vector of articulatory
parameters (jaw opening, jaw slide, lip protrusion, spreading, lip heights);
the parameters are interpolated between targets with the Hermite cubic of
Eq. (1) (zero derivative at every target), and the markers follow from them:

- the jaw rotates about the TMJ centre C(t0) in the midsagittal plane and the
  centre translates along the jaw's radius, so Eqs. (2)-(4) recover the angle
  and translation exactly from P4;
- the lower lip P3 is carried by the jaw (Eqs. 5-7) plus its own motion
  (Section 4.2); the upper lip P1 moves on its own (Section 4.3); the mouth
  corners P2, P2b spread, protrude and follow part of the jaw.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from analysis.animation.hermite import hermite
from analysis.animation.lips import lower_lip_jaw
from analysis.animation.tmj import TMJMotion, chin_from_tmj
from analysis.simulate.corpus import Word
from analysis.simulate.geometry import FaceModel
from analysis.visemes.tables import POST_TONIC, paper_contexts, paper_viseme_of

PARAMS = ("open", "slide", "protrusion", "spread", "upper", "lower_y", "lower_z", "corner_y")
"""Articulatory parameters (mm): chin opening along its arc, TMJ slide along the jaw
radius, lip protrusion, mouth-corner spreading (each side), upper-lip height, the
lower lip's own height and extra depth, mouth-corner height."""

# Planted viseme targets as articulatory parameters, in the order of PARAMS.
VISEME_PARAMS: dict[str, tuple[float, ...]] = {
    "rest": (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    # consonants (Table 2)
    "p1": (1.0, 0.0, 0.5, 0.0, -1.5, 2.5, 0.0, 0.0),
    "p2": (1.0, 0.0, 4.5, -3.5, -1.0, 2.5, 0.5, 0.0),
    "f1": (2.0, 0.0, -0.5, 0.5, 0.5, 3.0, -4.0, 0.0),
    "f2": (2.0, 0.0, 2.5, -3.0, 1.5, 3.0, -2.0, 0.0),
    "t1": (3.0, 0.0, 0.0, 1.0, 0.5, 0.0, 0.0, 0.0),
    "t2": (7.0, 0.5, -0.5, 1.5, 0.5, 0.0, 0.0, -0.5),
    "s1": (2.0, 0.0, 0.0, 2.0, 0.5, 0.0, 0.0, 0.0),
    "s2": (2.0, 0.0, 4.0, -3.0, 0.5, 0.0, 0.5, 0.0),
    "l1": (4.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0),
    "l2": (7.5, 0.5, 0.0, 1.5, 0.0, 0.0, 0.0, -0.5),
    "l3": (4.0, 0.0, 5.0, -3.5, 0.0, 0.0, 0.5, 0.0),
    "l4": (2.5, 0.0, 2.0, -1.5, 1.5, 1.0, 0.0, 0.5),
    "ʃ1": (2.5, 0.0, 3.0, -1.0, 1.0, 0.0, 0.0, 0.0),
    "ʃ2": (2.5, 0.0, 6.5, -4.0, 1.0, 0.0, 1.0, 0.0),
    "ʎ1": (3.5, 0.0, 0.0, 1.5, 0.0, 0.0, 0.0, 0.0),
    "ʎ2": (3.5, 0.0, 4.5, -3.0, 0.0, 0.0, 0.5, 0.0),
    "ʎ3": (2.0, 0.0, 2.0, -1.0, 1.5, 1.5, 0.0, 0.5),
    "k1": (4.0, 0.0, 0.0, 1.5, 0.0, 0.0, 0.0, 0.0),
    "k2": (8.5, 0.5, -0.5, 1.0, 0.0, 0.0, 0.0, -0.5),
    "k3": (4.0, 0.0, 4.5, -3.0, 0.0, 0.0, 0.5, 0.0),
    "r1": (4.5, 0.0, 0.5, 0.5, 0.0, 0.0, 0.0, 0.0),
    "r2": (4.5, 0.0, 4.5, -3.0, 0.0, 0.0, 0.5, 0.0),
    # vowels (Table 1)
    "i1": (3.0, 0.0, -1.0, 3.5, 0.5, 0.0, 0.0, 0.5),
    "i2": (1.5, 0.0, 0.0, 1.5, 2.0, 1.0, 0.0, 0.5),
    "a": (11.0, 1.5, -0.5, 1.5, 0.5, 0.0, 0.0, -1.0),
    "u": (3.5, 0.0, 5.5, -4.5, 0.0, 0.0, 0.5, 0.0),
    "ɪ": (2.0, 0.0, -0.5, 2.0, 0.5, 0.0, 0.0, 0.0),
    "ɐ": (5.5, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0),
    "ʊ": (2.5, 0.0, 3.5, -3.0, 0.0, 0.0, 0.0, 0.0),
    # non-extreme vowels, planted near the viseme the paper assigns them to
    "e": (5.0, 0.0, 0.0, 1.2, 0.3, 0.0, 0.0, 0.0),
    "ɛ": (9.5, 1.0, -0.3, 1.5, 0.5, 0.0, 0.0, -0.5),
    "ɔ": (6.5, 0.0, 1.2, -0.8, 0.0, 0.0, 0.0, 0.0),
    "o": (3.8, 0.0, 5.2, -4.2, 0.0, 0.0, 0.5, 0.0),
}

PLANTED_LOST: dict[str, str] = {"aʎi": "ʎ1", "uʎi": "ʎ1", "uʎe": "ʎ1"}
"""Visemes planted in the contexts whose viseme the OCR of Table 2 lost (``OCR_LOST``): the
viseme of the nearest pattern."""

CONSONANT_VISEMES: dict[str, str] = {
    ctx: v for ph in "pftslʃʎkr" for ctx, v in paper_contexts(ph).items()} | PLANTED_LOST
"""Planted consonant visemes: context ``"[left]C[right]"`` -> viseme, the paper's Table 2
(:data:`analysis.visemes.tables.PAPER_VISEMES`) completed by :data:`PLANTED_LOST`."""
CONSONANTS = frozenset("ptkfsʃlʎɣɾ")
BILABIALS = frozenset("pbm")
PLOSIVES = frozenset("ptkbdg")

NOISE_MM = np.array([0.35, 0.1, 0.3, 0.25, 0.2, 0.25, 0.2, 0.15])


def viseme_of(phones: tuple[str, ...], i: int) -> tuple[str, str]:
    """The planted viseme of phone `i` of a word, and its context label.

    Parameters
    ----------
    phones : tuple of str
        The word's IPA phones, e.g. ``("p", "a", "p", "ɐ")``.
    i : int

    Returns
    -------
    viseme : str
        e.g. ``"p1"``; vowels by Table 1 (``"i1"``, ``"i2"``, ``"a"``, ``"u"``,
        ``"ɪ"``, ``"ɐ"``, ``"ʊ"``), non-extreme vowels by their own symbol.
    context : str
        The context as the tables write it, e.g. ``"ipe"`` or ``"pi"``.
    """
    ph = phones[i]
    left = phones[i - 1] if i > 0 else ""
    right = phones[i + 1] if i + 1 < len(phones) else ""
    if ph in CONSONANTS:
        r = POST_TONIC.get(right, right)
        ctx = left + ph + r
        if ctx not in CONSONANT_VISEMES:
            raise KeyError(f"no planted viseme for the context [{ctx}]")
        return CONSONANT_VISEMES[ctx], ctx
    ctx = left + ph + right
    if ph in VISEME_PARAMS:
        return ph, ctx
    if ph == "i":
        return paper_viseme_of(ph, left, right), ctx
    raise KeyError(f"no planted viseme for the phone [{ph}]")


@dataclass
class Realisation:
    """One planted phone realisation (a row of truth.json "realisations")."""

    word: str
    word_index: int
    phone: str
    start_s: float
    end_s: float
    left: str | None
    right: str | None
    viseme: str
    context: str
    target_s: float
    params: np.ndarray
    target: np.ndarray = field(default_factory=lambda: np.zeros(12))

    def to_dict(self) -> dict:
        """This realisation as its ``truth.json`` ``realisations`` entry (times rounded)."""
        return {"word": self.word, "word_index": self.word_index, "phone": self.phone,
                "start_s": round(self.start_s, 5), "end_s": round(self.end_s, 5),
                "left": self.left, "right": self.right, "viseme": self.viseme,
                "context": self.context, "target_s": round(self.target_s, 5),
                "target": [round(float(v), 4) for v in self.target],
                "params": {k: round(float(v), 4) for k, v in zip(PARAMS, self.params)}}


def target_instant(phone: str, start_s: float, end_s: float, fps: float,
                   rng: np.random.Generator) -> float:
    """A realistic instant for a phone's articulatory target (Section 3.4).

    Bilabial closures come 8-22 ms before the acoustic onset (inside the two
    frames by which the analysis extends the interval); other plosives early in
    the interval; fricatives, liquids and vowels near a third of the way in.
    """
    dur = end_s - start_s
    if phone in BILABIALS:
        return start_s - rng.uniform(0.008, min(0.022, 1.5 / fps))
    if phone in PLOSIVES:
        return start_s + rng.uniform(0.12, 0.25) * dur
    return start_s + rng.uniform(0.3, 0.45) * dur


def plan_word(word: Word, word_index: int, phones_s: list[tuple[float, float, str]], fps: float,
              rng: np.random.Generator, *, noise_scale: float = 1.0) -> list[Realisation]:
    """Planted realisations of one spoken word.

    Parameters
    ----------
    word : Word
    word_index : int
        Position of the word in the session.
    phones_s : list of (start_s, end_s, ipa)
        The word's phones on the session clock, in order (``word.phones``).
    fps : float
        Frame rate: targets are kept at least 2.5 frames apart, and the previous
        target before this phone's interval extended by two frames.
    rng : numpy.random.Generator
    noise_scale : float
        Multiplies the realisation noise (0 for exact viseme targets).
    """
    phones = tuple(p for _, _, p in phones_s)
    ts = [target_instant(ph, s, e, fps, rng) for s, e, ph in phones_s]
    for i in range(1, len(ts)):
        window = phones_s[i][0] - 2.25 / fps
        if ts[i - 1] > window:
            ts[i - 1] = max(window, phones_s[i - 1][0] - 1.75 / fps)
    for i in range(1, len(ts)):
        ts[i] = max(ts[i], ts[i - 1] + 2.0 / fps)
    out: list[Realisation] = []
    for i, ((s, e, ph), t) in enumerate(zip(phones_s, ts)):
        vis, ctx = viseme_of(phones, i)
        params = np.array(VISEME_PARAMS[vis]) + noise_scale * rng.normal(0.0, NOISE_MM)
        out.append(Realisation(word=word.word, word_index=word_index, phone=ph, start_s=s, end_s=e,
                               left=phones[i - 1] if i > 0 else None,
                               right=phones[i + 1] if i + 1 < len(phones) else None,
                               viseme=vis, context=ctx, target_s=float(t), params=params))
    return out


@dataclass
class Articulation:
    """Face-marker trajectories and the jaw and lip quantities behind them, per session frame.

    Attributes
    ----------
    markers : (n_frames, 5, 3) ndarray
        P1, P2, P3, P4, P2b in the head frame, mm.
    params : (n_frames, 8) ndarray
        Articulatory parameters (:data:`PARAMS`).
    jaw_angle : (n_frames,) ndarray
        Angle of P4 about the TMJ centre at rest, ``atan2(z4 - cz, y4 - cy)``, radians
        (Eq. 2 written with atan2, so that Eq. 3 holds with it).
    tmj_translation : (n_frames, 2) ndarray
        Translation (y, z) of the TMJ centre, mm (Eq. 3).
    lower_lip_own : (n_frames, 3) ndarray
        ``P3 - R3 - C(t0)``: the lower lip's motion other than the jaw's (Section 4.2).
    """

    markers: np.ndarray
    params: np.ndarray
    jaw_angle: np.ndarray
    tmj_translation: np.ndarray
    lower_lip_own: np.ndarray
    jaw_angle_rest: float = 0.0
    tmj_centre: np.ndarray = field(default_factory=lambda: np.zeros(3))


def markers_from_params(params: np.ndarray, face: FaceModel) -> Articulation:
    """Face markers from articulatory parameters.

    Parameters
    ----------
    params : (n, 8) ndarray
    face : FaceModel

    Returns
    -------
    Articulation
    """
    p = np.atleast_2d(params)
    n = len(p)
    c = face.tmj_centre
    rest = face.rest
    d4 = rest[3, 1:] - c[1:]
    phi4_0 = np.arctan2(d4[1], d4[0])
    delta = p[:, 0] / face.r4
    phi4 = phi4_0 + delta
    u4 = np.stack([np.cos(phi4), np.sin(phi4)], axis=1)
    trans = p[:, 1:2] * u4                                          # along the jaw radius
    out = np.repeat(rest[None], n, axis=0).copy()
    out[:, 3, 1:] = chin_from_tmj(phi4, trans, c, face.r4)          # P4 (Eqs. 2-4 inverted)
    tmj = TMJMotion(theta=phi4, ty=trans[:, 0], tz=trans[:, 1], centre=c, r4=face.r4,
                    theta_rest=float(phi4_0))
    r3 = lower_lip_jaw(tmj, rest[2])                                # Eqs. 5-7
    own3 = np.stack([np.zeros(n), p[:, 5], 0.9 * p[:, 2] + p[:, 6]], axis=1)
    out[:, 2, 1:] = c[1:] + r3 + own3[:, 1:]
    out[:, 2, 0] = rest[2, 0]
    out[:, 0] += np.stack([np.zeros(n), p[:, 4], p[:, 2]], axis=1)  # P1 upper lip
    cd, sd = np.cos(0.45 * delta), np.sin(0.45 * delta)
    for k, side in ((1, 1.0), (4, -1.0)):                           # P2, P2b
        dy, dz = rest[k, 1] - c[1], rest[k, 2] - c[2]
        jaw = np.stack([dy * cd - dz * sd - dy, dy * sd + dz * cd - dz], axis=1) + 0.45 * trans
        out[:, k, 0] += side * p[:, 3]
        out[:, k, 1] += jaw[:, 0] + p[:, 7]
        out[:, k, 2] += jaw[:, 1] + 0.6 * p[:, 2]
    return Articulation(markers=out, params=p, jaw_angle=phi4, tmj_translation=trans,
                        lower_lip_own=own3, jaw_angle_rest=float(phi4_0), tmj_centre=c.copy())


def target_vector(params: np.ndarray, face: FaceModel) -> np.ndarray:
    """The 12-D target (x, y, z of P1, P2, P3, P4 in the head frame) of parameter rows, ``(n, 12)``."""
    return markers_from_params(params, face).markers[:, :4].reshape(-1, 12)


def articulate(realisations: list[Realisation], word_spans: list[tuple[float, float]],
               n_frames: int, fps: float, face: FaceModel, rng: np.random.Generator,
               *, noise_scale: float = 1.0) -> Articulation:
    """Marker trajectories over the whole session.

    Knots are every realisation's target plus rest postures before and after
    each word (0.18-0.3 s away), joined by :func:`hermite`.

    Parameters
    ----------
    realisations : list of Realisation
        In time order; their ``target`` is filled in here.
    word_spans : list of (start_s, end_s)
    n_frames : int
    fps : float
    face : FaceModel
    rng : numpy.random.Generator
    noise_scale : float
        Multiplies the small variation of the rest posture.
    """
    knots_t: list[float] = []
    knots_v: list[np.ndarray] = []
    rest = np.array(VISEME_PARAMS["rest"])
    by_word: dict[int, list[Realisation]] = {}
    for r in realisations:
        by_word.setdefault(r.word_index, []).append(r)
    last = -np.inf
    for w, (ws, we) in enumerate(word_spans):
        rs = by_word.get(w, [])
        before = ws - rng.uniform(0.18, 0.3)
        before_v = rest + noise_scale * rng.normal(0.0, 0.1, len(PARAMS))
        if rs:
            before = min(before, rs[0].target_s - 3.0 / fps)
        if before > last + 3.0 / fps:
            knots_t.append(before)
            knots_v.append(before_v)
        for r in rs:
            if r.target_s > last:
                knots_t.append(r.target_s)
                knots_v.append(r.params)
                last = r.target_s
        nxt = by_word.get(w + 1)
        limit = (nxt[0].target_s - 3.0 / fps) if nxt else np.inf
        after = min(max(we + rng.uniform(0.18, 0.3), last + 3.0 / fps), limit)
        after_v = rest + noise_scale * rng.normal(0.0, 0.1, len(PARAMS))
        if after > last + 1.0 / fps:       # short pauses keep no rest posture
            knots_t.append(after)
            knots_v.append(after_v)
            last = after
    if len(knots_t) < 2:
        knots_t, knots_v = [0.0, 1.0], [rest, rest]
    t = np.arange(n_frames) / fps
    params = hermite(np.array(knots_t), np.array(knots_v), t)
    if realisations:
        targets = target_vector(np.array([r.params for r in realisations]), face)
        for r, tv in zip(realisations, targets):
            r.target = tv
    return markers_from_params(params, face)
