"""Synthesized trajectories as files: ``trajectories.csv`` columns, and C3D.

The CSV has the columns of a session's ``trajectories.csv`` (frame, time_s, marker, x, y,
z in the head frame, residual_mm), ``residual_mm`` empty: synthesized points have no
reconstruction residual. The C3D file (written with the ``c3d`` package) holds the four
markers P1..P4 in millimetres at the animation's frame rate, in float format as motion
capture systems write it, first frame 1, no analog channels.
"""

from __future__ import annotations

import io
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analysis.animation.synthesis import Animation
from analysis.errors import WorkbenchError
from analysis.session.files import atomic_binary

__all__ = ["write_trajectories_csv", "write_c3d", "read_c3d", "C3DTrajectories"]


def write_trajectories_csv(animation: Animation, path: str | Path) -> Path:
    """Write P1..P4 per frame with the columns of ``trajectories.csv`` (residual empty)."""
    from analysis.capture.reconstruct import write_trajectories_csv as write_csv

    residual = np.full(animation.positions.shape[:2], np.nan)
    return write_csv(path, animation.positions, residual, list(animation.markers), animation.fps)


def write_c3d(animation: Animation, path: str | Path) -> Path:
    """Write the animation's markers to a C3D file (all or nothing).

    Parameters
    ----------
    animation : Animation
    path : str or Path

    Returns
    -------
    Path
    """
    import c3d

    writer = c3d.Writer(point_rate=float(animation.fps), analog_rate=0.0, point_scale=-1.0,
                        point_units="mm  ")
    writer.set_point_labels(list(animation.markers))
    n, m, _ = animation.positions.shape
    points = np.zeros((n, m, 5), dtype=np.float32)
    points[:, :, :3] = animation.positions
    empty = np.zeros((0, 0), dtype=np.float32)
    writer.add_frames([(points[k], empty) for k in range(n)])
    buffer = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")     # "no analog data": there is none, by design
        writer.write(buffer)
    path = Path(path)
    with atomic_binary(path) as fh:
        fh.write(buffer.getvalue())
    return path


@dataclass(frozen=True)
class C3DTrajectories:
    """What :func:`read_c3d` reads: rate (Hz), labels, positions ``(n, m, 3)`` mm (NaN where
    a marker is invalid), units and first frame."""

    rate: float
    labels: list[str]
    positions: np.ndarray
    units: str
    first_frame: int


def read_c3d(path: str | Path) -> C3DTrajectories:
    """Read the 3D points of a C3D file (any C3D, not only ours).

    Raises
    ------
    WorkbenchError
        A file that cannot be read as C3D.
    """
    import c3d

    path = Path(path)
    try:
        with open(path, "rb") as fh, warnings.catch_warnings():
            warnings.simplefilter("ignore")
            reader = c3d.Reader(fh)
            labels = [str(s).strip() for s in reader.point_labels][:reader.point_used]
            frames = [pts for _, pts, _ in reader.read_frames()]
            units = reader.get("POINT:UNITS").string_value.strip() if reader.get("POINT:UNITS") else ""
            rate, first = float(reader.point_rate), int(reader.first_frame)
    except OSError as exc:
        raise WorkbenchError(f"cannot read the C3D file: {exc.strerror}", path=path) from None
    except Exception as exc:  # the c3d package raises bare ValueError/struct errors
        raise WorkbenchError(f"not a readable C3D file: {exc}", path=path) from None
    pts = np.array(frames, dtype=float).reshape(len(frames), len(labels), -1)
    xyz = pts[:, :, :3].copy()
    xyz[pts[:, :, 3] < 0] = np.nan
    return C3DTrajectories(rate, labels, xyz, units, first)
