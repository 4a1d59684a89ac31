"""Calibration from the helmet: DLT, decomposition, refinement, checks, files, bundle."""

from __future__ import annotations

import numpy as np
import pytest

from _calibration_helpers import (REFS, fiducial_points, helmet_points, make_cameras,
                                  make_motion, observe)
from analysis.capture.bundle import bundle_adjust, heldout_frame_errors
from analysis.capture.calibration import (CalibrationError, LensModel, calibrate_camera,
                                          decompose_projection, dlt, dlt_coefficients,
                                          projection_from_dlt, read_calibration_json,
                                          read_dlt_file, write_calibration_json, write_dlt_file)
from analysis.capture.cameras import CameraGroup
from analysis.errors import WorkbenchError

H = helmet_points()
DIST = np.array([-0.3, 0.15, 0.0, 0.0, 0.0])


def test_dlt_recovers_projection_and_decomposition_exactly():
    cam = make_cameras()[0]
    uv = cam.project(H)
    P = dlt(H, uv)
    np.testing.assert_allclose(P, cam.P / cam.P[2, 3], rtol=1e-8, atol=1e-10)
    K, R, t = decompose_projection(-3.0 * P)
    np.testing.assert_allclose(K, cam.K, atol=1e-6)
    np.testing.assert_allclose(R, cam.R, atol=1e-9)
    np.testing.assert_allclose(t, cam.t, atol=1e-6)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_dlt_is_independent_of_units_and_origin():
    cam = make_cameras()[1]
    rng = np.random.default_rng(0)
    uv = cam.project(H) + rng.normal(0, 0.3, (15, 2))
    P1 = dlt(H, uv)
    shifted = H * 0.001 + 5.0   # metres, origin moved
    P2 = dlt(shifted, uv)
    X = fiducial_points()

    def proj(P, pts):
        h = pts @ P[:, :3].T + P[:, 3]
        return h[:, :2] / h[:, 2:]
    np.testing.assert_allclose(proj(P1, X), proj(P2, X * 0.001 + 5.0), atol=1e-6)


@pytest.mark.parametrize("view", [0, 1])
def test_noisy_calibration_reaches_the_ideal_residual(view):
    cam = make_cameras()[view]
    fitted, held = [], []
    for seed in range(6):
        uv = observe([cam], H, 0.2, np.random.default_rng(seed))[0]
        cal = calibrate_camera(H, uv, names=REFS, name=cam.name)
        fitted.append(cal.rms)
        held.append(cal.heldout_rms)
        assert cal.names == list(REFS) and cal.residuals.shape == (15,)
    # 0.2 px per coordinate: |r| RMS 0.28 px, minus the fitted degrees of freedom
    assert 0.17 < np.sqrt(np.mean(np.square(fitted))) < 0.26
    assert np.sqrt(np.mean(np.square(held))) > np.sqrt(np.mean(np.square(fitted)))


def test_refinement_with_distortion_beats_the_linear_dlt_on_held_out_points():
    cams = make_cameras(dist=DIST)
    lin, ref, err_lin, err_ref = [], [], [], []
    for seed in range(4):
        rng = np.random.default_rng(10 + seed)
        uv = observe(cams, H, 0.2, rng)
        fid = observe(cams, fiducial_points(), 0.2, rng)
        a = [calibrate_camera(H, uv[v], refine=False) for v in range(2)]
        b = [calibrate_camera(H, uv[v], model=LensModel(radial=1)) for v in range(2)]
        lin += [c.heldout_rms for c in a]
        ref += [c.heldout_rms for c in b]
        for cals, acc in ((a, err_lin), (b, err_ref)):
            X = CameraGroup([c.camera for c in cals]).triangulate(fid)
            acc.append(np.sqrt(np.mean(np.sum((X - fiducial_points()) ** 2, axis=1))))
    assert np.mean(ref) < np.mean(lin)
    assert np.mean(err_ref) < np.mean(err_lin)


def test_fewer_than_six_points_refused():
    uv = make_cameras()[0].project(H)
    uv[5:] = np.nan
    with pytest.raises(CalibrationError, match=r"at least 6 .* got 5 \(R1, R2, R3, R4, R5\)"):
        calibrate_camera(H, uv, names=REFS)


def test_coplanar_and_collinear_points_refused():
    cam = make_cameras()[0]
    flat = H.copy()
    flat[:, 2] = 0.0
    with pytest.raises(CalibrationError, match="coplanar"):
        calibrate_camera(flat, cam.project(flat))
    line = np.outer(np.linspace(-100, 100, 15), [1.0, 0.5, 0.2])
    with pytest.raises(CalibrationError, match="collinear"):
        calibrate_camera(line, cam.project(line))


def test_degenerate_image_positions_refused_naming_the_points():
    cam = make_cameras()[0]
    same = np.full((15, 2), 300.0)
    with pytest.raises(CalibrationError, match=r"all at one pixel: .*\(R1, R2, .*R15\)"):
        calibrate_camera(H, same, names=REFS)
    line = np.column_stack([np.linspace(100, 600, 15), np.linspace(50, 400, 15)])
    with pytest.raises(CalibrationError, match="image positions of the 15 reference points "
                                               "are on one line"):
        calibrate_camera(H, line, names=REFS)
    # a proper view of the same points still calibrates
    assert calibrate_camera(H, cam.project(H), names=REFS).rms < 1e-6


def test_point_behind_the_camera_is_named():
    cam = make_cameras()[0]
    pts = H.copy()
    pts[6] = cam.center + 1.5 * (cam.center - H.mean(axis=0))   # behind the camera
    uv = cam.project(pts)
    with pytest.raises(CalibrationError, match="R7 comes out behind the camera"):
        calibrate_camera(pts, uv, names=REFS)


def test_mirrored_helmet_is_refused():
    cam = make_cameras()[0]
    uv = cam.project(H)
    flipped = uv * np.array([-1, 1]) + [720, 0]   # image mirrored left-right
    with pytest.raises(CalibrationError, match="mirrored"):
        calibrate_camera(H, flipped, names=REFS)


def test_outlier_point_is_named():
    cam = make_cameras()[1]
    uv = observe([cam], H, 0.2, np.random.default_rng(7))[0]
    uv[11] += [6.0, -4.0]
    with pytest.raises(CalibrationError, match="reference point R12 is off by"):
        calibrate_camera(H, uv, names=REFS)
    # without the bad point the rest calibrates
    uv[11] = np.nan
    assert calibrate_camera(H, uv, names=REFS).rms < 0.3


def test_no_false_outlier_at_half_a_pixel_noise():
    cams = make_cameras(dist=DIST)
    for seed in range(10):
        uv = observe(cams, H, 0.5, np.random.default_rng(100 + seed))
        for v in range(2):
            calibrate_camera(H, uv[v], names=REFS, heldout=False)


def test_dlt_coefficients_round_trip_through_a_file(tmp_path):
    cams = make_cameras()
    coeffs = {c.name: dlt_coefficients(c.P) for c in cams}
    path = write_dlt_file(tmp_path / "rig.dlt.csv", coeffs)
    back = read_dlt_file(path, ["left", "right"])
    for c in cams:
        np.testing.assert_allclose(back[c.name], coeffs[c.name], rtol=1e-11)
        P = projection_from_dlt(back[c.name])
        np.testing.assert_allclose(P / P[2, 3], c.P / c.P[2, 3], rtol=1e-10, atol=1e-12)
    # a file without the header line takes the given view order
    lines = path.read_text().splitlines()[1:]
    (tmp_path / "plain.csv").write_text("\n".join(lines))
    assert set(read_dlt_file(tmp_path / "plain.csv", ["a", "b"])) == {"a", "b"}


def test_bad_dlt_file_names_the_line(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("1,2\n3,x\n")
    with pytest.raises(CalibrationError, match=r"bad.csv:2: not a number"):
        read_dlt_file(p, ["left", "right"])
    p.write_text("1,2\n" * 10)
    with pytest.raises(CalibrationError, match="expected 11 rows"):
        read_dlt_file(p, ["left", "right"])


def test_calibration_json_round_trip(tmp_path):
    cams = make_cameras(dist=DIST)
    uv = observe(cams, H, 0.2, np.random.default_rng(3))
    cals = {c.name: calibrate_camera(H, uv[v], names=REFS, name=c.name, frame=4)
            for v, c in enumerate(cams)}
    path = write_calibration_json(tmp_path / "calibration.json", cals)
    import json
    doc = json.loads(path.read_text())
    entry = doc["cameras"]["left"]
    for key in ("P", "K", "dist", "R", "t", "residuals"):
        assert key in entry
    assert set(entry["residuals"]) == set(REFS)
    back = read_calibration_json(path)
    for name, cal in cals.items():
        np.testing.assert_allclose(back[name].camera.P, cal.camera.P, rtol=1e-12)
        np.testing.assert_allclose(back[name].residuals, cal.residuals)
        assert back[name].frame == 4
    (tmp_path / "broken.json").write_text('{"cameras": {"left": {"K": 3}}}')
    with pytest.raises(WorkbenchError, match="broken.json: camera 'left'"):
        read_calibration_json(tmp_path / "broken.json")


def test_bundle_adjustment_improves_on_single_frame_on_held_out_frames():
    cams = make_cameras(dist=DIST)
    motion = make_motion(24, seed=2)
    rng = np.random.default_rng(4)
    obs = observe(cams, motion.world(H), 0.2, rng)                      # (V, F, 15, 2)
    single = [calibrate_camera(H, obs[v, 0], heldout=False).camera for v in range(2)]
    fit, held = np.arange(0, 24, 2), np.arange(1, 24, 2)
    result = bundle_adjust(single, H, obs[:, fit])
    assert result.residuals.shape == (2, 12, 15)
    assert np.all(result.rms() < 0.3)
    same = CameraGroup(single).bundle_adjust(H, obs[:, fit])           # the façade: one call
    np.testing.assert_allclose(same.residuals, result.residuals)
    e_single = np.sqrt(np.nanmean(heldout_frame_errors(single, H, obs[:, held]) ** 2))
    e_bundle = np.sqrt(np.nanmean(heldout_frame_errors(result.cameras, H, obs[:, held]) ** 2))
    e_truth = np.sqrt(np.nanmean(heldout_frame_errors(cams, H, obs[:, held]) ** 2))
    assert e_bundle < e_single
    assert e_bundle < 1.05 * e_truth
    # the refined distortion approaches the true one
    for c in result.cameras:
        assert abs(c.dist[0] - DIST[0]) < 0.05


def test_bad_model_settings_are_refused():
    with pytest.raises(CalibrationError, match="radial distortion terms"):
        LensModel(radial=4)
    uv = make_cameras()[0].project(H)
    with pytest.raises(CalibrationError, match="unknown calibration model"):
        calibrate_camera(H, uv, model="best")
