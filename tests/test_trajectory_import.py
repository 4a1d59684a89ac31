"""Trajectories from other capture systems: C3D and CSV into a session, then the analysis."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from analysis.capture.reconstruct import trajectories_out_of_date, write_trajectories_csv
from analysis.capture.trajectory_import import (import_trajectories, parse_mapping,
                                                read_marker_file, resample)
from analysis.cli import main
from analysis.errors import WorkbenchError
from analysis.markers import FIDUCIALS, REFERENCE_POINTS, TRACK_FLAGS
from analysis.session.store import open_store
from analysis.visemes.evaluation import score_targets
from analysis.visemes.targets import find_targets, targets_session

MAP = {m: m for m in FIDUCIALS}


@pytest.fixture(scope="module")
def truth50():
    from analysis.simulate import plan_session

    return plan_session(corpus="demo", seed=0).truth()


def _head(truth, key="head", names=FIDUCIALS):
    return np.array([truth[key][m] for m in names], dtype=float).transpose(1, 0, 2)


def _targets(head, names, fps, truth):
    seg = truth["segmentation"]
    return find_targets(head, list(names), fps, seg["phones"], seg["words"])


def _segment(session, truth):
    with open_store(session) as store:
        store.put_segmentation(truth["segmentation"])


# -- C3D files from other systems ---------------------------------------------------------

C3D = "c3d"


def test_real_c3d_files_read(shared_data):
    folder = shared_data / C3D
    a = read_marker_file(folder / "BTKData_c3d.org_sample01_Eb015pi.c3d")
    assert (a.format, a.points.shape, a.rate) == ("c3d", (450, 26, 3), 50.0)   # its README
    assert a.names[:3] == ["RFT1", "RFT2", "RFT3"]
    # integer storage scaled to mm: coordinates of a person walking in a lab, metres apart
    assert 1000 < np.nanmax(np.abs(a.points)) < 5000 and np.isnan(a.points).any()
    b = read_marker_file(folder / "BTKData_c3d.org_sample02_pc_real.c3d")
    assert b.points.shape == (89, 36, 3) and b.rate == 50.0
    cube = read_marker_file(folder / "BTKData_others_MyCube.c3d")
    assert cube.points.shape == (1, 14, 3) and np.isfinite(cube.points).all()


def test_real_c3d_into_a_new_session_with_a_head_frame_from_reference_markers(shared_data, tmp_path):
    src = shared_data / C3D / "BTKData_c3d.org_sample01_Eb015pi.c3d"
    out = tmp_path / "walk"
    code = main(["import-trajectories", str(out), str(src), "--map",
                 "P1=RFT1,P2=RFT2,P3=RFT3,P4=LFT1", "--reference", "PV1,PV2,PV3,pv4"])
    assert code == 0
    manifest = json.loads((out / "session.json").read_text())
    assert manifest["cameras"] == {} and manifest["n_frames"] == 450
    from analysis.session.manifest import load_session

    session = load_session(out)
    with open_store(session) as store:
        arrays, meta = store.get_arrays("trajectories")
        assert trajectories_out_of_date(session, store) is False
    assert set(arrays) >= {"head", "world", "residual_px", "residual_mm", "head_R", "head_t",
                           "rejected", "head_rms_mm", "flags"}
    assert meta["markers"][:4] == list(FIDUCIALS) and meta["fps"] == 50.0
    # the pelvis markers are (nearly) rigid: in the fitted head frame they stay put
    ref = arrays["head"][:, 4:]
    spread = np.nanmax(np.nanstd(ref, axis=0))
    assert spread < 15.0, spread                       # skin markers on a walking pelvis
    walk = np.nanstd(arrays["world"][:, 4:], axis=0).max()
    assert walk > 20 * spread                          # while they travel metres in the lab
    missing = np.isnan(arrays["head"][..., 0])
    assert ((arrays["flags"] & TRACK_FLAGS["missing"]) > 0).tolist() == missing.tolist()


def test_bad_files_and_missing_markers_write_nothing(shared_data, tmp_path, capsys):
    src = shared_data / C3D / "BTKData_c3d.org_sample02_pc_real.c3d"
    out = tmp_path / "new"
    assert main(["import-trajectories", str(out), str(src), "--map",
                 "P1=RFT1,P2=RFT2,P3=RFT3,P4=CHIN"]) == 2
    err = capsys.readouterr().err
    assert "sample02_pc_real.c3d: no marker 'CHIN' in the file (it has: RFT1" in err
    assert not out.exists() and list(tmp_path.iterdir()) == []
    junk = tmp_path / "junk.c3d"
    junk.write_bytes(b"\x02P" + bytes(range(256)) * 4)
    assert main(["import-trajectories", str(out), str(junk), "--map", "P1=a,P2=b,P3=c,P4=d"]) == 2
    assert "junk.c3d: not a readable C3D file" in capsys.readouterr().err
    assert main(["import-trajectories", str(out), str(src), "--map", "P1=RFT1,P2=RFT2"]) == 2
    assert "gives no P3, P4" in capsys.readouterr().err
    assert main(["import-trajectories", str(out), str(src), "--map",
                 "P1=RFT1,P2=RFT2,P3=RFT3,P4=LFT1", "--reference", "RSK1,RSK2"]) == 2
    assert "at least three" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["junk.c3d"]


# -- CSV, round trips from a simulated truth ------------------------------------------------

def test_our_trajectories_csv_round_trips_and_gives_the_same_targets(truth50, tmp_path, capsys):
    head = _head(truth50)
    head[100:104, 2] = np.nan                          # a gap in P3
    csv_path = write_trajectories_csv(tmp_path / "trajectories.csv", head,
                                      np.full(head.shape[:2], 0.05), list(FIDUCIALS), 50.0)
    session, imported = import_trajectories(tmp_path / "s", csv_path, MAP)
    with open_store(session) as store:
        got = store.get_arrays("trajectories")[0]["head"]
    assert got.shape == head.shape
    np.testing.assert_allclose(got, head, atol=6e-5)   # the CSV's 4 decimals, NaN kept
    assert imported.missing["P3"] == 4
    _segment(session, truth50)
    with open_store(session) as store:
        found = targets_session(session, store).records()
    ref = _targets(head, FIDUCIALS, 50.0, truth50).records()
    assert len(found) == len(ref)
    assert any(r["filled"] == ["P3"] for r in found)   # the 4-frame gap, bridged and said
    for a, b in zip(found, ref):
        assert a["phone"] == b["phone"] and abs(a["target_s"] - b["target_s"]) < 1e-3
        assert np.abs(np.subtract(a["target"], b["target"])).max() < 1e-3
    assert main(["targets", str(session.folder)]) == 0
    assert "near positions not measured" in capsys.readouterr().out
    assert main(["info", str(session.folder)]) == 0
    assert "imported from trajectories.csv (csv-long, 50 samples/s)" in capsys.readouterr().out


def test_pipeline_on_an_imported_session_asks_for_its_segmentation_then_runs(truth50, tmp_path,
                                                                            capsys):
    from analysis.speech.segmentation import Segmentation
    from analysis.speech.textgrid import write_textgrid

    head = _head(truth50)
    csv_path = write_trajectories_csv(tmp_path / "trajectories.csv", head,
                                      np.full(head.shape[:2], 0.05), list(FIDUCIALS), 50.0)
    session, _ = import_trajectories(tmp_path / "s", csv_path, MAP)
    folder = str(session.folder)
    capsys.readouterr()
    # no audio and no segmentation: one line saying what to do, nothing computed
    assert main(["pipeline", folder]) == 2
    err = capsys.readouterr().err
    assert "no audio to segment" in err and "--from-textgrid" in err
    with open_store(session) as store:
        assert store.get_targets() is None
    grid = write_textgrid(tmp_path / "truth.TextGrid",
                          Segmentation.from_dict(truth50["segmentation"]))
    assert main(["segment", folder, "--from-textgrid", str(grid)]) == 0
    capsys.readouterr()
    assert main(["pipeline", folder]) == 0
    err = capsys.readouterr().err
    assert "[segment] skipped: no audio (the imported segmentation is kept)" in err
    assert "[targets] done" in err
    with open_store(session) as store:
        assert len(store.get_targets()) == len(_targets(head, FIDUCIALS, 50.0, truth50).records())


def _write_wide(path, names, points, rate, *, scale=1.0, start=0):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time_s"] + [f"{n}_{a}" for n in names for a in "xyz"])
        for i, row in enumerate(points):
            w.writerow([f"{(start + i) / rate:.6f}"]
                       + ["" if not np.isfinite(v) else f"{v * scale:.7f}" for v in row.ravel()])


@pytest.fixture(scope="module")
def truth100():
    from analysis.simulate import SimulationOptions, plan_session

    return plan_session(corpus="demo", seed=0, options=SimulationOptions(fps=100.0)).truth()


def test_world_csv_at_100_hz_in_metres_with_helmet_references(truth100, tmp_path):
    """World coordinates from a 100 Hz system, head frame from R1..R15 of our helmet:
    resampled to 50 frames/s, the targets match those of the truth at 50 frames/s."""
    names = list(FIDUCIALS) + list(REFERENCE_POINTS)
    world = _head(truth100, "world", names)
    world[401:403, 0] = np.nan                         # 20 ms without P1: interpolated
    world[450:480, 3] = np.nan                         # 300 ms without P4: left empty
    path = tmp_path / "vicon.csv"
    _write_wide(path, [f"M{n}" for n in names], world, 100.0, scale=1e-3)
    mapping = {n: f"M{n}" for n in FIDUCIALS}
    reference = {r: f"M{r}" for r in REFERENCE_POINTS}
    session, imported = import_trajectories(tmp_path / "s", path, mapping, reference=reference,
                                            units="m", max_gap_s=0.03)
    with open_store(session) as store:
        arrays, meta = store.get_arrays("trajectories")
    head50 = _head(truth100)[::2]
    n = min(len(head50), imported.n_frames)
    got = arrays["head"][:n, :4]
    assert "helmet.json" in meta["imported"]["head_frame"]
    err = np.abs(got - head50[:n])
    ok = np.isfinite(err)
    # the 20 Hz anti-alias filter shaves the fastest lip movements a little
    assert np.nanmedian(err) < 0.01 and np.nanpercentile(err, 99) < 0.2, np.nanmax(err)
    # the 300 ms gap of P4 stays empty; the 20 ms gap of P1 is bridged and flagged
    assert np.isnan(got[225:240, 3]).all() and np.isfinite(got[[224, 240], 3]).all()
    assert arrays["flags"][201, 0] & TRACK_FLAGS["filled"]
    assert ok[:, :3].all()
    seg = truth100["segmentation"]
    found = find_targets(arrays["head"], meta["markers"], 50.0, seg["phones"], seg["words"])
    ref = find_targets(head50, list(FIDUCIALS), 50.0, seg["phones"], seg["words"])
    real = truth100["realisations"]
    s_found = score_targets(found.records(), real, 50.0)
    s_ref = score_targets(ref.records(), real, 50.0)
    assert s_found.n_matched >= s_ref.n_matched - 2    # the phones in P4's gap get none
    assert abs(s_found.median_dt_s - s_ref.median_dt_s) < 2e-3
    assert s_found.median_dist_mm < s_ref.median_dist_mm + 0.05


def test_csv_errors_name_the_file_and_the_line(tmp_path):
    p = tmp_path / "a.csv"
    p.write_text("time_s,UL_x,UL_y,UL_z\n0.0,1,2,3\n0.02,1,x,3\n")
    with pytest.raises(WorkbenchError, match=r"a.csv:3: column 'UL_y': 'x' is not a number"):
        read_marker_file(p)
    p.write_text("frame,UL_x,UL_y,UL_z\n0,1,2,3\n1,1,2,3\n")
    with pytest.raises(WorkbenchError, match="--rate"):
        read_marker_file(p)
    assert read_marker_file(p, rate=100.0).rate == 100.0
    p.write_text("frame,UL_x,UL_y\n0,1,2\n")
    with pytest.raises(WorkbenchError, match="'UL' lacks one of its"):
        read_marker_file(p, rate=100.0)
    p.write_text("time_s,UL_x,UL_y,UL_z\n0.02,1,2,3\n0.0,1,2,3\n")
    with pytest.raises(WorkbenchError, match="does not increase"):
        read_marker_file(p)
    p.write_text('time_s,"UL\n_x",UL_y,UL_z\n0.0,1,2,3\n')    # a quoted line break
    with pytest.raises(WorkbenchError, match=r"column name 'UL\\n_x' holds a control") as e:
        read_marker_file(p)
    assert "\n" not in str(e.value)
    p.write_text('frame,time_s,marker,x,y,z\n0,0,"P\n1",1,2,3\n')
    with pytest.raises(WorkbenchError, match="marker name 'P.*holds a control") as e:
        read_marker_file(p, rate=50.0)
    assert "\n" not in str(e.value)
    (tmp_path / "a.trc").write_text("x")
    with pytest.raises(WorkbenchError, match="unknown trajectory file type"):
        read_marker_file(tmp_path / "a.trc")
    with pytest.raises(WorkbenchError, match="mapped twice"):
        parse_mapping("P1=a,P1=b")
    assert parse_mapping("P1=UL, LFHD") == {"P1": "UL", "LFHD": "LFHD"}


def test_existing_session_keeps_its_trajectories_unless_replaced(truth50, tmp_path, capsys):
    head = _head(truth50)
    path = tmp_path / "t.csv"
    _write_wide(path, list(FIDUCIALS), head, 50.0)
    folder = tmp_path / "s"
    args = ["import-trajectories", str(folder), str(path), "--map", "P1=P1,P2=P2,P3=P3,P4=P4"]
    assert main(args) == 0
    capsys.readouterr()
    assert main(args) == 2
    assert "already has trajectories" in capsys.readouterr().err
    assert main(args + ["--replace"]) == 0
    assert main(args + ["--replace", "--fps", "25"]) == 2
    assert "runs at 50 frames/s, not 25" in capsys.readouterr().err
    other = tmp_path / "full"
    other.mkdir()
    (other / "x.txt").write_text("x")
    assert main(["import-trajectories", str(other), str(path), "--map",
                 "P1=P1,P2=P2,P3=P3,P4=P4"]) == 2
    assert "nor an empty folder" in capsys.readouterr().err
    # a session without video: tracking says so, the pipeline skips the video steps
    assert main(["track", str(folder)]) == 2
    assert "no video to track" in capsys.readouterr().err


def test_resample_upsampling_keeps_samples_and_gaps():
    t = np.arange(20) / 10.0
    x = np.stack([np.sin(t), np.cos(t), t], axis=1)[:, None, :]
    x[8:12] = np.nan
    out, filled = resample(x, 10.0, np.arange(80) / 40.0)
    np.testing.assert_allclose(out[::4][:8, 0], x[:8, 0], atol=1e-12)   # through the samples
    assert np.isnan(out[29:47, 0]).all() and not filled.any()             # 0.7-1.2 s gap empty
    out, filled = resample(x, 10.0, np.arange(80) / 40.0, max_gap_s=0.5)
    assert np.isfinite(out[:77, 0]).all() and filled[29:47, 0].all()
    assert np.isnan(out[77:, 0]).all()                                    # past the last sample


def test_a_session_without_video_must_say_its_length(tmp_path):
    from analysis.errors import ManifestError
    from analysis.session.manifest import load_session
    from analysis.simulate.geometry import HELMET_PATH

    (tmp_path / "helmet.json").write_text(HELMET_PATH.read_text())
    manifest = {"version": 1, "fps": 50.0, "cameras": {}, "helmet": "helmet.json"}
    (tmp_path / "session.json").write_text(json.dumps(manifest))
    with pytest.raises(ManifestError, match="names no camera .* integer 'n_frames'"):
        load_session(tmp_path)
    manifest["n_frames"] = 120
    (tmp_path / "session.json").write_text(json.dumps(manifest))
    session = load_session(tmp_path)
    assert session.views == () and session.extra["n_frames"] == 120
    from analysis.session.stereo import StereoMedia

    media = StereoMedia(session)                   # what the window opens: no camera to read
    assert media.views == () and media.n_frames == 120 and media.frame_range() == (0, 120)


def test_a_one_frame_c3d_file_imports_as_one_frame(shared_data, tmp_path):
    src = shared_data / C3D / "BTKData_others_MyCube.c3d"
    data = read_marker_file(src)
    mapping = {"P1": "CC1", "P2": "CC2", "P3": "CC3", "P4": "PBLeiden01_1"}
    session, imported = import_trajectories(tmp_path / "cube", src, mapping)
    assert imported.n_frames == 1
    with open_store(session) as store:
        head = store.get_arrays("trajectories")[0]["head"]
    want = data.points[0, [data.names.index(n) for n in mapping.values()]]
    np.testing.assert_allclose(head[0], want, atol=1e-9)
