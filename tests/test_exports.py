"""The export registry (analysis/exports.py): every file whose result exists is written, the
others are named with the reason; `visemes export` exits 2 only when nothing could be."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from analysis import exports
from analysis.cli import main
from analysis.errors import WorkbenchError
from analysis.exports import EXPORTS, Export, export_results, register
from analysis.session.manifest import load_session
from analysis.session.store import open_store

MARKERS = ["P1", "P2", "R1"]


def _put_tracks(folder, views=("left", "right")):
    session = load_session(folder)
    uv = np.array([[[10.0 + k, 20.0], [30.0, 40.0 + k], [np.nan, np.nan]] for k in range(5)])
    flags = np.zeros((5, 3), np.uint8)
    flags[:, 2] = 1
    with open_store(session) as store:
        for view in views:
            store.put_tracks(view, uv, flags, {"markers": MARKERS})
    return uv


def test_the_registry_names_every_public_file_once():
    files = [f for e in EXPORTS for f in e.files]
    assert files[:5] == ["calibration.json", "markers2d.csv", "trajectories.csv",
                         "segmentation.TextGrid", "targets.csv"]
    assert len(set(files)) == len(files)
    for e in EXPORTS:
        assert set(e.needs) <= set(exports.NEEDS), e.name
    n = len(EXPORTS)
    with pytest.raises(ValueError, match="clashes"):
        register(Export("again", ("targets.csv",), "x:y"))
    assert len(EXPORTS) == n


def test_after_tracking_alone_markers2d_is_written_and_the_rest_skipped(minimal_session, tmp_path,
                                                                        capsys):
    uv = _put_tracks(minimal_session)
    out = tmp_path / "out"
    assert main(["export", str(minimal_session), str(out)]) == 0
    captured = capsys.readouterr()
    assert captured.out.split() == [str(out / "markers2d.csv")]
    assert sorted(p.name for p in out.iterdir()) == ["markers2d.csv"]
    reasons = dict(reversed(line.removeprefix("skipped ").split(": ", 1))
                   for line in captured.err.splitlines())
    assert reasons["the cameras are not calibrated (run `visemes calibrate`)"].startswith(
        "calibration.json, trajectories.csv, targets.csv")
    assert reasons["no segmentation (run `visemes segment`)"] == "segmentation.TextGrid"
    assert len(reasons) == 2
    with open(out / "markers2d.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2 * 5 * 2                        # two views, 5 frames, 2 found markers
    first = rows[0]
    assert (first["frame"], first["view"], first["marker"]) == ("0", "left", "P1")
    assert float(first["u"]) == uv[0, 0, 0] and float(first["time_s"]) == 0.0


def test_after_segmentation_alone_the_textgrid_is_written(minimal_session, tmp_path, capsys):
    from analysis.speech.segmentation import Segmentation, save_segmentation
    session = load_session(minimal_session)
    seg = Segmentation([[0.0, 0.04, "papa"]], [[0.0, 0.02, "p"], [0.02, 0.04, "a"]],
                       duration=0.1)
    with open_store(session) as store:
        save_segmentation(store, seg)
        report = export_results(session, store, tmp_path / "out")
    assert [p.name for p in report.written] == ["segmentation.TextGrid"]
    assert [e.name for e, _ in report.skipped][:4] == ["calibration", "markers2d",
                                                      "trajectories", "targets"]
    text = (tmp_path / "out" / "segmentation.TextGrid").read_text(encoding="utf-8")
    assert 'name = "words"' in text and 'name = "phones"' in text and '"papa"' in text


def test_nothing_to_export_exits_2_and_writes_nothing(minimal_session, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["export", str(minimal_session), str(out)]) == 2
    err = capsys.readouterr().err
    assert "nothing to export: calibration.json, markers2d.csv, trajectories.csv, " \
           "targets.csv" in err
    assert ": no tracks (run `visemes track`); segmentation.TextGrid: no " \
           "segmentation (run `visemes segment`)" in err
    assert not out.exists()
    session = load_session(minimal_session)
    with open_store(session) as store, pytest.raises(WorkbenchError, match="nothing to export"):
        exports.export_session(session, store, out)


def test_imported_trajectories_export_without_a_calibration(minimal_session, tmp_path):
    session = load_session(minimal_session)
    head = np.arange(2 * 3 * 3, dtype=float).reshape(2, 3, 3)
    head[1, 2] = np.nan
    with open_store(session) as store:
        store.put_arrays("trajectories", {"head": head, "residual_mm": np.full((2, 3), np.nan)},
                         {"markers": MARKERS, "fps": 50.0})
        report = export_results(session, store, tmp_path)
    assert [p.name for p in report.written] == ["trajectories.csv"]
    assert dict((e.name, r) for e, r in report.skipped)["calibration"].startswith("no tracks")
    with open(tmp_path / "trajectories.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 5 and rows[-1]["marker"] == "P2" and float(rows[-1]["z"]) == 14.0
    assert rows[0]["residual_mm"] == "" and rows[1]["time_s"] == "0.000000"


def test_a_registered_export_is_written_by_the_same_call(minimal_session, tmp_path):
    """Adding an export is one registration: its writer runs when its needs exist."""
    _put_tracks(minimal_session, views=("left",))
    calls = []

    def write_count(session, store, out_dir):
        calls.append(session.views)
        path = out_dir / "count.txt"
        path.write_text(str(len(store.get_tracks("left")[0])))
        return [path]

    extra = Export("count", ("count.txt",), write_count, needs=("tracks",))
    later = Export("later", ("later.txt",), write_count, needs=("visemes",))
    session = load_session(minimal_session)
    with open_store(session) as store:
        report = export_results(session, store, tmp_path, exports=[*EXPORTS, extra, later])
    assert [p.name for p in report.written] == ["markers2d.csv", "count.txt"]
    assert report.skipped[-1] == (later, "no viseme database yet")
    assert (tmp_path / "count.txt").read_text() == "5" and len(calls) == 1


def test_the_pipeline_ends_with_the_same_exports(minimal_session, tmp_path, capsys):
    _put_tracks(minimal_session)
    out = tmp_path / "out"
    assert main(["pipeline", str(minimal_session), "--steps", ",", "--export", str(out)]) == 0
    captured = capsys.readouterr()
    assert captured.out.split() == [str(out / "markers2d.csv")]
    assert "skipped calibration.json, trajectories.csv, targets.csv" in captured.err
