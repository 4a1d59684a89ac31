"""Animation exports (trajectories CSV, C3D, Rhubarb cues) and `visemes synthesize` on good
and bad input: a database failing its schema, text eSpeak cannot speak, an empty TextGrid."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from analysis.animation.export_cues import SHAPES, mouth_cues, read_cues_tsv
from analysis.animation.export_formats import format_for, write_animation
from analysis.animation.export_trajectories import read_c3d
from analysis.animation.synthesis import synthesize
from analysis.animation.timeline import from_segmentation
from analysis.animation.visemedb import from_realisations, load_database, to_dict
from analysis.cli import main
from analysis.errors import WorkbenchError
from analysis.speech.segmentation import Segmentation
from analysis.visemes.database import write_database

SHARED_C3D = Path(__file__).resolve().parents[2] / "shared" / "data" / "c3d"


@pytest.fixture(scope="module")
def truth():
    from analysis.simulate import plan_session

    return plan_session(corpus=["papa", "fufo", "lulo", "tata", "pupo", "sassa"], seed=5).truth()


@pytest.fixture(scope="module")
def db_path(truth, tmp_path_factory):
    rest = np.array([truth["face_rest"][m] for m in ("P1", "P2", "P3", "P4")])
    db = from_realisations(truth["realisations"], rest=rest, tmj_centre=truth["tmj"]["centre_rest"])
    path = tmp_path_factory.mktemp("db") / "visemes.json"
    write_database(path, to_dict(db))
    return path


@pytest.fixture(scope="module")
def animation(truth, db_path):
    return synthesize(from_segmentation(truth["segmentation"]), load_database(db_path), fps=50.0)


def test_database_round_trip(db_path, truth):
    db = load_database(db_path)
    assert {"p1", "p2", "f2", "a", "ɐ", "ʊ"} <= set(db.visemes)
    assert np.allclose(db.tmj_centre, truth["tmj"]["centre_rest"])
    p1 = db.visemes["p1"]
    members = [r for r in truth["realisations"] if r["viseme"] == "p1"]
    assert p1.members == len(members)
    assert np.allclose(p1.target, np.mean([r["target"] for r in members], axis=0))


def test_trajectories_csv_has_the_session_columns(animation, tmp_path):
    path = write_animation(animation, tmp_path / "t.csv")
    rows = list(csv.DictReader(path.open(encoding="utf-8")))
    assert list(rows[0]) == ["frame", "time_s", "marker", "x", "y", "z", "residual_mm",
                            "quality"]
    assert len(rows) == 4 * animation.n_frames
    assert {r["residual_mm"] for r in rows} == {""}
    k = animation.n_frames // 2
    got = [r for r in rows if int(r["frame"]) == k]
    assert [r["marker"] for r in got] == ["P1", "P2", "P3", "P4"]
    assert np.allclose([[float(r[a]) for a in "xyz"] for r in got], animation.positions[k], atol=1e-4)
    assert float(got[0]["time_s"]) == pytest.approx(k / 50.0)


def test_c3d_reads_back_the_same(animation, tmp_path):
    path = write_animation(animation, tmp_path / "t.c3d")
    back = read_c3d(path)
    assert back.labels == ["P1", "P2", "P3", "P4"]
    assert back.rate == 50.0 and back.units == "mm" and back.first_frame == 1
    assert back.positions.shape == animation.positions.shape
    assert np.allclose(back.positions, animation.positions, atol=1e-4)   # float32 in the file


@pytest.mark.skipif(not SHARED_C3D.is_dir(), reason="../shared/data/c3d is absent")
@pytest.mark.filterwarnings("ignore:No analog data")
def test_c3d_opens_like_the_reference_files(animation, tmp_path):
    import c3d

    path = write_animation(animation, tmp_path / "t.c3d")
    refs = sorted(SHARED_C3D.glob("*.c3d"))
    assert refs
    for f in refs + [path]:
        back = read_c3d(f)
        assert back.rate > 0 and back.units == "mm" and back.positions.shape[1] == len(back.labels)
        with open(f, "rb") as fh:
            reader = c3d.Reader(fh)
            assert reader.get("POINT:RATE") is not None and reader.get("POINT:LABELS") is not None
    with open(path, "rb") as fh:
        assert c3d.Reader(fh).point_scale < 0       # float storage (the references hold both)


def test_rhubarb_cues(animation, tmp_path):
    cues = mouth_cues(animation)
    assert cues[0].start == 0.0 and cues[-1].end == pytest.approx(np.floor(animation.duration * 100) / 100)
    assert all(a.end == b.start and a.value != b.value for a, b in zip(cues, cues[1:]))
    assert {c.value for c in cues} <= set(SHAPES)
    values = {c.value for c in cues}
    assert {"A", "G", "H", "X"} <= values           # papa/pupo, fufo, lulo, pauses
    assert values & {"C", "D"} and "F" in values    # open [a], rounded [u]
    tsv = write_animation(animation, tmp_path / "c.tsv")
    lines = tsv.read_text(encoding="utf-8").splitlines()
    assert lines[0] == "0.00\tX" and lines[-1] == f"{cues[-1].end:.2f}\tX"
    assert read_cues_tsv(tsv) == cues
    data = json.loads(write_animation(animation, tmp_path / "c.json").read_text(encoding="utf-8"))
    assert data["metadata"]["duration"] == cues[-1].end
    assert [(c["start"], c["end"], c["value"]) for c in data["mouthCues"]] == \
        [(c.start, c.end, c.value) for c in cues]


def test_unknown_suffix_is_refused():
    with pytest.raises(WorkbenchError, match=r"\.csv"):
        format_for("out.xyz")


# ---- the command ---------------------------------------------------------------------------

def test_synthesize_text_writes_the_export_and_the_speech(db_path, tmp_path, capsys):
    out = tmp_path / "hello.tsv"
    assert main(["synthesize", str(db_path), "--text", "papa pipa", "-o", str(out),
                 "--wav", str(tmp_path / "hello.wav")]) == 0
    assert out.is_file() and (tmp_path / "hello.wav").is_file()
    assert "wrote" in capsys.readouterr().out
    import soundfile as sf

    info = sf.info(str(tmp_path / "hello.wav"))
    assert info.duration > 0.3


def test_synthesize_textgrid_and_session_like_input(truth, db_path, tmp_path, capsys):
    from analysis.speech.textgrid import write_textgrid

    tg = tmp_path / "s.TextGrid"
    write_textgrid(tg, Segmentation.from_dict(truth["segmentation"]))
    out = tmp_path / "s.c3d"
    assert main(["synthesize", str(db_path), "--textgrid", str(tg), "-o", str(out), "--fps", "100"]) == 0
    back = read_c3d(out)
    assert back.rate == 100.0
    assert len(back.positions) == int(np.ceil(Segmentation.from_dict(truth["segmentation"]).duration * 100))


def _refused(argv, capsys, *, match):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert match in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err


def test_bad_database_is_refused_and_nothing_written(db_path, tmp_path, capsys):
    data = json.loads(db_path.read_text(encoding="utf-8"))
    data["visemes"][0]["target"] = [1.0, 2.0]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data), encoding="utf-8")
    out = tmp_path / "o.csv"
    _refused(["synthesize", str(bad), "--text", "papa", "-o", str(out)], capsys, match="target")
    assert not out.exists()
    bad.write_text("{not json", encoding="utf-8")
    _refused(["synthesize", str(bad), "--text", "papa", "-o", str(out)], capsys, match="JSON")
    assert not out.exists()


def test_text_espeak_cannot_speak_is_refused(db_path, tmp_path, capsys):
    out = tmp_path / "o.json"
    for text in ("papa ☃", "日本", "\x07"):
        _refused(["synthesize", str(db_path), "--text", text, "-o", str(out)], capsys,
                 match="eSpeak" if text != "\x07" else "speak")
        assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_empty_textgrid_is_refused(db_path, tmp_path, capsys):
    from analysis.speech.textgrid import write_textgrid

    tg = tmp_path / "empty.TextGrid"
    write_textgrid(tg, Segmentation([[0.0, 1.0, "papa"]], [], duration=1.0))
    out = tmp_path / "o.csv"
    _refused(["synthesize", str(db_path), "--textgrid", str(tg), "-o", str(out)], capsys,
             match="no phones")
    assert not out.exists()
    _refused(["synthesize", str(db_path), "--text", "papa", "-o", str(tmp_path / "o.xyz")], capsys,
             match="suffix")
    _refused(["synthesize", str(db_path), "--text", "papa", "-o", str(tmp_path / "no" / "o.csv")],
             capsys, match="does not exist")


def test_cohen_massaro_parameters_saved_and_reused(db_path, tmp_path, capsys):
    from analysis.animation.coarticulation import CohenMassaro

    params = tmp_path / "cm.json"
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    assert main(["synthesize", str(db_path), "--text", "papa", "-o", str(a), "--model",
                 "cohen-massaro", "--cm-save", str(params)]) == 0
    model = CohenMassaro.load(params)
    assert "p" in model.keys and model.targets.shape == (len(model.keys), 12)
    assert main(["synthesize", str(db_path), "--text", "papa", "-o", str(b), "--model",
                 "cohen-massaro", "--cm-params", str(params)]) == 0
    ra = [[float(x) for x in r.split(",")[3:6]] for r in a.read_text().splitlines()[1:]]
    rb = [[float(x) for x in r.split(",")[3:6]] for r in b.read_text().splitlines()[1:]]
    n = min(len(ra), len(rb))       # eSpeak's timing may move by a sample between two calls
    assert abs(len(ra) - len(rb)) <= 4 and np.allclose(ra[:n], rb[:n], atol=0.05)
    params.write_text("{}", encoding="utf-8")
    _refused(["synthesize", str(db_path), "--text", "papa", "-o", str(tmp_path / "c.csv"),
              "--model", "cohen-massaro", "--cm-params", str(params)], capsys,
             match="Cohen-Massaro")


def test_synthesize_a_sessions_segmentation(minimal_session, db_path, tmp_path, capsys):
    from analysis.session.manifest import load_session
    from analysis.session.store import open_store

    out = tmp_path / "cues.json"
    _refused(["synthesize", str(db_path), "--session", str(minimal_session), "-o", str(out)],
             capsys, match="no segmentation")
    seg = {"words": [[0.0, 0.1, ""], [0.1, 0.5, "papa"], [0.5, 0.6, ""]],
           "phones": [[0.0, 0.1, ""], [0.1, 0.2, "p"], [0.2, 0.3, "a"], [0.3, 0.4, "p"],
                      [0.4, 0.5, "ɐ"], [0.5, 0.6, ""]]}
    with open_store(load_session(minimal_session)) as store:
        store.put_segmentation(seg)
    assert main(["synthesize", str(db_path), "--session", str(minimal_session), "-o", str(out)]) == 0
    data = json.loads(out.read_text(encoding="utf-8"))
    assert Path(data["metadata"]["soundFile"]).name == "audio.wav"
    assert data["metadata"]["duration"] == 0.6
    assert "A" in [c["value"] for c in data["mouthCues"]]


def test_the_shipped_database_animates_typed_text(tmp_path, capsys):
    from analysis.animation.visemedb import DEFAULT_DATABASE

    if not DEFAULT_DATABASE.is_file():
        pytest.skip("resources/default_visemes.json is not shipped yet")
    db = load_database()
    assert {"p1", "p2", "a", "u", "ɐ/e", "u/o"} <= set(db.visemes)   # assignments as visemes
    out = tmp_path / "bomdia.c3d"
    assert main(["synthesize", "--text", "Bom dia, meu amigo.", "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "substituted [b]" in err and "[p]" in err                # [b] by its group's [p]
    back = read_c3d(out)
    assert np.all(np.isfinite(back.positions)) and np.ptp(back.positions[:, 3, 1]) > 2.0
