"""The viseme database: schema validation naming the field, round trip, the paper's tables,
the pipeline step and decisions on a small simulated session (planned, no video)."""

from __future__ import annotations

import copy
import json
import shutil

import numpy as np
import pytest
from sklearn.metrics import adjusted_rand_score

from analysis.errors import WorkbenchError
from analysis.session.manifest import load_session
from analysis.session.store import open_store
from analysis.visemes import decisions
from analysis.visemes.build import (clustering_out_of_date, session_realisations,
                                    sessions_database, visemes_session)
from analysis.visemes.clustering import ClusteringSettings
from analysis.visemes.database import (DatabaseError, format_table, read_database, table_rows,
                                       validate_database, write_database, write_table_csv)
from conftest import write_minimal_session

FAST = ClusteringSettings(runs=8)
WORDS = ["papa", "pupa", "pipe", "pupo", "tata", "tite", "tuto", "tate", "lulo", "lile", "lala",
         "áe", "êe", "êa"]


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    """A session folder whose project holds the planted trajectories, segmentation, targets."""
    from analysis.simulate import plan_session
    from analysis.visemes.targets import targets_session

    folder = write_minimal_session(tmp_path_factory.mktemp("vis") / "s")
    manifest = json.loads((folder / "session.json").read_text(encoding="utf-8"))
    (folder / "session.json").write_text(json.dumps({**manifest, "prompts": WORDS}),
                                         encoding="utf-8")
    plan = plan_session(corpus=WORDS, seed=2)
    truth = plan.truth()
    session = load_session(folder)
    with open_store(session) as store:
        store.put_arrays("trajectories", {"head": plan.head},
                         {"markers": list(truth["markers"]), "fps": truth["fps"]})
        store.put_segmentation(truth["segmentation"])
        targets_session(session, store)
    return folder, truth


@pytest.fixture
def session(planned, tmp_path):
    folder = tmp_path / "s"
    shutil.copytree(planned[0], folder)
    return load_session(folder)


@pytest.fixture(scope="module")
def database(planned, tmp_path_factory):
    folder = tmp_path_factory.mktemp("db") / "s"
    shutil.copytree(planned[0], folder)
    session = load_session(folder)
    with open_store(session) as store:
        return visemes_session(session, store, settings=FAST)


def test_step_recovers_the_planted_visemes(planned, database):
    _, truth = planned
    planted = {f"{r['word_index']}.{i}": r["viseme"] for r in truth["realisations"]
               for i in [sum(1 for q in truth["realisations"][:truth["realisations"].index(r)]
                             if q["word_index"] == r["word_index"])]}
    found = {m: v["name"] for v in database["visemes"] for m in v["members"]}
    for phoneme in {v["phoneme"] for v in database["visemes"]}:
        ids = [m for v in database["visemes"] if v["phoneme"] == phoneme for m in v["members"]]
        assert adjusted_rand_score([planted[i] for i in ids], [found[i] for i in ids]) == 1.0
    names = {v["name"] for v in database["visemes"]}
    assert {"p1", "p2", "t1", "t2", "a", "u"} <= names       # the paper's names and numbers
    assert [a["phone"] for a in database["assignments"]] == ["e"]
    assert database["assignments"][0]["viseme"] == "ɐ"       # as the paper found
    p = next(v for v in database["visemes"] if v["name"] == "p1")
    assert p["timing"]["relative"] < 0                       # closure before the burst
    assert p["group"] == "p b m" and p["target_std"] and len(p["target"]) == 12
    rest = np.array([database["rest"][m] for m in ("P1", "P2", "P3", "P4")])
    np.testing.assert_allclose(rest, [truth["face_rest"][m] for m in ("P1", "P2", "P3", "P4")],
                               atol=0.5)


def test_round_trip_and_tables(database, tmp_path):
    path = write_database(tmp_path / "visemes.json", database)
    assert read_database(path) == database
    text = path.read_text(encoding="utf-8")
    assert text.startswith("{\n") and '"format": "visemes-database"' in text and "ɐ" in text
    rows = table_rows(database)
    assert [r["table"] for r in rows] == sorted(r["table"] for r in rows)
    p2 = next(r for r in rows if r["viseme"] == "p2")
    assert "[pu]" in p2["contexts"] and "[ape]" not in p2["contexts"]
    assert next(r for r in rows if r["viseme"] == "a")["contexts"] == "all"
    assert "Table 2: consonantal visemes" in format_table(database)
    csv_text = write_table_csv(tmp_path / "t.csv", database).read_text(encoding="utf-8")
    assert csv_text.splitlines()[0] == ("table,viseme,phoneme,contexts,members,"
                                        "relative_instant,relative_std")


@pytest.mark.parametrize("change, where", [
    (lambda d: d["visemes"][0].__setitem__("target", [1.0, 2.0]), "$.visemes[0].target"),
    (lambda d: d["visemes"][1].pop("phoneme"), "$.visemes[1]"),
    (lambda d: d["rest"].__setitem__("P3", "up"), "$.rest.P3"),
    (lambda d: d["visemes"][0]["timing"].__setitem__("std", -1), "$.visemes[0].timing.std"),
    (lambda d: d.__setitem__("version", 7), "$.version"),
    (lambda d: d.__setitem__("colour", "red"), "$"),
    (lambda d: d.__setitem__("tmj_centre", {"point": [0, 1], "source": "entered",
                                            "error_mm": None}), "$.tmj_centre.point"),
])
def test_a_bad_field_is_named(database, tmp_path, change, where):
    bad = copy.deepcopy(database)
    change(bad)
    with pytest.raises(DatabaseError) as exc:
        validate_database(bad)
    assert str(exc.value).startswith(where + ":" if where != "$" else "$:")
    with pytest.raises(DatabaseError):
        write_database(tmp_path / "bad.json", bad)
    assert not (tmp_path / "bad.json").exists()              # nothing half-written
    (tmp_path / "bad.json").write_text(json.dumps(bad, ensure_ascii=False), encoding="utf-8")
    with pytest.raises(DatabaseError, match="bad.json: " + where.replace("$", r"\$")
                       .replace("[", r"\[").replace("]", r"\]").replace(".", r"\.")):
        read_database(tmp_path / "bad.json")


def test_not_json_names_the_line(tmp_path):
    (tmp_path / "v.json").write_text('{\n "version": 1,\n oops\n}', encoding="utf-8")
    with pytest.raises(DatabaseError, match=r"v.json:3: not valid JSON"):
        read_database(tmp_path / "v.json")


def test_decisions_apply_undo_and_survive_a_rerun(session):
    from analysis.visemes.targets import targets_session

    with open_store(session) as store:
        with pytest.raises(WorkbenchError, match="no viseme clustering"):
            decisions.move(store, "0.0", "p2")
        visemes_session(session, store, settings=FAST)
        vs = decisions.current_visemes(store)
        p1 = list(vs.visemes["p1"]["members"])
        outlier = p1[0]
        decisions.move(store, outlier, "p2")
        with pytest.raises(WorkbenchError, match="of \\[t\\]"):
            decisions.move(store, p1[1], "t1")
        with pytest.raises(WorkbenchError, match="no viseme 'zz'"):
            decisions.rename(store, "zz", "y")
        decisions.exclude(store, p1[1])
        decisions.merge(store, "t1", "t2")
        decisions.rename(store, "t1", "t")
        vs = decisions.current_visemes(store)
        assert outlier in vs.visemes["p2"]["members"] and p1[1] in vs.excluded
        assert "t2" not in vs.visemes and "t" in vs.visemes and "t1" not in vs.visemes
        decisions.split(store, "t", 2, runs=8)
        vs = decisions.current_visemes(store)
        assert {"t1", "t2"} <= set(vs.visemes)
        split_members = sorted(vs.visemes["t1"]["members"] + vs.visemes["t2"]["members"])
        assert decisions.undo(store)["op"] == "split"
        vs = decisions.current_visemes(store)
        assert sorted(vs.visemes["t"]["members"]) == split_members
        n_edits = len(store.viseme_edits())
        # the targets found again: same identities, the clustering up to date, edits kept
        targets_session(session, store)
        assert clustering_out_of_date(store) is False
        visemes_session(session, store, settings=FAST, recluster=True)
        assert len(store.viseme_edits()) == n_edits
        db = store.get_visemes()
        assert outlier in next(v for v in db["visemes"] if v["name"] == "p2")["members"]
        assert db["excluded"] == [p1[1]] and not db["edits"]["skipped"]
        # targets that changed make the clustering out of date, said and refused
        records = store.get_targets()
        records[0]["target"] = [v + 1.0 for v in records[0]["target"]]
        store.put_targets(records)
        assert clustering_out_of_date(store) is True
        with pytest.raises(WorkbenchError, match="out of date"):
            decisions.current_visemes(store)
        db = visemes_session(session, store, settings=FAST)   # re-clusters, edits applied
        assert clustering_out_of_date(store) is False
        assert db["excluded"] == [p1[1]]


def test_an_edit_that_no_longer_applies_is_reported(session):
    with open_store(session) as store:
        visemes_session(session, store, settings=FAST)
        store.add_viseme_edit({"op": "exclude", "realisation": "99.9"})
        db = visemes_session(session, store, settings=FAST)
        assert db["edits"]["skipped"][0]["edit"]["realisation"] == "99.9"
        assert "in no viseme" in db["edits"]["skipped"][0]["reason"]


def test_several_sessions_pooled(planned, tmp_path):
    folders = []
    for name in ("day1", "day2"):
        shutil.copytree(planned[0], tmp_path / name)
        folders.append(load_session(tmp_path / name))
    with open_store(folders[0]) as store:
        visemes_session(folders[0], store, settings=FAST)
        decisions.exclude(store, "0.0")
        decisions.rename(store, "a", "A")
    db = sessions_database(folders, speaker="sim", settings=FAST)
    assert [s["id"] for s in db["sessions"]] == ["day1", "day2"]
    members = [m for v in db["visemes"] for m in v["members"]]
    assert "day2/0.0" in members and "day1/0.0" not in members and db["excluded"] == ["day1/0.0"]
    one = len(session_realisations(open_store(folders[1], readonly=True)))
    assert len(members) + sum(len(a["members"]) for a in db["assignments"]) == 2 * one - 1
    assert db["edits"]["skipped"][0]["session"] == "day1"
    assert db["speaker"] == "sim"
    validate_database(db)


def test_commands_cluster_decide_database_table(session, tmp_path, capsys):
    from analysis.cli import main

    folder = str(session.folder)
    assert main(["cluster", folder, "--runs", "8"]) == 0
    out = capsys.readouterr().out
    assert "Table 2: consonantal visemes" in out and "⟨p2⟩" in out
    assert main(["decide", folder, "list"]) == 0
    listing = capsys.readouterr().out
    assert listing.startswith("i")
    assert main(["decide", folder, "move", "0.0", "t1"]) == 2
    assert "of [t]" in capsys.readouterr().err
    assert main(["decide", folder, "exclude", "0.0"]) == 0
    capsys.readouterr()
    out_json = tmp_path / "v.json"
    assert main(["database", folder, "-o", str(out_json), "--speaker", "sim",
                 "--csv", str(tmp_path / "v.csv")]) == 0
    capsys.readouterr()
    db = read_database(out_json)
    assert db["excluded"] == ["0.0"] and db["speaker"] == "sim"
    assert main(["decide", folder, "undo"]) == 0
    assert "undone: exclude" in capsys.readouterr().out
    assert main(["table", str(out_json), "--csv", str(tmp_path / "t.csv")]) == 0
    assert "⟨a⟩" in capsys.readouterr().out
    assert (tmp_path / "t.csv").read_text(encoding="utf-8") == \
        (tmp_path / "v.csv").read_text(encoding="utf-8")
    assert main(["cluster", folder, "--k-range", "4-2"]) == 2
    assert "k range" in capsys.readouterr().err
    (tmp_path / "broken.json").write_text('{"format": "visemes-database", "version": 1}',
                                          encoding="utf-8")
    assert main(["table", str(tmp_path / "broken.json")]) == 2
    err = capsys.readouterr().err
    assert "broken.json: $: '" in err and "' is a required property" in err


def test_export_writes_the_database(session, tmp_path):
    from analysis.visemes.build import export_visemes

    with open_store(session) as store:
        assert export_visemes(session, store, tmp_path / "out") == []      # nothing clustered
        visemes_session(session, store, settings=FAST)
        files = export_visemes(session, store, tmp_path / "out")
        assert [f.name for f in files] == ["visemes.json", "visemes_table.csv"]
        assert read_database(files[0])["visemes"] == store.get_visemes()["visemes"]
        # targets.csv names each target's viseme, the database's members
        from analysis.visemes.targets import export_targets

        import csv
        (path,) = export_targets(session, store, tmp_path / "out")
        rows = list(csv.DictReader(path.open(encoding="utf-8")))
        member_of = {m: v["name"] for v in store.get_visemes()["visemes"] for m in v["members"]}
        named = [r["viseme"] for r in rows if r["viseme"]]
        assert len(named) >= 0.9 * len(rows) and set(named) <= set(member_of.values())
        records = store.get_targets()
        records[3]["target_s"] += 0.01
        store.put_targets(records)
        with pytest.raises(WorkbenchError, match="out of date"):
            export_visemes(session, store, tmp_path / "out2")


def test_the_documented_columns_and_fields(database, tmp_path):
    from test_formats import _names

    header = write_table_csv(tmp_path / "t.csv", database).read_text(encoding="utf-8").splitlines()[0]
    assert header.split(",") == _names("visemes_table.csv")
    documented = set(_names("visemes.json"))
    assert set(database) <= documented and "visemes" in documented


def test_clustering_options_of_the_commands():
    import argparse

    from analysis.commands.cluster import add_settings, settings_from

    p = argparse.ArgumentParser()
    add_settings(p)
    s = settings_from(p.parse_args(["--k-range", "2-4", "--runs", "5", "--assign", "e,o",
                                    "--assign-to", "e=ɐ", "--min-separation", "1.5"]))
    assert (s.k_min, s.k_max, s.runs, s.assign) == (2, 4, 5, ("e", "o"))
    assert s.fixed_assignments == {"e": "ɐ"} and s.min_separation_mm == 1.5
    assert settings_from(p.parse_args(["--assign", ""])).assign == ()
    for bad in (["--k-range", "x"], ["--assign-to", "e"], ["--runs", "0"]):
        with pytest.raises(WorkbenchError):
            settings_from(p.parse_args(bad))
