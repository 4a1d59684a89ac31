"""Articulatory targets (Section 3.4): synthetic curves with known answers, the simulator's
planted targets, the command line, the pipeline step and export, the trajectory panel's job."""

from __future__ import annotations

import csv
import shutil

import numpy as np
import pytest

from analysis.cli import main
from analysis.errors import WorkbenchError
from analysis.markers import FACE_MARKERS, TRACK_FLAGS, target_index
from analysis.session.store import ProjectStore
from analysis.visemes.evaluation import score_targets
from analysis.visemes.targets import CSV_COLUMNS, Target, find_targets

FPS = 50.0
MARKERS = list(FACE_MARKERS)
WORDS = "papa,tite,lala,chucho,sassa,áe"


def _head(n: int = 60) -> np.ndarray:
    """Still markers at distinct rest positions (mm), (n, 5, 3)."""
    rest = np.array([[0, -30, 96], [26, -40, 82], [0, -46, 95], [0, -74, 85], [-26, -40, 82]],
                    dtype=float)
    return np.repeat(rest[None], n, axis=0)


def _one(head, phones, words=None, **kw):
    words = words if words is not None else [[0.0, 1.2, "word"]]
    return find_targets(head, MARKERS, FPS, phones, words, **kw)


# -- synthetic curves -------------------------------------------------------------------

@pytest.mark.parametrize("t0", [0.4137, 0.42, 0.4481])
def test_stationary_point_at_a_sub_frame_instant(t0):
    head = _head()
    t = np.arange(60) / FPS
    head[:, 3, 1] += 40.0 * (t - t0) ** 2 - 3.0          # P4 y: a parabola, lowest at t0
    head[:, 1, 0] += 0.5 * np.sin(t)                      # P2 x moves, but less
    found = _one(head, [[0.3, 0.6, "a"]])
    (tg,) = found.targets
    assert (tg.marker, tg.axis, tg.stationary) == ("P4", "y", True)
    assert tg.target_s == pytest.approx(t0, abs=1e-7)     # a parabola is the model's symmetric case
    assert tg.frame == round(t0 * FPS)
    # the 12 values are those of P1..P4 at target_s (a cubic spline between frames)
    want = _head(1)[0, :4].copy()
    want[3, 1] += -3.0
    want[1, 0] += 0.5 * np.sin(t0)
    np.testing.assert_allclose(tg.target, want.ravel(), atol=1e-5)


@pytest.mark.parametrize("t0", [0.4137, 0.43, 0.4481])
def test_a_lopsided_turn_is_placed_where_it_is(t0):
    """Fast on one side, slow on the other (a word-final vowel before the rest posture):
    the three-sample parabola leaned towards the slow side by up to half a frame."""
    head = _head()
    t = np.arange(60) / FPS
    tau = t - t0
    fast, slow = t0 - 0.3, 0.3                            # s from the turn to the knots around
    s_l, s_r = np.clip(-tau / fast, 0, 1), np.clip(tau / slow, 0, 1)
    # Eq. 1's Hermite pieces on each side, zero slope at t0
    head[:, 3, 1] += np.where(tau < 0, 6.0 * (3 * s_l ** 2 - 2 * s_l ** 3),
                              1.5 * (3 * s_r ** 2 - 2 * s_r ** 3))
    (tg,) = _one(head, [[0.38, 0.5, "ɐ"]]).targets
    assert (tg.marker, tg.axis, tg.stationary) == ("P4", "y", True)
    assert tg.target_s == pytest.approx(t0, abs=0.05 / FPS)
    k = int(round(t0 * FPS))
    d = np.diff(head[k - 2:k + 3, 3, 1])                  # what the parabola made of it
    parabola = (k - 1 + 0.5 * (d[0] + d[1]) / (d[0] - d[1])) if d[0] * d[1] <= 0 else \
        (k + 0.5 * (d[1] + d[2]) / (d[1] - d[2]))
    assert abs(tg.target_s - t0) < 0.5 * abs(parabola / FPS - t0) or \
        abs(parabola / FPS - t0) < 0.05 / FPS


def test_the_first_stationary_point_and_the_two_frame_extension():
    head = _head()
    t = np.arange(60) / FPS
    head[:, 2, 1] += 3.0 * np.cos(2 * np.pi * (t - 0.285) / 0.2)   # P3 y: extremes every 0.1 s
    # the interval starts at 0.31 s; frames 14 and 15 (0.28, 0.30 s) extend it, so the
    # extremum at 0.285 s comes first, before the sound
    (tg,) = _one(head, [[0.31, 0.52, "p"]]).targets
    assert tg.target_s == pytest.approx(0.285, abs=0.1 / FPS) and tg.stationary
    # without the extension the next one (0.385 s) is the first
    (tg,) = _one(head, [[0.31, 0.52, "p"]], extend_frames=0).targets
    assert tg.target_s == pytest.approx(0.385, abs=0.1 / FPS)


def test_a_stationary_point_before_the_extended_interval_is_not_taken():
    head = _head()
    t = np.arange(60) / FPS
    head[:, 3, 2] += 20.0 * (t - 0.255) ** 2               # lowest at 0.255 s, rising after
    (tg,) = _one(head, [[0.31, 0.5, "a"]]).targets     # extended interval from 0.28 s
    assert (tg.marker, tg.axis) == ("P4", "z")
    assert not tg.stationary and tg.target_s == pytest.approx(0.28)   # its slow end


def test_no_turn_the_coordinate_touching_zero_speed():
    head = _head()
    t = np.arange(60) / FPS
    head[:, 0, 2] += 2000.0 * (t - 0.4137) ** 3             # P1 z rises, stopping at 0.4137 s
    (tg,) = _one(head, [[0.3, 0.56, "u"]]).targets
    assert (tg.marker, tg.axis, tg.stationary) == ("P1", "z", False)
    assert tg.target_s == pytest.approx(0.4137, abs=0.5 / FPS)


def test_no_turn_no_pause_the_slower_end():
    head = _head()
    t = np.arange(60) / FPS
    head[:, 1, 0] += np.exp(8 * t)                          # P2 x speeds up all the way
    (tg,) = _one(head, [[0.3, 0.5, "i"]]).targets
    assert (tg.marker, tg.axis, tg.stationary) == ("P2", "x", False)
    assert tg.target_s == pytest.approx(13 / FPS)           # the first frame of the extension


def test_missing_samples_give_a_reason_and_pauses_are_skipped():
    head = _head()
    t = np.arange(60) / FPS
    head[:, 3, 1] += 4.0 * np.cos(2 * np.pi * t / 0.4)
    head[20:23, 2] = np.nan                                 # P3 lost in frames 20-22 (0.40-0.44 s)
    head[2, 0] = np.nan                                     # P1 lost in a pause: harmless
    phones = [[0.0, 0.1, ""], [0.1, 0.2, "p"], [0.2, 0.42, "a"], [0.42, 0.5, "p"],
              [0.5, 0.7, "ɐ"], [0.7, 0.8, ""], [0.8, 0.95, "u"], [0.95, 1.2, ""]]
    words = [[0.0, 0.1, ""], [0.1, 0.7, "papa"], [0.7, 0.8, ""], [0.8, 0.95, "u"],
             [0.95, 1.2, ""]]
    found = _one(head, phones, words, max_gap_frames=0)    # no gap bridged
    assert found.n_silence == 3
    assert [(t.phone, t.word, t.word_index, t.left, t.right) for t in found.targets] == [
        ("p", "papa", 0, None, "a"), ("ɐ", "papa", 0, "p", None), ("u", "u", 1, None, None)]
    reasons = {(u.phone, u.start_s): u.reason for u in found.unresolved}
    assert reasons == {("a", 0.2): "no 3D position of P3 in frame 20",      # frames 8-20
                       ("p", 0.42): "no 3D position of P3 in frames 20-22"}
    # by default a gap of up to 8 frames is bridged, and the targets near it say so
    found = _one(head, phones, words)
    assert not found.unresolved and len(found.targets) == 5
    assert [t.filled for t in found.targets] == [(), ("P3",), ("P3",), (), ()]
    np.testing.assert_allclose([t.target[7] for t in found.targets], -46.0, atol=1e-9)
    head[18:27, 2] = np.nan                                 # 9 frames: too long to bridge
    found = _one(head, phones, words)
    assert {u.phone: u.reason for u in found.unresolved} == {
        "a": "no 3D position of P3 in frames 18-20 (a gap longer than 8 frames)",
        "p": "no 3D position of P3 in frames 19-24 (a gap longer than 8 frames)",
        "ɐ": "no 3D position of P3 in frames 23-26 (a gap longer than 8 frames)"}


def test_positions_the_trajectories_flag_are_named_by_the_targets_they_feed():
    head = _head()
    t = np.arange(60) / FPS
    head[:, 3, 1] += 4.0 * np.cos(2 * np.pi * t / 0.4)      # P4 y lowest at 0.2, 0.6 s
    flags = np.zeros(head.shape[:2], dtype=np.uint8)
    flags[11, 0] = TRACK_FLAGS["filled"]                     # P1 interpolated by the tracker
    flags[30, 1] = TRACK_FLAGS["manual"]                     # P2 corrected by a person: fine
    found = _one(head, [[0.1, 0.3, "a"], [0.5, 0.7, "a"]], flags=flags)
    assert [t.filled for t in found.targets] == [("P1",), ()]
    with pytest.raises(WorkbenchError, match="flags must be"):
        _one(head, [[0.1, 0.3, "a"]], flags=flags[:, :2])


def test_records_round_trip_and_bad_input():
    head = _head()
    head[:, 3, 1] += np.linspace(0, 1, 60) ** 2
    (tg,) = _one(head, [[0.3, 0.5, "a"]]).targets
    rec = tg.to_dict()
    assert set(rec) == {"word", "word_index", "phone", "left", "right", "start_s", "end_s",
                        "target_s", "frame", "marker", "axis", "target", "stationary", "filled"}
    assert isinstance(rec["target"], list) and len(rec["target"]) == 12
    assert Target.from_dict(rec) == tg
    with pytest.raises(WorkbenchError, match="no P4"):
        find_targets(head[:, :3], MARKERS[:3], FPS, [[0.3, 0.5, "a"]], [])
    with pytest.raises(WorkbenchError, match=r"\(n_frames, n_markers, 3\)"):
        find_targets(head[..., :2], MARKERS, FPS, [[0.3, 0.5, "a"]], [])
    found = _one(head, [[1.5, 1.7, "a"]])                  # after the end of the recording
    assert not found.targets and "fewer than two frames" in found.unresolved[0].reason


# -- the simulator's planted targets ------------------------------------------------------

@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    sim = pytest.importorskip("analysis.simulate.session")
    return sim.simulate_session(tmp_path_factory.mktemp("sim") / "words", corpus=WORDS, seed=1)


@pytest.fixture(scope="module")
def truth(simulated):
    from analysis.simulate import read_truth
    return read_truth(simulated)


def test_planted_targets_found_on_truth_trajectories(truth):
    seg = truth.segmentation
    found = find_targets(truth.head, truth.markers, truth.fps, seg["phones"], seg["words"])
    assert not found.unresolved
    assert found.n_silence == sum(1 for p in seg["phones"] if not p[2])
    planted = truth.realisations
    got = [(t.word, t.word_index, t.phone, t.left, t.right) for t in found.targets]
    assert got == [(r["word"], r["word_index"], r["phone"], r["left"], r["right"]) for r in planted]
    score = score_targets(found.records(), planted, truth.fps)
    assert score.n_matched == len(planted) == 22
    assert score.within_2 >= 0.95 and score.within_1 >= 0.85
    assert score.median_dt_s <= 0.3 / truth.fps
    assert score.median_dist_mm < 0.15
    # a bilabial's target comes before its sound, in the two frames of the extension
    for t in found.targets:
        if t.phone == "p":
            assert t.start_s - 2 / truth.fps <= t.target_s < t.start_s


def test_pipeline_finds_targets_and_exports_them(simulated, truth, tmp_path, capsys):
    folder = tmp_path / "words"
    shutil.copytree(simulated, folder)
    assert main(["pipeline", str(folder)]) == 0
    capsys.readouterr()
    with ProjectStore(folder / "project.sqlite", readonly=True) as store:
        records = store.get_targets()
    score = score_targets(records, truth.realisations, truth.fps)
    assert score.n_matched >= 20
    assert score.within_2 >= 0.9 and score.median_dist_mm < 0.35
    with open(folder / "export" / "targets.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == CSV_COLUMNS == (
        ["word", "phone", "left", "right", "start_s", "end_s", "target_s", "marker", "axis"]
        + [f"P{i}_{a}" for i in range(1, 5) for a in "xyz"] + ["viseme", "filled"])
    assert len(rows) == len(records) + 1
    first = dict(zip(rows[0], rows[1]))
    # the pipeline clustered the targets: each row names its viseme (phoneme + index, as p1)
    assert first["left"] == "" and first["viseme"].startswith(first["phone"]), first
    assert float(first["P4_y"]) == pytest.approx(records[0]["target"][10], abs=1e-4)
    # each row names the fiducials filled near its target, as the stored record does
    assert [r[-1].split() for r in rows[1:]] == [list(r.get("filled", ())) for r in records]
    # the command alone, with its own CSV
    assert main(["targets", str(folder), "--csv", str(tmp_path / "t.csv")]) == 0
    out = capsys.readouterr().out
    assert f"{len(records)} targets" in out and "pauses skipped" in out
    assert (tmp_path / "t.csv").read_text(encoding="utf-8") == \
        (folder / "export" / "targets.csv").read_text(encoding="utf-8")


def test_command_names_the_missing_step(simulated, tmp_path, capsys):
    folder = tmp_path / "words"
    shutil.copytree(simulated, folder)
    assert main(["targets", str(folder)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("no 3D trajectories: triangulate first (`visemes reconstruct`, or "
                        "Triangulate in the window's calibration panel)")
    assert len(err.splitlines()) == 1
    from analysis.simulate import read_truth
    with ProjectStore(folder / "project.sqlite") as store:
        store.put_arrays("trajectories", {"head": read_truth(folder).head},
                         {"markers": list(read_truth(folder).markers), "fps": FPS})
    assert main(["targets", str(folder)]) == 2
    assert capsys.readouterr().err.strip().endswith("no phone segmentation: run `visemes "
                                                    "segment` first")


# -- the trajectory panel's job -----------------------------------------------------------

@pytest.mark.gui
def test_panel_finds_targets_and_draws_them(qtbot, simulated, truth, tmp_path):
    import pyqtgraph as pg

    from _gui_helpers import make_window

    folder = tmp_path / "words"
    shutil.copytree(simulated, folder)
    with ProjectStore(folder / "project.sqlite") as store:
        store.put_arrays("trajectories", {"head": truth.head},
                         {"markers": list(truth.markers), "fps": truth.fps})
    win = make_window(qtbot, tmp_path, folder)
    plots = win.panels["trajectories"]
    plots.targets_button.click()                       # no segmentation yet: a message
    qtbot.waitUntil(lambda: plots.worker is None, timeout=20000)
    assert win.messages.messages[-1].level == "error"
    assert "no phone segmentation: press 'Align all'" in win.messages.messages[-1].text
    with ProjectStore(folder / "project.sqlite") as store:
        store.put_segmentation(truth.segmentation)
    win.session.results_changed("segmentation")
    plots.targets_button.click()
    assert not plots.targets_button.isEnabled()
    qtbot.waitUntil(lambda: plots.worker is None, timeout=20000)
    assert plots.targets_button.isEnabled()
    n = len(truth.realisations)
    assert f"{n} targets" in plots.info.text()
    with ProjectStore(folder / "project.sqlite", readonly=True) as store:
        records = store.get_targets()
    assert len(records) == n
    dots = [i for i in plots._items if isinstance(i, pg.ScatterPlotItem)]
    big = [d for d in dots if d.opts["size"] == 10]
    assert sum(len(d.data) for d in dots) == 3 * 4 * n
    assert sum(len(d.data) for d in big) == n          # one deciding dot per target
    # the deciding dot sits on its curve (displacement view: minus the marker's median)
    rec = records[0]
    a = "xyz".index(rec["axis"])
    j = truth.markers.index(rec["marker"])
    curve = truth.head[:, j, a] - np.median(truth.head[:, j, a])
    value = rec["target"][target_index(rec["marker"], a)]
    drawn = [(x, y) for d in big for x, y in zip(d.data["x"], d.data["y"])
             if abs(x - rec["target_s"]) < 1e-9]
    assert drawn and drawn[0][1] == pytest.approx(value - np.median(truth.head[:, j, a]))
    assert min(np.abs(curve - drawn[0][1])) < 1.0


@pytest.mark.gui
def test_panel_warns_when_the_trajectories_are_out_of_date(qtbot, simulated, truth, tmp_path):
    from _gui_helpers import make_window

    folder = tmp_path / "words"
    shutil.copytree(simulated, folder)
    with ProjectStore(folder / "project.sqlite") as store:
        store.put_tracks("left", np.zeros((truth.head.shape[0], 1, 2)),
                         np.zeros((truth.head.shape[0], 1), np.uint8), {"markers": ["P1"]})
        store.put_arrays("trajectories", {"head": truth.head},
                         {"markers": list(truth.markers), "fps": truth.fps, "views": ["left"],
                          "inputs": "made from other tracks"})
        store.put_segmentation(truth.segmentation)
    win = make_window(qtbot, tmp_path, folder)
    plots = win.panels["trajectories"]
    plots.targets_button.click()
    qtbot.waitUntil(lambda: plots.worker is None, timeout=20000)
    assert any("older than the last edits" in m.text and m.level == "warning"
               for m in win.messages.messages)


def test_a_target_beside_a_long_gap_is_never_nan():
    # P2 missing from frame 19 on (longer than any bridged gap); the phone's target falls
    # on frame 18 or after it: a target on frame 18 is frame 18's value, one after is skipped
    t = np.arange(40) / 25.0
    head = np.zeros((40, 4, 3))
    head[:, 3, 1] = -5.0 * np.cos(2 * np.pi * (t - 0.72) / 1.2)      # P4 y lowest at 0.72 s
    head[19:, 1] = np.nan
    found = find_targets(head, ["P1", "P2", "P3", "P4"], 25.0,
                         [[0.0, 0.6, ""], [0.6, 0.74, "a"], [0.74, 1.2, "u"]],
                         [[0.6, 1.2, "au"]])
    for tg in found.targets:
        assert np.isfinite(tg.target).all(), tg
    assert [tg.phone for tg in found.targets] == ["a"]
    assert found.targets[0].frame == 18 and found.targets[0].target[3:6] == (0.0, 0.0, 0.0)
    assert [u.phone for u in found.unresolved] == ["u"]
    assert "P2" in found.unresolved[0].reason
