"""The stereo check a block of frames at a time gives what the whole check gives."""

import numpy as np
import pytest

from analysis.capture.cameras import Camera, CameraGroup
from analysis.capture.stereo_blocks import blocks, check_stereo_blocks
from analysis.capture.stereo_check import check_stereo
from analysis.markers import DEFAULT_MARKERS, DOUBTFUL, FILLED, MISSING
from analysis.simulate import cameras as cams, geometry

FPS = 50.0
N = 640


def _scene():
    """Two views of a moving head and face, with the trouble the checks look for spread
    over block borders: a glint taken for a hidden marker, a lost marker whose dot is in
    the detections, a jump, a bent fill, a swap."""
    rng = np.random.default_rng(3)
    rig = cams.make_rig(distance_mm=1000, focal_px=1800, angle_deg=90, distortion=0.1,
                        elevation_deg=4, size=(720, 576), rng=np.random.default_rng(1))
    group = CameraGroup([Camera.from_dict(v, rig[v].to_dict()) for v in ("left", "right")])
    helmet = geometry.default_helmet()
    t = np.arange(N) / FPS
    head = np.empty((N, 20, 3))
    head[:, :5] = geometry.default_face().rest
    head[:, 2, 1] -= 5 * (1 - np.cos(2 * np.pi * t))
    head[:, 3, 1] -= 3 * (1 - np.cos(2 * np.pi * t))
    head[:, 1, 0] += 2 * np.sin(2 * np.pi * 0.7 * t)
    head[:, 5:] = helmet
    world = np.empty_like(head)
    for f in range(N):
        R = geometry.rotation_matrix(np.array([0.05 * np.sin(t[f]), -np.radians(15) +
                                               0.1 * np.sin(0.5 * t[f]), 0.0]))
        world[f] = head[f] @ R.T - R @ np.array([0.0, 22.0, 45.0])
    clean = {v: cams.project(world, rig[v]) for v in ("left", "right")}
    uv = {v: clean[v] + rng.normal(0, 0.05, clean[v].shape) for v in clean}
    flags = {v: np.zeros((N, 20), np.uint8) for v in uv}
    dets = {v: [uv[v][f].copy() for f in range(N)] for v in uv}
    p1, p2, p3, p4, p2b = (DEFAULT_MARKERS.index(m) for m in ("P1", "P2", "P3", "P4", "P2b"))
    # P2b hidden in the left view, a glint near it on the epipolar line for 30 frames
    uv["left"][180:260, p2b] = np.nan
    flags["left"][180:260, p2b] = MISSING
    for f in range(180, 260):
        dets["left"][f] = np.delete(dets["left"][f], p2b, axis=0)
        if f < 210:
            dets["left"][f] = np.vstack([dets["left"][f], clean["left"][f, p2b] + (1.5, 0.0)])
    # P4 lost by the left tracker (its dot detected)
    uv["left"][318:330, p4] = np.nan
    flags["left"][318:330, p4] = MISSING
    # P3 jumps in the right view
    uv["right"][398:401, p3] += (0.0, 14.0)
    # a fill bent away from the line
    flags["left"][447:452, p1] = FILLED
    uv["left"][447:452, p1] += np.array([0, 2, 4, 2, 0.5])[:, None] * (0.0, 1.5)
    # P1 and P2 swapped in the left view
    uv["left"][497:505, [p1, p2]] = uv["left"][497:505, [p2, p1]]
    return uv, flags, group, dict(zip(DEFAULT_MARKERS[5:], helmet)), dets


def test_blocks_cover_every_frame_once():
    parts = blocks(1000, 300, 50)
    own = np.concatenate([np.arange(a0 + c0, a0 + c1) for a0, a1, c0, c1 in parts])
    assert own.tolist() == list(range(1000))
    assert all(a0 >= 0 and a1 <= 1000 and c0 <= 50 and a1 - a0 - c1 <= 50
               for a0, a1, c0, c1 in parts)


@pytest.mark.parametrize("block,overlap", [(100, 40), (160, 64)])
def test_blocks_give_the_whole_check(block, overlap):
    uv, flags, group, helmet, dets = _scene()
    whole = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS, dets=dets)
    assert whole.doubtful.any() and whole.refound["left"] > 0        # the checks had work
    assert whole.reasons["residual"] and whole.reasons["unconfirmed"] and whole.reasons["face_model"]
    got_uv = {v: a.astype(np.float32) for v, a in uv.items()}
    got_fl = {v: a.copy() for v, a in flags.items()}
    check = check_stereo_blocks(got_uv, got_fl, group, DEFAULT_MARKERS, helmet, fps=FPS,
                                dets=dets, block=block, overlap=overlap)
    whole32 = check_stereo({v: a.astype(np.float32) for v, a in uv.items()}, flags, group,
                           DEFAULT_MARKERS, helmet, fps=FPS, dets=dets)
    for v in uv:
        assert np.array_equal(got_fl[v], whole32.flags[v])
        assert np.array_equal(got_uv[v], whole32.uv[v].astype(np.float32), equal_nan=True)
        assert check.uv[v] is got_uv[v]
    assert (got_fl["left"] & DOUBTFUL).any()
    assert check.reasons == whole32.reasons
    assert check.refound == whole32.refound and check.relinked == whole32.relinked
    assert np.array_equal(check.doubtful, whole32.doubtful)
    assert np.allclose(check.residual_px, whole32.residual_px, equal_nan=True, atol=1e-4)


def test_blocks_without_residuals_give_the_same_tracks_and_hold_no_whole_arrays():
    uv, flags, group, helmet, dets = _scene()
    runs = []
    for residuals in (True, False):
        got_uv = {v: a.astype(np.float32) for v, a in uv.items()}
        got_fl = {v: a.copy() for v, a in flags.items()}
        runs.append((check_stereo_blocks(got_uv, got_fl, group, DEFAULT_MARKERS, helmet,
                                         fps=FPS, dets=dets, block=100, overlap=40,
                                         residuals=residuals), got_uv, got_fl))
    (kept, kept_uv, kept_fl), (lean, lean_uv, lean_fl) = runs
    assert lean.residual_px is None and lean.doubtful is None
    assert kept.doubtful.any()
    for v in uv:
        assert np.array_equal(lean_fl[v], kept_fl[v])
        assert np.array_equal(lean_uv[v], kept_uv[v], equal_nan=True)
    assert lean.reasons == kept.reasons and lean.refound == kept.refound


def test_spill_gives_back_each_column_as_written():
    from analysis.capture.stereo_blocks import _Spill

    x = np.random.default_rng(3).normal(size=(1000, 4, 3))
    x[::7, 2] = np.nan
    with _Spill(1000, 4) as spill:
        for a in range(0, 1000, 300):
            spill.write(a, x[a:a + 300])
        for j in range(4):
            assert np.array_equal(spill.median(j), np.nanmedian(x[:, j], axis=0))


def test_face_relations_fitted_to_frames_spread_over_a_long_recording(monkeypatch):
    import analysis.capture.stereo_blocks as sb

    uv, flags, group, helmet, dets = _scene()
    fitted = []

    def face_model(hf, names):
        fitted.append(hf.copy())
        return real(hf, names)

    real = sb._face_model
    monkeypatch.setattr(sb, "_face_model", face_model)
    for most in (10 ** 6, 70):                  # every frame; a sample
        monkeypatch.setattr(sb, "FIT_FRAMES", most)
        check_stereo_blocks({v: a.astype(np.float32) for v, a in uv.items()},
                            {v: a.copy() for v, a in flags.items()}, group, DEFAULT_MARKERS,
                            helmet, fps=FPS, dets=dets, block=100, overlap=40)
    every, sample = fitted[0], fitted[1]
    n = every.shape[0]
    step = -(-n // 70)
    assert n > 140 and sample.shape[0] == -(-n // step) <= 70
    assert np.isfinite(sample[..., 0]).sum() > 100
    np.testing.assert_array_equal(sample, every[::step])


def test_short_recording_checked_whole():
    uv, flags, group, helmet, dets = _scene()
    whole = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS, dets=dets)
    got_uv = {v: a.copy() for v, a in uv.items()}
    got_fl = {v: a.copy() for v, a in flags.items()}
    check_stereo_blocks(got_uv, got_fl, group, DEFAULT_MARKERS, helmet, fps=FPS, dets=dets)
    for v in uv:
        assert np.array_equal(got_fl[v], whole.flags[v])
        assert np.array_equal(got_uv[v], whole.uv[v], equal_nan=True)


def test_a_loose_return_after_a_gap_longer_than_the_overlap_is_judged_as_the_whole_check():
    uv, flags, group, helmet, dets = _scene()
    p2 = DEFAULT_MARKERS.index("P2")
    # the right P2 hidden for 130 frames (from 200, before the window of the block from
    # 300: 260..439) and back in 330 on a dot 0.8 px off across the epipolar line
    uv["right"][200:330, p2] = np.nan
    flags["right"][200:330, p2] = MISSING
    for f in range(200, 345):
        d = np.delete(dets["right"][f], p2, axis=0)
        if f >= 330:
            uv["right"][f, p2] += (0.0, 0.8)
            d = np.vstack([d, uv["right"][f, p2]])
        dets["right"][f] = d
    whole = check_stereo({v: a.astype(np.float32) for v, a in uv.items()}, flags, group,
                         DEFAULT_MARKERS, helmet, fps=FPS, dets=dets)
    assert whole.reasons["loose_return"] == 1
    assert (whole.flags["right"][330:345, p2] & DOUBTFUL).all()
    got_uv = {v: a.astype(np.float32) for v, a in uv.items()}
    got_fl = {v: a.copy() for v, a in flags.items()}
    check = check_stereo_blocks(got_uv, got_fl, group, DEFAULT_MARKERS, helmet, fps=FPS,
                                dets=dets, block=100, overlap=40)
    assert check.reasons == whole.reasons
    for v in uv:
        assert np.array_equal(got_fl[v], whole.flags[v])


def test_gaps_before_counts_the_frames_not_measured_before_each_start():
    from analysis.capture.stereo_blocks import gaps_before

    seen = np.array([[0, 0], [1, 0], [0, 0], [0, 0], [1, 0], [0, 0]], bool)
    uv = {"a": np.where(seen[..., None], 1.0, np.nan) * np.ones((6, 2, 2))}
    flags = {"a": np.where(seen, 0, MISSING).astype(np.uint8)}
    flags["a"][4, 0] = FILLED                                    # a fill is not a sighting
    got = gaps_before(uv, flags, ["a"], [0, 2, 4, 6])
    assert [g[0].tolist() for g in got] == [[-1, -1], [0, -1], [2, -1], [4, -1]]
