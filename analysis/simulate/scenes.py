"""Scenes drawn from a seeded distribution, and the fixed scene seeds of tuning and evaluation.

A scene is what varies between recordings made elsewhere: the helmet's layout, where the
cameras stand (each 30-50 degrees off the midline, not symmetric) and how far, the frame
rate (25, 30, 50, 60 frames/s; fields of interlaced video), the skin and the light, the
inside of the mouth (teeth, tongue, moist glints) and specular highlights, the dots' sizes,
the bars' brightness, the speaking rate. :func:`scene_options` draws one as a
:class:`~analysis.simulate.options.SimulationOptions`; ``SimulationOptions(scene=N)`` does
the same inside :func:`~analysis.simulate.plan_session`.

Two fixed lists of scene seeds: :data:`TUNING_SCENES`, which tests and tuning may use, and
:data:`HELD_BACK_SCENES`, which only the evaluation (``benchmarks/eval_tracking.py``) reads,
so that its figures are measured on scenes nothing was tuned to (a test holds that no test
names them).

Examples
--------
>>> o = scene_options(TUNING_SCENES[0])
>>> o.scene is None and 60 <= o.camera_angle_deg <= 100
True
>>> scene_options(TUNING_SCENES[0]) == scene_options(TUNING_SCENES[0])
True
"""

from __future__ import annotations

import dataclasses

import numpy as np

from analysis.errors import WorkbenchError
from analysis.simulate.options import SimulationOptions

__all__ = ["TUNING_SCENES", "HELD_BACK_SCENES", "ISSUE_LIKE", "SCENE_FIELDS", "scene_options", "draw_scene"]

TUNING_SCENES: tuple[int, ...] = (101, 102, 103, 104, 105, 106, 107, 108)
"""Scene seeds that tests and tuning may use."""

HELD_BACK_SCENES: tuple[int, ...] = (9001, 9002, 9003, 9004, 9006, 9007, 9008, 9009, 9010,
                                      9011, 9012)
"""Scene seeds for the evaluation only: no test or tuning uses them. Scene 9005 was one of
them until the tenth sitting, when its 2 swaps, untouched by every fix found on other
scenes, were looked into: it is a tuning scene since, and 9007-9012 were added, unseen."""

ISSUE_LIKE: dict = {"camera_angle_deg": 90.0, "camera_offset_deg": -3.0, "fps": 30.0,
                    "interlaced": False, "mouth_detail": True, "highlights": True,
                    "bar_edge_grey": 235.0, "helmet_jitter_mm": 5.0}
"""The recording of issue 14 (cameras 42 and 48 degrees off the midline, 30 frames/s, a
moist mouth, bright bars, its own helmet layout), over scene 0's other draws:
``scene_options(0, **ISSUE_LIKE)``."""

FRAME_RATES: tuple[float, ...] = (25.0, 30.0, 50.0, 60.0)

SCENE_FIELDS: tuple[str, ...] = (
    "fps", "interlaced", "camera_distance_mm", "focal_px", "camera_angle_deg",
    "camera_offset_deg", "camera_elevation_deg", "head_yaw_deg", "helmet_jitter_mm",
    "skin_albedo", "light_azimuth_deg", "mouth_detail", "highlights", "bar_edge_grey",
    "dot_mm", "helmet_dot_mm", "rate_wpm", "noise_sigma", "blur_px")
"""The options a scene sets (the others are kept as given)."""


def draw_scene(scene: int) -> dict:
    """The options of scene `scene`: ``{field: value}`` for every one of :data:`SCENE_FIELDS`.

    Each camera stands 30-50 degrees off the midline (drawn apart), 0.8-1.25 m away, with
    a focal length that keeps the dots 5-12 px wide; interlaced (fields) only at 50 and
    60 fields/s.

    Parameters
    ----------
    scene : int
        Non-negative seed.
    """
    if isinstance(scene, bool) or not isinstance(scene, (int, np.integer)) or scene < 0:
        raise WorkbenchError(f"the scene must be a non-negative integer, got {scene!r}")
    rng = np.random.default_rng(np.random.SeedSequence([int(scene), 0x5CE7E]))
    left, right = rng.uniform(30.0, 50.0, 2)
    fps = float(rng.choice(FRAME_RATES))
    distance = float(rng.uniform(800.0, 1250.0))
    return {
        "fps": fps,
        "interlaced": bool(fps >= 50 and rng.uniform() < 0.3),
        "camera_distance_mm": round(distance, 1),
        "focal_px": round(float(1800.0 * distance / 1000.0 * rng.uniform(0.85, 1.1)), 1),
        "camera_angle_deg": round(float(left + right), 2),
        "camera_offset_deg": round(float((left - right) / 2), 2),
        "camera_elevation_deg": round(float(rng.uniform(-2.0, 10.0)), 2),
        "head_yaw_deg": round(float(rng.uniform(5.0, 20.0)), 2),
        "helmet_jitter_mm": round(float(rng.uniform(1.0, 6.0)), 2),
        "skin_albedo": round(float(rng.uniform(0.75, 1.15)), 3),
        "light_azimuth_deg": round(float(rng.uniform(-40.0, 40.0)), 1),
        "mouth_detail": bool(rng.uniform() < 0.8),
        "highlights": True,
        "bar_edge_grey": round(float(rng.uniform(150.0, 235.0)), 1),
        "dot_mm": round(float(rng.uniform(3.6, 5.4)), 2),
        "helmet_dot_mm": round(float(rng.uniform(4.6, 6.4)), 2),
        "rate_wpm": round(float(rng.uniform(130.0, 220.0)), 1),
        "noise_sigma": round(float(rng.uniform(1.0, 3.5)), 2),
        "blur_px": round(float(rng.uniform(0.5, 1.0)), 2),
    }


def scene_options(scene: int, base: SimulationOptions | None = None, **overrides
                  ) -> SimulationOptions:
    """Simulation options of scene `scene`: `base` with the scene's draw, then `overrides`.

    Parameters
    ----------
    scene : int
        Non-negative seed (:data:`TUNING_SCENES`, :data:`HELD_BACK_SCENES` or any other).
    base : SimulationOptions, optional
        The options the scene does not set (default: the defaults).
    **overrides
        Options set after the draw (a small ``image_size`` for a quick test, say).

    Returns
    -------
    SimulationOptions
        With ``scene`` None (the draw is in the fields), validated.
    """
    base = base or SimulationOptions()
    fields = dict(draw_scene(scene), scene=None)
    fields.update(overrides)
    return dataclasses.replace(base, **fields).validate()
