"""``truth.json``: the ground truth of a simulated session (``docs/formats.md``).

Layout (other checks read it; more keys are added, never renamed, but for the
cameras' ``size``, now ``image_size`` as in ``calibration.json``: one camera format,
:func:`analysis.capture.cameras.camera_to_dict`, whose reader still takes ``size``)::

    {"version": 1, "fps": 50.0, "n_frames": N,
     "start_frame": {"left": 0, "right": 3},
     "cameras": {"left": {"K", "dist", "R", "t", "P", "image_size", "centre"}, ...},
     "markers": ["P1", "P2", "P3", "P4", "P2b", "R1", ..., "R15"],
     "head": {"P1": N x [x, y, z], ...}, "world": {...},
     "head_pose": N x {"R": 3x3, "t": [3]},          # world = R @ head + t
     "image": {"left": {"P1": N x ([u, v] or null)}, ...},
     "segmentation": {"words": [[s, e, label]], "phones": [[s, e, ipa]]},
     "realisations": [{"word", "word_index", "phone", "start_s", "end_s", "left", "right",
                       "viseme", "context", "target_s", "target": [12], "params": {...}}],
     "tmj": {"centre_rest", "r3", "r4", "angle": N, "translation": N x [ty, tz], ...},
     "lower_lip_own": N x [x, y, z], "face_rest": {"P1": [x, y, z], ...},
     "articulation": {"params": [...], "values": N x 8, "visemes": {name: [8]}},
     "seed", "corpus", "prompts", "options", "speech": {...}}

``tmj.angle`` is Eq. (2) written with atan2 (``atan2(z4 - cz, y4 - cy)``) so that
Eq. (3) holds with it; the TMJ centre translates along the jaw radius, so Eqs. (2)-(4)
applied to the head-frame P4 give back ``angle`` and ``translation`` exactly, and
Eqs. (5)-(7) on P3 leave ``lower_lip_own``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analysis.errors import WorkbenchError
from analysis.simulate.cameras import TruthCamera

TRUTH_VERSION = 1


def _rows(a: np.ndarray, digits: int) -> list:
    """Nested lists rounded to `digits`, NaN rows as ``None``."""
    a = np.round(np.asarray(a, dtype=float), digits)
    out = a.tolist()
    if a.ndim == 2:
        bad = ~np.all(np.isfinite(a), axis=1)
        for i in np.flatnonzero(bad):
            out[i] = None
    return out


def per_marker(arr: np.ndarray, markers: tuple[str, ...], digits: int = 4) -> dict:
    """``{marker: N x [..] or null}`` from an ``(N, n_markers, d)`` array with NaN for missing."""
    return {m: _rows(arr[:, j], digits) for j, m in enumerate(markers)}


def write_truth(path: Path, data: dict) -> None:
    """Write compact JSON (one line per top-level key) to `path`."""
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("{\n")
        items = list(data.items())
        for i, (k, v) in enumerate(items):
            fh.write(json.dumps(k) + ": " + json.dumps(v, ensure_ascii=False, separators=(",", ":")))
            fh.write(",\n" if i + 1 < len(items) else "\n")
        fh.write("}\n")


@dataclass
class Truth:
    """``truth.json`` as arrays.

    Attributes
    ----------
    fps : float
    markers : tuple of str
    start_frame : dict[str, int]
    cameras : dict[str, TruthCamera]
    head, world : (n_frames, n_markers, 3) ndarray
    head_R : (n_frames, 3, 3) ndarray
    head_t : (n_frames, 3) ndarray
    image : dict[str, (n_frames, n_markers, 2) ndarray]
        Distorted pixels, NaN where not visible.
    segmentation : dict
    realisations : list of dict
    raw : dict
        The whole file.
    """

    fps: float
    markers: tuple[str, ...]
    start_frame: dict[str, int]
    cameras: dict[str, TruthCamera]
    head: np.ndarray
    world: np.ndarray
    head_R: np.ndarray
    head_t: np.ndarray
    image: dict[str, np.ndarray]
    segmentation: dict
    realisations: list[dict]
    raw: dict

    @property
    def n_frames(self) -> int:
        """Number of session frames."""
        return len(self.head)

    def index(self, marker: str) -> int:
        """Column of `marker` in the per-marker arrays (``head``, ``world``, ``image``)."""
        return self.markers.index(marker)

    def targets(self) -> np.ndarray:
        """Planted 12-D targets of every realisation, ``(n_realisations, 12)``."""
        return np.array([r["target"] for r in self.realisations], dtype=float).reshape(-1, 12)


def _stack(d: dict, markers, width: int) -> np.ndarray:
    cols = []
    for m in markers:
        rows = d[m]
        cols.append(np.array([r if r is not None else [np.nan] * width for r in rows], dtype=float))
    return np.stack(cols, axis=1)


def read_truth(path: str | Path) -> Truth:
    """Read ``truth.json`` (a file, or a session folder holding one).

    Raises
    ------
    WorkbenchError
        If the file is missing or lacks a key of the layout.
    """
    path = Path(path)
    if path.is_dir():
        path = path / "truth.json"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        markers = tuple(data["markers"])
        cameras = {}
        for name, c in data["cameras"].items():
            cameras[name] = TruthCamera.from_dict(name, c)
        head = _stack(data["head"], markers, 3)
        world = _stack(data["world"], markers, 3)
        head_R = np.array([p["R"] for p in data["head_pose"]], dtype=float)
        head_t = np.array([p["t"] for p in data["head_pose"]], dtype=float)
        image = {v: _stack(data["image"][v], markers, 2) for v in data["image"]}
        return Truth(fps=float(data["fps"]), markers=markers,
                     start_frame={k: int(v) for k, v in data["start_frame"].items()},
                     cameras=cameras, head=head, world=world, head_R=head_R, head_t=head_t,
                     image=image, segmentation=data["segmentation"],
                     realisations=data["realisations"], raw=data)
    except FileNotFoundError:
        raise WorkbenchError("truth file not found", path=path) from None
    except (KeyError, TypeError, ValueError) as exc:
        raise WorkbenchError(f"not a truth file of this layout ({type(exc).__name__}: {exc})",
                             path=path) from None
