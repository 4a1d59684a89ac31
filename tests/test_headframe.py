"""Head pose from the helmet (Kabsch over frames, outlier check) and head-motion removal."""

from __future__ import annotations

import numpy as np
import pytest

from _calibration_helpers import helmet_points, make_cameras, make_motion, observe
from analysis.capture.calibration import calibrate_camera
from analysis.capture.cameras import CameraGroup, rodrigues
from analysis.capture.headframe import fit_head_poses, kabsch, to_head_frame, to_world_frame

H = helmet_points()


def test_kabsch_recovers_many_poses_exactly():
    rng = np.random.default_rng(0)
    R = rodrigues(rng.normal(0, 0.8, (50, 3)))
    t = rng.normal(0, 100, (50, 3))
    obs = np.einsum("fij,nj->fni", R, H) + t[:, None]
    obs[3, :4] = np.nan   # some points unseen
    Rf, tf = kabsch(H, obs)
    np.testing.assert_allclose(Rf, R, atol=1e-10)
    np.testing.assert_allclose(tf, t, atol=1e-8)
    assert np.allclose(np.linalg.det(Rf), 1.0)
    # one frame alone works too
    R1, t1 = kabsch(H, obs[7])
    np.testing.assert_allclose(R1, R[7], atol=1e-10)


def test_kabsch_never_returns_a_reflection():
    # a mirrored copy of the model: the best rotation, not the reflection
    obs = (H * [-1, 1, 1])[None]
    R, _ = kabsch(H, obs)
    assert np.linalg.det(R[0]) == pytest.approx(1.0)


def test_frames_with_fewer_than_three_points_are_nan():
    obs = np.repeat(H[None], 2, axis=0)
    obs[1, 2:] = np.nan
    poses = fit_head_poses(H, obs)
    assert np.all(np.isfinite(poses.R[0])) and np.all(np.isnan(poses.R[1]))
    assert np.isnan(poses.rms[1])


def test_outlier_point_is_dropped_and_the_pose_refitted():
    rng = np.random.default_rng(1)
    R = rodrigues(rng.normal(0, 0.1, (20, 3)))
    t = rng.normal(0, 10, (20, 3))
    obs = np.einsum("fij,nj->fni", R, H) + t[:, None] + rng.normal(0, 0.1, (20, 15, 3))
    obs[5, 9] += [8.0, -6.0, 3.0]     # a mistracked R10 in frame 5
    poses = fit_head_poses(H, obs)
    assert poses.rejected[5, 9]
    assert poses.rejected.sum() == 1
    assert poses.residual[5, 9] > 8.0
    np.testing.assert_allclose(poses.t, t, atol=0.15)
    assert np.all(poses.rms < 0.3)


def test_a_doubtful_helmet_point_does_not_place_the_head():
    # issue865: R2-R6, R14, R15 and R10 seen, R10 the only one up top; the right R10
    # (behind P2 from that camera) filled between sightings of P2's dot, its 3D point
    # 3-6 mm off and doubtful. The least-squares pose turns to follow it (nothing else
    # holds that rotation), so its own residual is no outlier, and the mouth moves
    rng = np.random.default_rng(4)
    n = 20
    R = rodrigues(rng.normal(0, 0.1, (n, 3)))
    t = rng.normal(0, 10, (n, 3))
    obs = np.einsum("fij,nj->fni", R, H) + t[:, None] + rng.normal(0, 0.05, (n, 15, 3))
    obs[:, [0, 6, 7, 8, 10, 11, 12]] = np.nan                # R1, R7-R9, R11-R13 unseen
    obs[5:15, 9] += np.linspace(3.0, 6.0, 10)[:, None] * np.einsum("fij,j->fi", R[5:15],
                                                                    [0.0, 0.0, 1.0])
    doubtful = np.zeros((n, 15), bool)
    doubtful[5:15, 9] = True
    mouth = np.array([[0.0, -48.0, 95.0]])
    at = np.einsum("fij,nj->fni", R, mouth) + t[:, None]

    def mouth_error(poses):
        return np.linalg.norm(to_head_frame(at, poses.R, poses.t) - mouth, axis=-1).max()

    assert mouth_error(fit_head_poses(H, obs)) > 0.5         # R10 masked as no outlier
    poses = fit_head_poses(H, obs, doubtful=doubtful)
    assert mouth_error(poses) < 0.15
    assert np.all(poses.rms < 0.15)
    assert np.array_equal(poses.rejected, doubtful)
    # too few trusted points: the doubtful ones still place the head
    few = obs.copy()
    few[:, [1, 2, 3, 4, 5]] = np.nan
    assert np.isfinite(fit_head_poses(H, few, doubtful=doubtful).t).all()


def test_head_and_world_frames_are_inverse():
    rng = np.random.default_rng(2)
    R = rodrigues(rng.normal(0, 1, (6, 3)))
    t = rng.normal(0, 50, (6, 3))
    X = rng.normal(0, 100, (6, 5, 3))
    np.testing.assert_allclose(to_head_frame(to_world_frame(X, R, t), R, t), X, atol=1e-10)


def _head_trajectories(head_motion: bool, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Fiducials in the head frame from noisy stereo observations of a synthetic rig."""
    cams = make_cameras(dist=np.array([-0.2, 0.1, 0, 0, 0]))
    motion = make_motion(30, seed=seed, head_motion=head_motion)
    rng = np.random.default_rng(seed)
    ref = observe(cams, motion.world(H), 0.2, rng)           # (V, F, 15, 2)
    fid = observe(cams, motion.world(motion.fiducials), 0.2, rng)
    calib = CameraGroup([calibrate_camera(H, ref[v, 0], heldout=False).camera for v in range(2)])
    poses = fit_head_poses(H, calib.triangulate(ref))
    return to_head_frame(calib.triangulate(fid), poses.R, poses.t), motion.fiducials


def test_head_motion_is_removed():
    moving, truth = _head_trajectories(True)
    still, truth2 = _head_trajectories(False)
    np.testing.assert_array_equal(truth, truth2)
    err_moving = np.sqrt(np.mean(np.sum((moving[:, :4] - truth[:, :4]) ** 2, axis=-1)))
    err_still = np.sqrt(np.mean(np.sum((still[:, :4] - truth[:, :4]) ** 2, axis=-1)))
    diff = np.sqrt(np.mean(np.sum((moving[:, :4] - still[:, :4]) ** 2, axis=-1)))
    assert err_moving < 0.5 and err_still < 0.5
    # the two head-frame trajectories agree to within the 3D error of either
    assert diff < 1.5 * max(err_moving, err_still)
