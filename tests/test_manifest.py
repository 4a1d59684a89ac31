"""session.json: reading, validation, clear errors."""

from __future__ import annotations

import json

import pytest

from analysis.errors import ManifestError
from analysis.session.labels import load_labels
from analysis.session.manifest import load_session, write_session


def test_minimal_session_loads(minimal_session):
    s = load_session(minimal_session)
    assert s.fps == 50.0
    assert s.views == ("left", "right")
    assert s.start_frames == {"left": 0, "right": 2}
    assert s.helmet_array().shape == (15, 3)
    assert s.prompts == ("papa", "tite")
    assert s.markers[:4] == ("P1", "P2", "P3", "P4")


def test_write_then_read_is_identity(minimal_session):
    s = load_session(minimal_session)
    write_session(s)
    assert load_session(minimal_session).to_dict() == s.to_dict()


def _edit(folder, **changes):
    path = folder / "session.json"
    data = json.loads(path.read_text())
    for key, value in changes.items():
        if value is None:
            data.pop(key)
        else:
            data[key] = value
    path.write_text(json.dumps(data))


@pytest.mark.parametrize("changes, message", [
    ({"fsp": 50}, "unknown key 'fsp'"),
    ({"fps": "fifty"}, "'fps' must be a number"),
    ({"fps": -3}, "'fps' must be between"),
    ({"version": 7}, "newer than this program"),
    ({"cameras": {"left": {"video": "nope.mp4"}}}, "video of camera 'left' not found: nope.mp4"),
    ({"cameras": {"left": {"video": "left.avi", "start_frame": 1.5}}}, "start_frame' must be an integer"),
    ({"helmet": None}, "required key 'helmet' is missing"),
    ({"cameras": {"left": {"video": "v" * 5000}}},
     "key 'cameras.left.video' is not a usable file name (File name too long)"),
    ({"audio": "a" * 300 + "/" + "b" * 300}, "key 'audio' is not a usable file name"),
    ({"helmet": "h" * 5000}, "key 'helmet' is not a usable file name"),
    ({"prompts": "papa"}, "'prompts' must be a list"),
    ({"interlaced": "yes"}, "'interlaced' must be true or false"),
    ({"field_order": "upper"}, "'field_order' must be 'top' or 'bottom'"),
])
def test_bad_manifest_names_file_and_problem(minimal_session, changes, message):
    _edit(minimal_session, **changes)
    with pytest.raises(ManifestError) as err:
        load_session(minimal_session)
    assert message in str(err.value)
    assert "session.json" in str(err.value)


def test_bad_json_gives_line(minimal_session):
    (minimal_session / "session.json").write_text('{\n "version": 1,\n "fps": 50,,\n}')
    with pytest.raises(ManifestError, match=r"session.json:3: not valid JSON"):
        load_session(minimal_session)


def test_helmet_missing_point(minimal_session):
    helmet = json.loads((minimal_session / "helmet.json").read_text())
    del helmet["points"]["R7"]
    (minimal_session / "helmet.json").write_text(json.dumps(helmet))
    with pytest.raises(ManifestError, match="helmet.json: reference point R7 is missing"):
        load_session(minimal_session)


def test_labels_file_and_project_precedence(minimal_session):
    from analysis.session.store import open_store
    (minimal_session / "labels.json").write_text(json.dumps(
        {"frame": 2, "left": {"R1": [10, 20], "P1": [30.5, 40]}, "right": {"R1": [1, 2]}}))
    s = load_session(minimal_session)
    labels = load_labels(s)
    assert labels.frame == {"left": 2, "right": 2}
    assert labels.array("left", ["P1", "P4"])[0].tolist() == [30.5, 40]
    with open_store(s) as store:
        store.put_labels("right", 3, {"R1": (5.0, 6.0)})
        labels = load_labels(s, store)
    assert labels.points["right"] == {"R1": (5.0, 6.0)} and labels.frame["right"] == 3
    assert labels.points["left"]["R1"] == (10.0, 20.0)


def test_bad_labels_file(minimal_session):
    (minimal_session / "labels.json").write_text(json.dumps({"frame": 0, "left": {"Q9": [1, 2]}}))
    with pytest.raises(ManifestError, match="'left.Q9' is not a marker"):
        load_labels(load_session(minimal_session))


def test_interlaced_field_order_is_kept(minimal_session):
    _edit(minimal_session, interlaced=True, field_order="bottom")
    s = load_session(minimal_session)
    assert s.interlaced and s.extra["field_order"] == "bottom"
    assert s.to_dict()["field_order"] == "bottom"
