"""The camera group as a façade: round trips between project, triangulate and JSON."""

from __future__ import annotations

import doctest
import json

import numpy as np
import pytest

from _calibration_helpers import helmet_points, make_cameras
from analysis.capture.calibration import CalibrationError, LensModel
from analysis.capture.cameras import (CAMERA_KEYS, Camera, CameraGroup, camera_from_dict,
                                      camera_to_dict, rodrigues)
from analysis.errors import WorkbenchError

DIST = np.array([-0.12, 0.07, 4e-4, -3e-4, 0.0])


def _three_views() -> CameraGroup:
    left, right = make_cameras(dist=DIST)
    top = Camera("top", K=[[1500.0, 0.0, 350.0], [0.0, 1510.0, 290.0], [0.0, 0.0, 1.0]],
                 dist=[-0.05, 0.0, 0.0, 0.0, 0.01], R=rodrigues([0.35, 0.0, 0.02]),
                 t=[0.0, 0.0, 1100.0], size=(640, 480))
    return CameraGroup([left, right, top])


def test_project_then_triangulate_gives_the_points_back_through_distortion():
    group = _three_views()
    X = np.random.default_rng(0).uniform(-80.0, 80.0, (4, 25, 3))       # any leading shape
    uv = group.project(X)
    assert uv.shape == (3, 4, 25, 2)
    np.testing.assert_allclose(group.triangulate(uv), X, atol=1e-6)
    np.testing.assert_allclose(group.reprojection_error(X, uv), 0.0, atol=1e-6)


def test_a_missing_view_is_nan_and_fewer_than_two_views_give_nan():
    group = _three_views()
    X = helmet_points()
    uv = group.project(X)
    uv[2, :5] = np.nan                    # the top view misses five points: two views remain
    uv[1:, 10] = np.nan                   # point 10 seen by the left view only
    got = group.triangulate(uv)
    np.testing.assert_allclose(np.delete(got, 10, axis=0), np.delete(X, 10, axis=0), atol=1e-6)
    assert np.isnan(got[10]).all()
    err = group.reprojection_error(X, uv)
    assert np.isnan(err[2, :5]).all() and np.nanmax(err) < 1e-6


def test_to_dict_and_back_keeps_every_camera_and_the_view_order():
    group = _three_views()
    text = json.dumps(group.to_dict())                    # really JSON, not just a dict
    back = CameraGroup.from_dict(json.loads(text))
    assert back.names == ["left", "right", "top"]
    for a, b in zip(group, back):
        for attr in ("K", "dist", "R", "t", "P"):
            np.testing.assert_array_equal(getattr(a, attr), getattr(b, attr))
        assert a.size == b.size
    reordered = CameraGroup.from_dict(json.loads(text), names=["top", "left"])
    assert reordered.names == ["top", "left"] and reordered["top"].size == (640, 480)
    with pytest.raises(WorkbenchError, match="no camera 'back'"):
        CameraGroup.from_dict(group.to_dict(), names=["left", "back"])
    with pytest.raises(WorkbenchError, match="'cameras' object"):
        CameraGroup.from_dict({"left": group.to_dict()["cameras"]["left"]})


def test_one_camera_format_for_calibration_and_truth_files():
    from analysis.simulate.cameras import TruthCamera

    cam = _three_views()["top"]
    entry = camera_to_dict(cam.K, cam.dist, cam.R, cam.t, cam.size)
    assert tuple(entry) == CAMERA_KEYS and entry["image_size"] == [640, 480]
    truth = TruthCamera("top", K=cam.K, dist=cam.dist, R=cam.R, t=cam.t, size=cam.size)
    written = truth.to_dict()
    assert set(CAMERA_KEYS) <= set(written) and "size" not in written
    assert {k: written[k] for k in CAMERA_KEYS} == entry
    read = Camera.from_dict("top", written)              # a truth camera read as a calibration
    np.testing.assert_array_equal(read.P, cam.P)
    np.testing.assert_array_equal(TruthCamera.from_dict("top", entry).P, truth.P)
    legacy = {k: v for k, v in entry.items() if k != "image_size"} | {"size": [320, 240]}
    assert camera_from_dict(legacy).size == (320, 240)    # truth.json before the format was shared


def test_a_malformed_camera_is_refused_naming_it():
    entry = camera_to_dict(np.eye(3), np.zeros(5), np.eye(3), np.zeros(3), (720, 576))
    with pytest.raises(WorkbenchError, match="camera 'left': needs numeric K"):
        camera_from_dict({k: v for k, v in entry.items() if k != "R"}, name="left")
    with pytest.raises(WorkbenchError, match="camera 'left': K, R and t must be finite"):
        camera_from_dict(entry | {"t": [0.0, float("nan"), 0.0]}, name="left")
    with pytest.raises(WorkbenchError, match="at most 5 coefficients"):
        camera_from_dict(entry | {"dist": [0.0] * 6}, name="left")


def test_calibrate_from_exact_observations_recovers_the_rig():
    truth = CameraGroup(make_cameras())
    H = helmet_points()
    group, cals = CameraGroup.calibrate(H, truth.project(H), names=truth.names,
                                        model=LensModel(radial=0))
    assert group.names == ["left", "right"] and len(cals) == 2
    for got, want, cal in zip(group, truth, cals):
        np.testing.assert_allclose(got.K, want.K, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(got.center, want.center, atol=1e-6)
        assert cal.rms < 1e-6
    hidden = truth.project(H)
    hidden[1, 5:] = np.nan                                 # the right view sees five points
    with pytest.raises(CalibrationError, match="camera 'right': .*at least 6"):
        CameraGroup.calibrate(H, hidden, names=truth.names)
    with pytest.raises(WorkbenchError, match="expected observations from 2 views"):
        CameraGroup.calibrate(H, hidden[:1], names=truth.names)


def test_intrinsics_pack_and_unpack_are_inverse_for_every_model():
    cam = _three_views()["top"]
    for model in (LensModel(), LensModel(radial=3, tangential=True),
                  LensModel(radial=2, fix_aspect=True), LensModel(fix_principal_point=True)):
        p = model.pack(cam)
        assert p.shape == (model.n_intrinsics,)
        K, dist = model.unpack(p, cam)
        np.testing.assert_array_equal(model.pack(Camera("x", K=K, dist=dist)), p)


@pytest.mark.parametrize("module", ["analysis.capture.cameras", "analysis.capture.calibration",
                                    "analysis.progress", "analysis.session.audio"])
def test_docstring_examples_run(module):
    import importlib

    result = doctest.testmod(importlib.import_module(module), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0 and result.attempted > 0
