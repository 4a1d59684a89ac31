"""Mouth cues for 2D animators, in Rhubarb Lip Sync's TSV and JSON forms.

Rhubarb Lip Sync names nine mouth shapes: A closed (P B M), B slightly open with
clenched teeth (most consonants, EE), C open (EH, AE), D wide open (AA), E slightly
rounded (AO, ER), F puckered (UW, OW, W), G upper teeth on the lower lip (F, V), H
tongue raised (L), X idle (rest). Each phone of an animation gets one shape
(:func:`mouth_shape`):

- a pause is X; the bilabials [p b m] are A, the labiodentals [f v] G, the laterals
  [l ʎ] H (by the phone, or the database phoneme that stands for it);
- any other phone by the mouth the animation gives it at its target instant, measured
  against rest and scaled by the mouth's rest width W (the distance between P2 and the
  midsagittal plane, doubled; 52 mm on the simulated speaker): rounded (protrusion of
  the lips at least 0.048 W and the corner drawn in by at least 0.029 W) is F, or E when
  the lips are also apart by at least 0.077 W more than at rest; otherwise by how far
  the lips are apart: D from 0.17 W, C from 0.077 W, B below.

A cue starts at its phone's acoustic start, or at its target when the target comes
first (a bilabial closure precedes the burst); consecutive equal shapes are one cue.
Times are written to 0.01 s, as Rhubarb does; the TSV's last line is the end of the
animation with X.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analysis.animation.synthesis import Animation
from analysis.session.files import atomic_text
from analysis.visemes.tables import GROUP_OF

__all__ = ["Cue", "SHAPES", "mouth_shape", "mouth_cues", "write_cues_tsv", "write_cues_json",
           "read_cues_tsv"]

SHAPES = ("A", "B", "C", "D", "E", "F", "G", "H", "X")
"""Rhubarb Lip Sync's mouth shapes."""

_BY_GROUP = {"p b m": "A", "f v": "G", "l": "H", "ʎ ɲ": "H"}
ROUND_PROTRUSION, ROUND_CORNER, APART_C, APART_D = 0.048, 0.029, 0.077, 0.17
"""Thresholds of :func:`mouth_shape`, in units of the rest mouth width."""


@dataclass(frozen=True)
class Cue:
    """One mouth cue: ``start``, ``end`` (s) and its ``value`` (a shape of :data:`SHAPES`)."""

    start: float
    end: float
    value: str


def mouth_shape(markers: np.ndarray, rest: np.ndarray, *, midline_x: float = 0.0) -> str:
    """The Rhubarb shape of a mouth posture (B, C, D, E or F; see the module docstring).

    Parameters
    ----------
    markers : (4, 3) ndarray
        P1..P4, head frame, mm.
    rest : (4, 3) ndarray
        P1..P4 at rest.
    midline_x : float
        x of the midsagittal plane (the TMJ centre's).
    """
    m, r = np.asarray(markers, float), np.asarray(rest, float)
    width = 2.0 * abs(r[1, 0] - midline_x)
    apart = ((m[0, 1] - m[2, 1]) - (r[0, 1] - r[2, 1])) / width
    protrusion = 0.5 * ((m[0, 2] - r[0, 2]) + (m[2, 2] - r[2, 2])) / width
    corner = (abs(m[1, 0] - midline_x) - abs(r[1, 0] - midline_x)) / width
    if protrusion >= ROUND_PROTRUSION and corner <= -ROUND_CORNER:
        return "E" if apart >= APART_C else "F"
    if apart >= APART_D:
        return "D"
    return "C" if apart >= APART_C else "B"


def _shape_of(animation: Animation, phone, stand_in: str | None) -> str:
    if phone.is_pause:
        return "X"
    for label in (phone.phone, stand_in):
        shape = _BY_GROUP.get(GROUP_OF.get(label or "", ""))
        if shape:
            return shape
    t = phone.target_s if np.isfinite(phone.target_s) else 0.5 * (phone.start_s + phone.end_s)
    k = int(np.clip(round(t * animation.fps), 0, animation.n_frames - 1))
    return mouth_shape(animation.positions[k], animation.rest,
                       midline_x=float(animation.tmj.centre[0]))


def mouth_cues(animation: Animation) -> list[Cue]:
    """The animation's mouth cues, tiling ``[0, duration]`` (times to 0.01 s)."""
    stand = {(s.phone, s.start_s): s.used for s in animation.substitutions}
    end = np.floor(animation.duration * 100 + 1e-6) / 100
    marks: list[tuple[float, str]] = [(0.0, "X")]
    for p in animation.phones:
        shape = _shape_of(animation, p, stand.get((p.phone, p.start_s)))
        start = p.start_s
        if not p.is_pause and np.isfinite(p.target_s):
            start = min(start, p.target_s)
        marks.append((min(max(round(start, 2), 0.0), end), shape))
    cues: list[Cue] = []
    for i, (t, shape) in enumerate(marks):
        t_next = marks[i + 1][0] if i + 1 < len(marks) else end
        t_next = max(t_next, t)
        if cues and cues[-1].end > t:
            t = cues[-1].end
        if t_next <= t:
            continue
        if cues and cues[-1].value == shape:
            cues[-1] = Cue(cues[-1].start, t_next, shape)
        else:
            cues.append(Cue(t, t_next, shape))
    if not cues:
        cues.append(Cue(0.0, end, "X"))
    return cues


def write_cues_tsv(animation: Animation, path: str | Path) -> Path:
    """Rhubarb's TSV: ``start<TAB>shape`` per cue, then ``end<TAB>X``."""
    cues = mouth_cues(animation)
    lines = [f"{c.start:.2f}\t{c.value}\n" for c in cues]
    lines.append(f"{cues[-1].end:.2f}\tX\n")
    path = Path(path)
    with atomic_text(path, newline="") as fh:
        fh.write("".join(lines))
    return path


def write_cues_json(animation: Animation, path: str | Path) -> Path:
    """Rhubarb's JSON: ``metadata`` (soundFile, duration) and ``mouthCues`` (start, end, value)."""
    cues = mouth_cues(animation)
    data = {"metadata": {"soundFile": str(animation.audio_path) if animation.audio_path else "",
                         "duration": cues[-1].end},
            "mouthCues": [{"start": c.start, "end": c.end, "value": c.value} for c in cues]}
    path = Path(path)
    with atomic_text(path) as fh:
        fh.write(json.dumps(data, indent=2, ensure_ascii=False) + "\n")
    return path


def read_cues_tsv(path: str | Path) -> list[Cue]:
    """Cues from a Rhubarb TSV file (the last line closes the last cue)."""
    rows = []
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        if line.strip():
            t, shape = line.split("\t")
            rows.append((float(t), shape.strip()))
    return [Cue(a[0], b[0], a[1]) for a, b in zip(rows, rows[1:])]
