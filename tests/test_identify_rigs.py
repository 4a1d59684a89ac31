"""Identification without labels on a rig far from the nominal one, and in a frame where a
glint and a hidden chin keep the usual number of mouth dots (issue 14)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from _media_helpers import StillStereoMedia

from analysis.capture.detect import DetectionSettings
from analysis.markers import FACE_MARKERS

FAR_RIG = dict(camera_distance_mm=1600.0, focal_px=1300.0, camera_angle_deg=110.0,
               camera_offset_deg=3.0)
"""Issue 14's far rig: 1.6 m, f 1300 px, cameras 110 degrees apart (58 and 52 off the
midline)."""


@pytest.fixture(scope="module")
def far_rig(tmp_path_factory):
    from analysis.simulate import simulate_session
    from analysis.simulate.scenes import scene_options

    options = scene_options(305, labels=False, **FAR_RIG)
    return simulate_session(tmp_path_factory.mktemp("far") / "s", corpus="papa", seed=305,
                            options=options)


def test_far_rig_dots_are_found_with_settings_from_the_helmets_scale(far_rig):
    """The default least dot area (12 px) drops the face's 3 px dots there: settings are
    proposed from the helmet's scale, and every marker named is where the truth has it."""
    from analysis.capture.identify import identify_session_settings
    from analysis.session.manifest import load_session
    from analysis.simulate import read_truth

    truth = read_truth(far_rig)
    found = identify_session_settings(load_session(far_rig))
    assert found.proposal is not None
    assert found.settings.min_area <= 4 < DetectionSettings().min_area
    for view, points in found.labels.points.items():
        frame = found.labels.frame[view]
        assert sum(m in FACE_MARKERS for m in points) == 4, view   # one corner is hidden
        for name, p in points.items():
            want = truth.image[view][frame, truth.index(name)]
            assert np.linalg.norm(np.array(p) - want) < 1.0, (view, name)


def test_far_rig_is_tracked_without_swaps_and_keeps_the_settings(far_rig, tmp_path):
    import shutil

    from analysis.capture.evaluation import score_tracks
    from analysis.capture.session_tracking import load_tracking_settings, track_session
    from analysis.session.manifest import load_session
    from analysis.session.store import open_store
    from analysis.simulate import read_truth

    folder = tmp_path / "s"
    shutil.copytree(far_rig, folder, ignore=shutil.ignore_patterns("project.sqlite*"))
    session = load_session(folder)
    truth = read_truth(folder)
    with open_store(session) as store:
        track_session(session, store, opencv_threads=1)
        assert load_tracking_settings(store).detection.min_area <= 4   # for the re-track
        for view in session.views:
            uv, flags, meta = store.get_tracks(view)
            face = [j for j, m in enumerate(meta["markers"]) if m in FACE_MARKERS]
            s = score_tracks(uv[:, face], flags[:, face], truth.image[view], truth.markers,
                             [meta["markers"][j] for j in face])
            assert s["swaps"] == 0, (view, s)
            assert s["tracked_share"] >= 0.98, (view, s)


MOUTH = np.array([[0, -31, 96], [26, -40, 82], [0, -48, 95], [0, -74, 86], [-26, -40, 82]],
                 dtype=float)
"""P1, P2, P2b order of the layout: P1, P2 (the speaker's left), P3, P4, P2b, mm."""


def _view(rng, helmet, az, *, dist=1000.0, f=1800.0, size=(720, 576)):
    """The helmet's and the mouth's dots one camera sees (the far mouth corner hidden), and
    the mouth's projections (P1, P2 or P2b, P3, P4)."""
    from analysis.capture.cameras import Camera
    from analysis.simulate.cameras import look_at

    a = np.radians(az)
    centre = dist * np.array([np.sin(a), 0.05, np.cos(a)])
    R = look_at(centre, np.array([0.0, 0.0, 30.0]))
    K = np.array([[f, 0, size[0] / 2], [0, f, size[1] / 2], [0, 0, 1]])
    cam = Camera(name="x", K=K, R=R, t=-R @ centre, size=size)
    seen = (helmet * [1, 0, 1]) @ (centre / dist) > -30
    keep = [0, 1, 2, 3] if az > 0 else [0, 4, 2, 3]        # P1, the near corner, P3, P4
    mouth = cam.project(MOUTH[keep])
    return cam.project(helmet[seen]) + rng.normal(0, 0.05, (int(seen.sum()), 2)), mouth


def test_a_glint_with_the_chin_hidden_does_not_name_the_glint(monkeypatch):
    """Tuning scene 107 without labels: in the right view's first frame a glint between the
    lips and a hidden chin made the usual number of mouth dots, and the layout named the
    glint P3 (and P3 the chin). The views do not agree on that mouth (the right view's
    "P4" is the left view's P3), so the next frame with the usual count, where they agree,
    is identified instead."""
    import analysis.capture.detect as detect
    import analysis.session.stereo as stereo
    from analysis.capture.identify import identify_session
    from analysis.simulate.geometry import default_helmet

    rng = np.random.default_rng(107)
    helmet = default_helmet() + rng.normal(0, 3.0, (15, 3))
    views = {v: _view(rng, helmet, az) for v, az in (("left", 45.0), ("right", -45.0))}
    glint = views["right"][1][[0, 2]].mean(axis=0) + [1.5, 0.0]   # between P1 and P3

    def detected(gray, settings=None, view=None):
        on_helmet, mouth = views[gray.view]
        if gray.view == "right" and gray.frame == 0:
            mouth = np.vstack([mouth[:3], glint])               # chin hidden, a glint
        return SimpleNamespace(centroids=np.vstack([on_helmet, mouth]))

    monkeypatch.setattr(stereo, "StereoMedia", StillStereoMedia)
    monkeypatch.setattr(detect, "detect_dots", detected)
    session = SimpleNamespace(helmet_array=lambda: helmet, folder=Path("s"),
                              markers=("P1", "P2", "P3", "P4", "P2b",
                                       *(f"R{i}" for i in range(1, 16))))
    labels, _ = identify_session(session)
    assert labels.frame == {"left": 10, "right": 10}
    names = {"left": ("P1", "P2", "P3", "P4"), "right": ("P1", "P2b", "P3", "P4")}
    for view in ("left", "right"):
        got = {n: p for n, p in labels.points[view].items() if n in FACE_MARKERS}
        assert set(got) == set(names[view]), view
        for name, want in zip(names[view], views[view][1]):
            assert np.linalg.norm(np.array(got[name]) - want) < 0.5, (view, name)


def test_views_disagree_on_a_misnamed_mouth():
    from analysis.capture.identify import mouth_disagreement
    from analysis.session.labels import Labels
    from analysis.simulate.geometry import default_helmet

    from analysis.capture.helmet_id import identify_reference_points, nominal_cameras

    rng = np.random.default_rng(3)
    helmet = default_helmet()
    cams, pts = {}, {}
    for view, az in (("left", 40.0), ("right", -50.0)):
        on_helmet, mouth = _view(rng, helmet, az)
        found = identify_reference_points(np.vstack([on_helmet, mouth]), helmet,
                                          camera=nominal_cameras()[view])
        cams[view] = found.camera
        pts[view] = dict(zip(("P1", "P2" if az > 0 else "P2b", "P3", "P4"),
                             map(tuple, mouth)))
    right = Labels(frame={"left": 0, "right": 0}, points=pts)
    assert mouth_disagreement(right, cams) < 1.0
    swapped = dict(pts["right"], P3=pts["right"]["P4"], P4=pts["right"]["P3"])
    assert mouth_disagreement(Labels(points={"left": pts["left"], "right": swapped}),
                              cams) == np.inf                  # the chin above the lower lip
    moved = dict(pts["right"], P3=tuple(np.array(pts["right"]["P3"]) + [0.0, -6.0]))
    assert mouth_disagreement(Labels(points={"left": pts["left"], "right": moved}),
                              cams) > 3.0


def test_identify_command_shows_the_names_and_settings_and_saves_only_when_asked(
        far_rig, tmp_path, capsys):
    import shutil

    from analysis.cli import main
    from analysis.session.manifest import load_session
    from analysis.session.store import open_store

    folder = tmp_path / "s"
    shutil.copytree(far_rig, folder, ignore=shutil.ignore_patterns("project.sqlite*"))
    assert main(["identify", str(folder)]) == 0
    out = capsys.readouterr().out
    assert "left (left.mp4), frame" in out and "mouth dots P1, P2, P3, P4" in out
    assert "min area (px): 12 -> " in out and "docs/identification.md" in out
    assert not (folder / "project.sqlite").exists()              # only looking
    assert main(["identify", str(folder), "--save"]) == 0
    session = load_session(folder)
    with open_store(session, readonly=True) as store:
        frame, placed = store.labels("left")
        assert {"P1", "P2", "P3", "P4"} <= set(placed)
        from analysis.capture.session_tracking import load_tracking_settings
        assert load_tracking_settings(store).detection.min_area <= 4


def _moved_helmet(folder: Path, *, mirror: bool) -> np.ndarray:
    """Rewrite `folder`'s helmet.json rigidly moved (another origin and orientation) and,
    with `mirror`, its axes in another order and handedness (z, -x, y); the motion."""
    import json

    path = folder / "helmet.json"
    data = json.loads(path.read_text(encoding="utf-8"))
    q, _ = np.linalg.qr(np.random.default_rng(14).normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    if mirror:
        q = (np.eye(3)[[2, 0, 1]] * [[1], [-1], [1]]) @ q
    t = np.array([180.0, -240.0, 95.0])
    data["points"] = {n: [float(v) for v in q @ np.asarray(p) + t]
                      for n, p in data["points"].items()}
    data.pop("frame", None)
    path.write_text(json.dumps(data), encoding="utf-8")
    return q


@pytest.mark.parametrize("mirror", [False, True])
def test_a_helmet_json_in_another_frame_identifies_the_same_markers(far_rig, tmp_path, mirror):
    """The head frame comes from the helmet's own layout: the same session with its
    helmet.json measured from another corner (and, mirrored, in another axis order)
    names the same markers on the same dots, and each where the truth has it."""
    import shutil

    from analysis.capture.identify import identify_session
    from analysis.session.manifest import load_session
    from analysis.simulate import read_truth

    moved = tmp_path / "moved"
    shutil.copytree(far_rig, moved, ignore=shutil.ignore_patterns("project.sqlite*"))
    _moved_helmet(moved, mirror=mirror)
    want, _ = identify_session(load_session(far_rig))
    got, _ = identify_session(load_session(moved))
    truth = read_truth(far_rig)
    assert got.frame == want.frame
    for view, points in want.points.items():
        assert set(got.points[view]) == set(points), view
        assert sum(m in FACE_MARKERS for m in points) == 4, view
        for name, p in points.items():
            assert np.allclose(got.points[view][name], p, atol=1e-6), (view, name)
            want_uv = truth.image[view][want.frame[view], truth.index(name)]
            assert np.linalg.norm(np.array(p) - want_uv) < 1.0, (view, name)


def test_identification_is_the_same_when_given_the_settings_it_proposed(far_rig):
    """`track` keeps the settings identification proposed, so the next run (a re-track,
    `visemes identify` after `track`) is given them: it must name the same markers on the
    same dots in the same frame (rig 309 was identified in frame 21, then in frame 56 with
    the proposal; rig 311's right view then took a bar's edge for R7). Run twice, too."""
    from analysis.capture.identify import identify_session_settings
    from analysis.session.manifest import load_session

    session = load_session(far_rig)
    first = identify_session_settings(session)
    assert first.proposal is not None
    again = identify_session_settings(session, settings=first.settings)
    twice = identify_session_settings(session)
    assert again.settings == first.settings == twice.settings
    for other in (again, twice):
        assert other.labels.frame == first.labels.frame
        assert other.labels.points == first.labels.points


def test_views_that_never_agree_on_the_mouth_stop_with_what_to_click(monkeypatch):
    """Rig 325 (cameras 130 degrees apart) named three wrong dots with no message. When the
    views agree on the mouth in no frame tried, identification is unsure: it stops, and
    the message names the frame, the view to label and how, instead of naming anything."""
    import analysis.capture.detect as detect
    import analysis.session.stereo as stereo
    from analysis.capture.identify import identify_session
    from analysis.errors import WorkbenchError
    from analysis.simulate.geometry import default_helmet

    rng = np.random.default_rng(325)
    helmet = default_helmet() + rng.normal(0, 3.0, (15, 3))
    views = {v: _view(rng, helmet, az) for v, az in (("left", 45.0), ("right", -45.0))}
    # the right view's lower lip 16 px (9 mm) off where the left view's puts it, in every frame
    right_mouth = views["right"][1] + np.array([[0, 0], [0, 0], [0, 16.0], [0, 0]])

    def detected(gray, settings=None, view=None):
        on_helmet, mouth = views[gray.view]
        if gray.view == "right":
            mouth = right_mouth
        return SimpleNamespace(centroids=np.vstack([on_helmet, mouth]))

    monkeypatch.setattr(stereo, "StereoMedia", StillStereoMedia)
    monkeypatch.setattr(detect, "detect_dots", detected)
    session = SimpleNamespace(helmet_array=lambda: helmet, folder=Path("s"),
                              markers=("P1", "P2", "P3", "P4", "P2b",
                                       *(f"R{i}" for i in range(1, 16))))
    with pytest.raises(WorkbenchError) as err:
        identify_session(session)
    text = str(err.value)
    assert "do not agree on the mouth" in text
    assert "frame 0" in text and "Label by clicking" in text and "labels.json" in text
    # the same views agreeing are identified
    right_mouth = views["right"][1]
    labels, _ = identify_session(session)
    assert {"P1", "P3", "P4"} <= set(labels.points["right"])
