"""The appearance check: dots' area and contrast kept in the detection spool, each marker's
typical appearance, and positions whose dot does not look like the marker's."""

import cv2
import numpy as np
import pytest

from analysis.capture import appearance as ap
from analysis.capture.detect import LOOK_DTYPE, DetectionSettings, compact_looks, detect_batch
from analysis.capture.tracking import FrameDots, detect_all
from analysis.markers import DOUBTFUL, FILLED, MANUAL, MISSING


def _frame(dots: list[tuple[float, float, float, int]], shape=(120, 160), level=60):
    """A grey frame: discs (u, v, radius, grey level) on a flat background."""
    img = np.full(shape, level, np.uint8)
    for u, v, r, g in dots:
        cv2.circle(img, (int(round(u * 16)), int(round(v * 16))), int(round(r * 16)), int(g),
                   -1, lineType=cv2.LINE_AA, shift=4)
    return img


def test_the_spool_keeps_each_dots_area_contrast_and_peak_beside_its_centroid():
    frames = [_frame([(40, 50, 3.5, 220), (100, 60, 2.0, 250)]), _frame([(41, 50, 3.5, 200)])]
    settings = DetectionSettings(min_area=5, min_contrast=40)
    dots = detect_batch(frames, settings)
    got = detect_all(iter(frames), settings)
    assert len(got) == 2 and [len(d) for d in dots] == [2, 1]
    for i, d in enumerate(dots):
        np.testing.assert_array_equal(got[i], d.centroids)     # positions as detected
        look = got.looks(i)
        assert look.dtype == LOOK_DTYPE
        np.testing.assert_array_equal(look["area"], np.rint(d.area))
        np.testing.assert_array_equal(look["contrast"], np.rint(d.contrast))
        np.testing.assert_array_equal(look["peak"], np.rint(d.peak))
    big, small = got.looks(0)[np.argsort(got[0][:, 0])]
    assert big["area"] > 2 * small["area"]                   # radius 3.5 against 2
    assert 140 <= big["contrast"] <= 165 and got.looks(1)[0]["contrast"] < big["contrast"]
    # frames appended as bare centroids have no appearance (area 0)
    bare = FrameDots.of([np.zeros((3, 2))])
    assert bare.looks(0)["area"].tolist() == [0, 0, 0]


def test_a_spooled_chunk_reads_its_appearance_back(tmp_path):
    from analysis.capture.track_checkpoint import DotSpool
    from analysis.session.store import ProjectStore

    rng = np.random.default_rng(1)
    frames = []
    for _ in range(100):
        k = int(rng.integers(0, 6))
        frames.append((rng.uniform(0, 300, (k, 2)),
                       compact_looks(rng.uniform(10, 90, k), rng.uniform(30, 200, k),
                                     rng.uniform(100, 255, k))))
    with ProjectStore(tmp_path / "p.sqlite") as store:
        spool = DotSpool(store, "left", "fp", every=16)
        for a in range(0, 100, 16):
            spool.extend(frames[a:a + 16])
            spool.checkpoint()
        assert 0 < spool.saved
        for i in sorted({0, 5, spool.saved - 1, min(spool.saved, 99), 99}):
            np.testing.assert_array_equal(spool[i], frames[i][0])
            np.testing.assert_array_equal(spool.looks(i), frames[i][1])


def _spool_of(area, contrast, uv):
    """FrameDots whose frame f holds each marker's dot (area, contrast) at uv[f] and a
    stray dot far away."""
    n, m = area.shape
    out = FrameDots()
    for f in range(n):
        pts = np.vstack([uv[f], [[500.0, 500.0]]])
        out.append((pts, compact_looks(np.r_[area[f], 30.0], np.r_[contrast[f], 100.0],
                                       np.full(m + 1, 230.0))))
    return out


def _scene(n=900, seed=4):
    """Two markers moving, their dots' area noisy by about 8 %, the contrast fading from
    150 to 60 grey levels over the recording (the light changing slowly)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n)
    uv = np.stack([np.column_stack([100 + 10 * np.sin(t / 20), 80 + 5 * np.cos(t / 15)]),
                   np.column_stack([150 + 8 * np.sin(t / 25), 90 + 0 * t])], axis=1)
    area = np.column_stack([40 * np.exp(rng.normal(0, 0.08, n)),
                            25 * np.exp(rng.normal(0, 0.08, n))])
    contrast = np.column_stack([np.linspace(150, 60, n), np.linspace(120, 50, n)])
    contrast = contrast * np.exp(rng.normal(0, 0.05, contrast.shape))
    return uv.astype(np.float32), area, contrast


def test_a_real_dot_under_slowly_changing_light_is_not_doubtful():
    uv, area, contrast = _scene()
    dets = _spool_of(area, contrast, uv.astype(float))
    flags = np.zeros(area.shape, np.uint8)
    assert not ap.doubtful_looks(uv, flags, dets).any()
    # the typical contrast follows the light: under 80 grey levels at the end (62 there), where the
    # recording's median is about 105
    typical = ap.typical_looks(*ap.marker_looks(uv, flags, dets))
    assert 60 < np.exp(typical.log_contrast[880, 0]) < 80
    assert 100 < np.exp(typical.log_contrast[450, 0]) < 110
    assert 36 < np.exp(typical.log_area[880, 0]) < 44


def test_a_glint_where_the_marker_is_expected_is_doubtful():
    uv, area, contrast = _scene()
    # frames 400-403: marker 0's dot is hidden and a glint sits where it is expected
    area[400:404, 0] = 6.0
    contrast[400:404, 0] = 250.0
    # frames 600-601: marker 1 on a tooth's edge, a large faint blob
    area[600:602, 1] = 110.0
    contrast[600:602, 1] = 35.0
    dets = _spool_of(area, contrast, uv.astype(float))
    flags = np.zeros(area.shape, np.uint8)
    flags[100:103, 0] = MISSING
    uv[100:103, 0] = np.nan
    flags[600, 1] |= MANUAL                    # a person placed it: never doubtful
    odd = ap.doubtful_looks(uv, flags, dets)
    assert np.flatnonzero(odd[:, 0]).tolist() == [400, 401, 402, 403]
    assert np.flatnonzero(odd[:, 1]).tolist() == [601]


def test_the_one_view_checks_flag_the_glint_before_calibration():
    from analysis.capture.session_tracking import _one_view_checks
    from analysis.capture.tracking import Tracks

    uv, area, contrast = _scene()
    area[400:404, 0], contrast[400:404, 0] = 6.0, 250.0
    dets = _spool_of(area, contrast, uv.astype(float))
    tr = Tracks(uv=uv.copy(), flags=np.zeros(area.shape, np.uint8), markers=("P1", "P3"))
    _one_view_checks({"left": tr}, {"left": dets})
    assert np.flatnonzero(tr.flags[:, 0] & DOUBTFUL).tolist() == [400, 401, 402, 403]
    assert not (tr.flags[:, 1] & DOUBTFUL).any()
    # without the detections, nothing is judged by appearance
    tr2 = Tracks(uv=uv.copy(), flags=np.zeros(area.shape, np.uint8), markers=("P1", "P3"))
    _one_view_checks({"left": tr2})
    assert not (tr2.flags & DOUBTFUL).any()


def test_filled_and_unmatched_positions_have_no_appearance():
    uv, area, contrast = _scene(n=50)
    dets = _spool_of(area, contrast, uv.astype(float))
    flags = np.zeros(area.shape, np.uint8)
    flags[10, 0] = FILLED
    uv[20, 1] += 2.0                           # on no dot
    a, c = ap.marker_looks(uv, flags, dets)
    assert np.isnan(a[10, 0]) and np.isnan(a[20, 1]) and np.isnan(c[20, 1])
    np.testing.assert_allclose(a[11, 0], np.rint(area[11, 0]))
    np.testing.assert_allclose(c[11, 1], np.rint(contrast[11, 1]))


def test_looks_like_takes_a_dot_like_the_marker_and_refuses_a_glint():
    look = compact_looks(np.array([38.0, 6.0, 0.0, 45.0]), np.array([95.0, 250.0, 0.0, 30.0]),
                         np.full(4, 240.0))
    ok = ap.looks_like(look, np.log(40.0), np.log(100.0), 0.08, 0.08)
    assert ok.tolist() == [True, False, True, False]   # area 0: not known, taken
    assert ap.looks_like(look, np.nan, np.nan, 0.08, 0.08).all()


def _stereo_dets(clean, area, contrast):
    """Per view, FrameDots of every marker's true dot with this area and contrast
    (``{view: (n_frames, n_markers)}`` arrays)."""
    out = {}
    for v, u in clean.items():
        out[v] = FrameDots()
        for f in range(len(u)):
            ok = np.isfinite(u[f, :, 0]) & (area[v][f] > 0)
            out[v].append((u[f][ok], compact_looks(area[v][f][ok], contrast[v][f][ok],
                                                   np.full(ok.sum(), 240.0))))
    return out


@pytest.mark.parametrize("glint", [True, False])
def test_the_stereo_check_does_not_refind_a_marker_on_a_glint(glint):
    from test_stereo_check import FPS, _rig, _scene, _views

    from analysis.capture.stereo_check import check_stereo
    from analysis.markers import DEFAULT_MARKERS

    rig, group = _rig()
    _, world, helmet = _scene(n=120)
    clean, flags = _views(rig, world)
    n, m = flags["left"].shape
    p2b, p4 = DEFAULT_MARKERS.index("P2b"), DEFAULT_MARKERS.index("P4")
    area = {v: np.full((n, m), 30.0) for v in clean}
    contrast = {v: np.full((n, m), 150.0) for v in clean}
    uv = {v: u.copy() for v, u in clean.items()}
    # the left view never sees P2b: only in frames 60-63 a dot where it would be, a glint
    # (three times a face dot, brighter) or the corner's own dot turned away (smaller, fainter)
    uv["left"][:, p2b] = np.nan
    flags["left"][:, p2b] = MISSING
    area["left"][:, p2b] = 0.0
    area["left"][60:64, p2b], contrast["left"][60:64, p2b] = (90.0, 220.0) if glint else (14.0, 90.0)
    # P4, lost by the left tracker in frames 20-27: a glint where it is expected, or its dot
    uv["left"][20:28, p4] = np.nan
    flags["left"][20:28, p4] = MISSING
    if glint:
        area["left"][20:28, p4], contrast["left"][20:28, p4] = 5.0, 250.0
    dets = _stereo_dets(clean, area, contrast)
    check = check_stereo(uv, flags, group, DEFAULT_MARKERS, helmet, fps=FPS, dets=dets)
    if glint:
        assert np.isnan(check.uv["left"][60:64, p2b]).all()      # refused, left missing
        assert (check.flags["left"][60:64, p2b] & MISSING).all()
        assert np.isnan(check.uv["left"][20:28, p4]).all()
        assert check.refound["left"] == 0
    else:
        assert np.allclose(check.uv["left"][60:64, p2b], clean["left"][60:64, p2b])
        assert np.allclose(check.uv["left"][20:28, p4], clean["left"][20:28, p4])
        assert not (check.flags["left"][20:28, p4] & DOUBTFUL).any()
        assert check.refound["left"] == 12


def test_the_stereo_check_flags_a_position_on_a_dot_unlike_its_markers():
    from test_stereo_check import FPS, _rig, _scene, _views

    from analysis.capture.stereo_check import check_stereo
    from analysis.markers import DEFAULT_MARKERS

    rig, group = _rig()
    _, world, helmet = _scene(n=120)
    clean, flags = _views(rig, world)
    n, m = flags["left"].shape
    p3 = DEFAULT_MARKERS.index("P3")
    area = {v: np.full((n, m), 30.0) for v in clean}
    contrast = {v: np.full((n, m), 150.0) for v in clean}
    # frames 70-72: the right P3 is on a glint just where its dot should be (the geometry
    # agrees: only its appearance tells)
    area["right"][70:73, p3], contrast["right"][70:73, p3] = 6.0, 250.0
    check = check_stereo(clean, flags, group, DEFAULT_MARKERS, helmet, fps=FPS,
                         dets=_stereo_dets(clean, area, contrast))
    assert np.flatnonzero(check.flags["right"][:, p3] & DOUBTFUL).tolist() == [70, 71, 72]
    assert not (check.flags["left"] & DOUBTFUL).any()
    assert check.reasons["appearance"] == 3
    # without the appearance the same tracks pass
    plain = check_stereo(clean, flags, group, DEFAULT_MARKERS, helmet, fps=FPS,
                         dets={v: [u[f] for f in range(n)] for v, u in clean.items()})
    assert not plain.doubtful.any() and plain.reasons.get("appearance", 0) == 0


def _step_scene(fps: float, seconds: float = 24.0):
    """One marker standing still whose dot grows from 30 to 90 px at 10 s (the light
    changed), sampled at `fps`."""
    n = int(round(seconds * fps))
    t = np.arange(n) / fps
    uv = np.tile(np.array([[100.0, 80.0]], np.float32), (n, 1, 1))
    area = np.where(t < 10.0, 30.0, 90.0)[:, None]
    contrast = np.full((n, 1), 120.0)
    return t, uv, area, contrast


@pytest.mark.parametrize("fps", [25.0, 29.97, 50.0, 60.0])
def test_the_typical_appearance_spans_the_same_seconds_at_any_frame_rate(fps):
    # windows of 6 s centred every 3 s: 4 s after the change every window near holds
    # only the new dot, 4 s before it only the old one (windows of 300 frames at 25
    # frames/s span 12 s: there the typical was still 5/6 of the way from 30 to 90)
    t, uv, area, contrast = _step_scene(fps)
    dets = _spool_of(area, contrast, uv.astype(float))
    flags = np.zeros(area.shape, np.uint8)
    typical = ap.typical_looks(*ap.marker_looks(uv, flags, dets), fps=fps)
    assert ap.window_frames(fps) == int(round(6.0 * fps))
    after, before = np.searchsorted(t, 14.0), np.searchsorted(t, 6.0)
    assert np.exp(typical.log_area[after, 0]) == pytest.approx(90.0, rel=1e-5)
    assert np.exp(typical.log_area[before, 0]) == pytest.approx(30.0, rel=1e-5)
    # and the positions judged odd are those of the same 0.6 s before the change, where the
    # typical already leans to the new size (with 300-frame windows: 1.2 s after it at 25
    # frames/s, none at 30 or 60)
    odd = ap.doubtful_looks(uv, flags, dets, fps=fps)[:, 0]
    assert 9.35 < t[odd].min() < 9.45 and t[odd].max() < 10.0
    assert odd.sum() == pytest.approx(0.6 * fps, abs=1.5)


def test_the_window_statistics_are_numpys_nanmedian_and_mad_of_each_window():
    rng = np.random.default_rng(3)
    x = np.log(rng.integers(1, 300, (1000, 3)).astype(np.float32))
    x[rng.random(x.shape) < 0.3] = np.nan
    x[:, 2] = np.nan
    x[100:500, 1] = np.nan
    centres, med, spread = ap.window_stats(x, 300, 20)
    assert centres.tolist()[:3] == [75, 225, 375] and centres[-1] == 975
    for i, c in enumerate(centres):
        a, b = max(0, c - 150), min(1000, c + 151)
        if b - a < 300:
            a = max(0, b - 300)
            b = min(1000, a + 300)
        part = x[a:b]
        with np.errstate(all="ignore"), pytest.warns(RuntimeWarning):
            want = np.nanmedian(part, axis=0)
            mad = 1.4826 * np.nanmedian(np.abs(part - want), axis=0)
        ok = np.isfinite(part).sum(axis=0) >= 20
        np.testing.assert_array_equal(med[i], np.where(ok, want, np.nan))
        np.testing.assert_array_equal(spread[i], np.where(ok, mad, np.nan))
    assert np.isnan(med[:, 2]).all() and np.isnan(med[1:3, 1]).all()


def test_view_looks_read_again_only_what_the_refinds_changed_with_the_same_result():
    uv, area, contrast = _scene(n=400)
    area[200:203, 0] = 6.0                     # a glint there
    dets = {"left": _spool_of(area, contrast, uv.astype(float))}
    flags = {"left": np.zeros(area.shape, np.uint8)}
    flags["left"][50:60, 1] = MISSING
    uv_v = {"left": uv.copy()}
    uv_v["left"][50:60, 1] = np.nan
    looks = ap.ViewLooks(uv_v, flags, dets, ["P1", "P3"])
    # re-finds: marker 1 found again in frames 50-59, and marker 0 moved onto no dot in 300
    now_uv, now_fl = uv.copy(), np.zeros(area.shape, np.uint8)
    now_uv[300, 0] += 3.0
    reads = []
    spool = dets["left"]

    class Counting:
        def __len__(self):
            return len(spool)

        def __getitem__(self, f):
            reads.append(f)
            return spool[f]

        def looks(self, f):
            return spool.looks(f)

    looks.dets = {"left": Counting()}
    odd = looks.odd("left", now_uv, now_fl)
    assert sorted(set(reads)) == list(range(50, 60)) + [300]
    fresh = ap.ViewLooks({"left": now_uv}, {"left": now_fl}, dets, ["P1", "P3"],
                         windows=looks.windows)
    np.testing.assert_array_equal(odd, fresh.odd("left", now_uv, now_fl))
    assert np.flatnonzero(odd[:, 0]).tolist() == [200, 201, 202]
    # built from an earlier one's windows it reads nothing and holds the same typical
    again = ap.ViewLooks(uv_v, flags, {"left": Counting()}, ["P1", "P3"], windows=looks.windows)
    reads.clear()
    for name in ("log_area", "log_contrast", "spread_area", "spread_contrast"):
        np.testing.assert_array_equal(getattr(again.typical["left"], name),
                                      getattr(looks.typical["left"], name))
    assert reads == []
