"""The views' agreement on the mouth needs positive evidence from every view."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.capture import identify as I
from analysis.capture.cameras import Camera
from analysis.capture.helmet_frame import TYPICAL_MOUTH_MM
from analysis.session.labels import Labels
from analysis.simulate.cameras import look_at

SIZE = (720, 576)


def _camera_at(az, *, dist=1000.0, f=1100.0):
    a = np.radians(az)
    centre = dist * np.array([np.sin(a), 0.05, np.cos(a)])
    R = look_at(centre, np.array([0.0, 0.0, 30.0]))
    K = np.array([[f, 0, SIZE[0] / 2], [0, f, SIZE[1] / 2], [0, 0, 1]])
    return Camera(name="x", K=K, R=R, t=-R @ centre, size=SIZE)


def _names(camera, names):
    """Where `camera` sees the typical mouth's fiducials `names`."""
    uv = camera.project(TYPICAL_MOUTH_MM)
    return {n: tuple(uv[I._MOUTH_NAMES.index(n)]) for n in names}


class _Cache:
    views = ("left", "right")

    def frame_range(self, view):
        return 0, 100

    def gray(self, view, frame):
        return np.zeros(SIZE[::-1], np.uint8)


def _agreed(monkeypatch, points, cameras):
    """_agreed_mouth_frame on one identified frame, every view showing its usual count in
    every frame, and no other frame identified."""
    def no_other_frame(session, cache, frame, settings, **kw):
        raise I._ViewFailed("left", frame, "not identified")

    monkeypatch.setattr(I, "_mouth_count", lambda *a: 3)
    monkeypatch.setattr(I, "_identify_frame", no_other_frame)
    labels = Labels()
    labels.points.update(points)
    labels.frame.update({v: 5 for v in points})
    found = (labels, {}, cameras)
    return I._agreed_mouth_frame(None, _Cache(), found, None), found


def test_a_view_whose_camera_shows_no_fiducial_is_no_agreement(monkeypatch):
    # a wrong naming of the helmet puts the right camera behind the head: it shows no
    # fiducial, names none, and no fiducial of it contradicts the left view's
    front, behind = _camera_at(-30.0), _camera_at(180.0)
    assert len(I.expected_fiducials(front, SIZE)) >= 3
    assert I.expected_fiducials(behind, SIZE) == set()
    points = {"left": _names(front, ("P1", "P3", "P4")), "right": {}}
    cameras = {"left": front, "right": behind}
    assert I.mouth_disagreement(_labels(points), cameras) == 0.0
    with pytest.raises(I._ViewFailed, match="no frame tried shows the mouth"):
        _agreed(monkeypatch, points, cameras)
    assert not I.views_name_the_mouth(points, cameras, {"left": SIZE, "right": SIZE},
                                      ("left", "right"))


def test_a_side_view_naming_the_corner_it_shows_agrees(monkeypatch):
    # rig 330's left view, 76 degrees off the face: P2 alone, the one the other view named
    front, side = _camera_at(-30.0), _camera_at(76.0)
    assert I.expected_fiducials(side, SIZE) == {"P2"}
    points = {"left": _names(side, ("P2",)), "right": _names(front, ("P1", "P2", "P3", "P4"))}
    cameras = {"left": side, "right": front}
    got, found = _agreed(monkeypatch, points, cameras)
    assert got is found
    # without its corner (a dot lost in a shadow) the side view no longer agrees
    points["left"] = {}
    with pytest.raises(I._ViewFailed):
        _agreed(monkeypatch, points, cameras)


def _labels(points):
    labels = Labels()
    labels.points.update(points)
    return labels
