"""The new-session dialog's refusals, the command line's exits and size, offset undo messages."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("pytestqt")

from analysis.session.manifest import load_session  # noqa: E402
from _gui_helpers import make_window  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _dialog(qtbot, session: Path, folder: Path, *, left=None, right=None, audio=None,
            fps: float = 50.0):
    """The new-session dialog filled with `session`'s files unless told otherwise."""
    from capture_app.dialogs.new_session import NewSessionDialog

    dialog = NewSessionDialog()
    qtbot.addWidget(dialog)
    dialog.left.setText(str(left or session / "left.avi"))
    dialog.right.setText(str(right or session / "right.avi"))
    dialog.audio.setText(str(audio or session / "audio.wav"))
    dialog.helmet.setText(str(session / "helmet.json"))
    dialog.folder.setText(str(folder))
    dialog.fps.setValue(fps)
    dialog.prompts.setPlainText("papa")
    return dialog


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def test_new_session_refuses_a_folder_that_holds_a_session(qtbot, minimal_session):
    (minimal_session / "project.sqlite").write_bytes(b"the project of this session")
    before = _files(minimal_session)
    dialog = _dialog(qtbot, minimal_session, minimal_session)
    dialog.show()
    dialog.create()
    assert dialog.created is None and dialog.isVisible()
    assert dialog.error.text() == (f"{minimal_session.resolve()} already holds a session "
                                   "(session.json): open it with File > Open session, or "
                                   "choose another folder")
    assert _files(minimal_session) == before  # session.json byte-identical, nothing added


@pytest.mark.parametrize("case", ["text as left", "audio as right", "video as audio",
                                  "same video twice", "wrong fps", "videos' fps differ"])
def test_new_session_refuses_media_it_cannot_read(qtbot, tmp_path, minimal_session, case):
    notes = tmp_path / "notes.txt"
    notes.write_text("not a video")
    other_rate = tmp_path / "other" / "right.avi"
    if case == "videos' fps differ":
        import cv2
        import numpy as np

        other_rate.parent.mkdir()
        writer = cv2.VideoWriter(str(other_rate), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (64, 48))
        for _ in range(3):
            writer.write(np.full((48, 64, 3), 90, np.uint8))
        writer.release()
    s = minimal_session
    kwargs, named, problem = {
        "text as left": (dict(left=notes), notes, "cannot be used as the left video: not a readable"),
        "audio as right": (dict(right=s / "audio.wav"), s / "audio.wav",
                           "cannot be used as the right video: holds no video stream"),
        "video as audio": (dict(audio=s / "left.avi"), s / "left.avi",
                           "cannot be used as the audio file: it is a video"),
        "same video twice": (dict(right=s / "left.avi"), s / "left.avi",
                             "is chosen as both the left and the right video"),
        "wrong fps": (dict(fps=25.0), s / "left.avi",
                      "the left video runs at 50 fps but the frame rate entered is 25 fps"),
        "videos' fps differ": (dict(right=other_rate), other_rate,
                               "the right video runs at 25 fps but the left video at 50 fps"),
    }[case]
    folder = tmp_path / "new"
    dialog = _dialog(qtbot, s, folder, **kwargs)
    dialog.show()
    dialog.create()
    assert dialog.created is None and dialog.isVisible()
    assert dialog.error.text().startswith(f"{named.resolve()}: {problem}"), dialog.error.text()
    assert not folder.exists()  # nothing written, not even the folder


def test_new_session_accepts_real_media(qtbot, tmp_path, minimal_session):
    folder = tmp_path / "new"
    dialog = _dialog(qtbot, minimal_session, folder)
    dialog.create()
    assert dialog.created == folder.resolve(), dialog.error.text()
    assert load_session(folder).audio == (minimal_session / "audio.wav").resolve()


def _run_app(*args: str, code: str = "", platform: str = "offscreen") -> subprocess.CompletedProcess:
    """``visemes-app ARGS`` in a fresh interpreter (after running `code` there)."""
    script = ("import sys\n" + code +
              "from capture_app.main import main\nsys.exit(main(sys.argv[1:]))\n")
    env = dict(os.environ, QT_QPA_PLATFORM=platform)
    return subprocess.run([sys.executable, "-c", script, *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)


def test_screenshot_of_an_unknown_panel_exits_2_without_crashing(tmp_path, minimal_session):
    out = tmp_path / "shot.png"
    for _ in range(3):  # the crash at exit came 4 runs in 6
        run = _run_app(str(minimal_session), "--screenshot", str(out), "--panel", "nope",
                       "--settings", str(tmp_path / "s.ini"))
        assert run.returncode == 2, run.stderr
        errors = [line for line in run.stderr.splitlines() if "error" in line.lower()]
        from capture_app.panels import PANELS
        names = ", ".join(name for name, *_ in PANELS)
        assert errors == ["visemes-app: error: no panel named 'nope' (panels: views, timeline, "
                          f"{names}, messages)"], run.stderr
        assert not out.exists()


# Reports the window's size once the event loop runs, then closes it (the app then exits).
REPORT_SIZE = """
from PySide6.QtCore import QTimer
from PySide6.QtWidgets import QApplication
app = QApplication([sys.argv[0]])
def report():
    from capture_app.main_window import MainWindow
    window = next(w for w in app.topLevelWidgets() if isinstance(w, MainWindow) and w.isVisible())
    print("SIZE", window.width(), window.height(), flush=True)
    window.close()
QTimer.singleShot(300, report)
"""


def test_the_remembered_window_size_is_kept_unless_size_is_given(tmp_path):
    # a screen larger than the window (the offscreen default, 800x600, clamps restored geometry)
    screen = tmp_path / "screen.json"
    screen.write_text(json.dumps({"screens": [{"name": "big", "x": 0, "y": 0, "width": 1920,
                                               "height": 1200, "logicalDpiX": 96,
                                               "logicalDpiY": 96}]}))
    platform = f"offscreen:configfile={screen}"
    ini = str(tmp_path / "settings.ini")
    for args, size in ((["--size", "1400x820"], "1400 820"),  # closed at this size
                       ([], "1400 820"),                      # reopened as it was left
                       (["--size", "1024x700"], "1024 700")):
        run = _run_app("--settings", ini, *args, code=REPORT_SIZE, platform=platform)
        assert run.returncode == 0 and f"SIZE {size}" in run.stdout, (args, run.stdout, run.stderr)


def test_undo_and_redo_of_an_offset_write_messages(qtbot, tmp_path, minimal_session,
                                                  monkeypatch):
    import capture_app.models.session as session_model

    win = make_window(qtbot, tmp_path, minimal_session)
    texts = lambda: [m.text for m in win.messages.messages]  # noqa: E731
    right = win.timeline.offsets["right"]
    right.setValue(4)
    assert texts()[-1] == "right camera: start_frame = 4 (saved to session.json)"
    win.undo_edit()
    assert texts()[-1] == "right camera: start_frame = 2 (undone, saved to session.json)"
    assert load_session(minimal_session).cameras["right"].start_frame == 2 and right.value() == 2
    win.redo_edit()
    assert texts()[-1] == "right camera: start_frame = 4 (redone, saved to session.json)"
    assert load_session(minimal_session).cameras["right"].start_frame == 4 and right.value() == 4

    def full(session):
        raise OSError(28, "No space left on device", str(session.manifest_path))

    monkeypatch.setattr(session_model, "write_session", full)
    win.undo_edit()  # shown, not raised
    assert texts()[-1].startswith("right start_frame = 4 not undone (the project is as it "
                                  "was): OSError: [Errno 28]")
    assert load_session(minimal_session).cameras["right"].start_frame == 4 and right.value() == 4
    assert win.undo.index() == 1  # the stack stays where the project is
    right.setValue(7)  # refused: the box shows the saved value, nothing to undo
    assert texts()[-1].startswith("cannot change the right offset: ")
    assert right.value() == 4 and win.undo.index() == win.undo.count() == 1


def test_no_sound_to_compare_points_at_the_start_frame_boxes(minimal_session):
    from analysis.errors import WorkbenchError
    from analysis.session.stereo import estimate_start_frames

    with pytest.raises(WorkbenchError) as err:
        estimate_start_frames(load_session(minimal_session))
    assert "set start_frame by hand (the GUI's timeline has a box per camera)" in str(err.value)
    assert "in session.json" not in str(err.value)


def test_new_session_refuses_audio_inside_videos_that_have_none(qtbot, tmp_path,
                                                                 minimal_session):
    folder = tmp_path / "new"
    dialog = _dialog(qtbot, minimal_session, folder)
    dialog.audio_inside.setChecked(True)
    dialog.show()
    dialog.create()
    assert dialog.created is None and dialog.isVisible()
    assert dialog.error.text() == (f"{(minimal_session / 'left.avi').resolve()} has no audio "
                                   "stream: choose an audio file, or untick 'Audio is inside "
                                   "the videos'")
    assert not folder.exists()


def test_new_session_refuses_an_empty_audio_field(qtbot, tmp_path, minimal_session):
    folder = tmp_path / "new"
    dialog = _dialog(qtbot, minimal_session, folder)
    dialog.audio.setText("  ")
    dialog.show()
    dialog.create()
    assert dialog.created is None and dialog.isVisible()
    assert dialog.error.text() == "choose the audio file (or tick 'Audio is inside the videos')"
    assert not folder.exists()


def test_new_session_takes_the_sound_inside_videos_that_have_it(qtbot, tmp_path,
                                                                minimal_session):
    import numpy as np
    from _media_helpers import write_video

    media = tmp_path / "media"
    media.mkdir()
    sound = np.sin(np.arange(1600) * 0.05).astype(np.float32) * 0.3
    for view in ("left", "right"):
        write_video(media / f"{view}.avi", [np.full((48, 64), 80, np.uint8)] * 5, audio=sound)
    folder = tmp_path / "new"
    dialog = _dialog(qtbot, minimal_session, folder, left=media / "left.avi",
                     right=media / "right.avi")
    dialog.audio.setText("")
    dialog.audio_inside.setChecked(True)
    dialog.create()
    assert dialog.created == folder.resolve(), dialog.error.text()
    assert json.loads((folder / "session.json").read_text())["audio"] is None


def test_new_session_copies_the_helmet_into_the_folder(qtbot, tmp_path, minimal_session,
                                                       monkeypatch):
    install = tmp_path / "install" / "resources"
    install.mkdir(parents=True)
    helmet = install / "helmet.json"
    helmet.write_bytes((minimal_session / "helmet.json").read_bytes())
    folder = tmp_path / "sessions" / "new"
    dialog = _dialog(qtbot, minimal_session, folder)
    dialog.helmet.setText(str(helmet))
    dialog.create()
    assert dialog.created == folder.resolve(), dialog.error.text()
    assert json.loads((folder / "session.json").read_text())["helmet"] == "helmet.json"
    assert (folder / "helmet.json").read_bytes() == helmet.read_bytes()
    assert sorted(p.name for p in folder.iterdir()) == ["helmet.json", "session.json"]
    helmet.unlink()  # the program installed elsewhere: the session does not need its file
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    session = load_session(os.path.relpath(folder, elsewhere))
    assert session.helmet_path == (folder / "helmet.json").resolve()
    assert session.helmet_array().shape == (15, 3)


def test_new_session_keeps_a_helmet_already_in_the_folder(qtbot, tmp_path, minimal_session):
    folder = tmp_path / "new"
    (folder / "geometry").mkdir(parents=True)
    inside = folder / "geometry" / "helmet.json"
    inside.write_bytes((minimal_session / "helmet.json").read_bytes())
    dialog = _dialog(qtbot, minimal_session, folder)
    dialog.helmet.setText(str(inside))
    dialog.create()
    assert dialog.created == folder.resolve(), dialog.error.text()
    assert json.loads((folder / "session.json").read_text())["helmet"] == "geometry/helmet.json"
    assert not (folder / "helmet.json").exists()


@pytest.mark.parametrize("case", ["not json", "point missing", "empty field",
                                  "other helmet.json there"])
def test_new_session_refuses_a_bad_helmet_file(qtbot, tmp_path, minimal_session, case):
    helmet = tmp_path / "chosen" / "helmet.json"
    helmet.parent.mkdir()
    points = json.loads((minimal_session / "helmet.json").read_text())
    folder = tmp_path / "new"
    if case == "not json":
        helmet.write_text('{"units": "mm", "points": {')
        problem = f"{helmet}:1: cannot be used as the helmet geometry: not valid JSON"
    elif case == "point missing":
        del points["points"]["R7"]
        helmet.write_text(json.dumps(points))
        problem = f"{helmet}: cannot be used as the helmet geometry: reference point R7 is missing"
    elif case == "empty field":
        problem = "choose the helmet geometry file (helmet.json)"
    else:
        helmet.write_text(json.dumps(points))
        folder.mkdir()
        (folder / "helmet.json").write_text('{"another": "helmet"}')
        problem = (f"{folder / 'helmet.json'}: already exists and differs from the helmet file "
                   f"chosen ({helmet}): choose it as the helmet geometry, or another folder")
    before = _files(folder) if folder.exists() else None
    dialog = _dialog(qtbot, minimal_session, folder)
    dialog.helmet.setText("" if case == "empty field" else str(helmet))
    dialog.show()
    dialog.create()
    assert dialog.created is None and dialog.isVisible()
    assert dialog.error.text().startswith(problem), dialog.error.text()
    if before is None:
        assert not folder.exists()
    else:
        assert _files(folder) == before


def test_a_screenshot_run_leaves_the_settings_file_as_it_was(tmp_path, minimal_session):
    ini = tmp_path / "settings.ini"
    run = _run_app("--settings", str(ini), "--size", "1400x900", code=REPORT_SIZE)
    assert run.returncode == 0 and "SIZE 1400 900" in run.stdout, run.stderr
    before = ini.read_bytes()
    out = tmp_path / "shot.png"
    run = _run_app(str(minimal_session), "--settings", str(ini), "--screenshot", str(out),
                   "--size", "200x100")
    assert run.returncode == 0 and out.is_file(), run.stderr
    assert ini.read_bytes() == before  # neither the geometry nor the recent sessions
    from PySide6.QtGui import QImage

    shot = QImage(str(out))
    assert (shot.width(), shot.height()) > (200, 100)
    assert (f"visemes-app: window is {shot.width()}x{shot.height()}: the smallest the layout "
            "allows") in run.stderr.splitlines()


def test_enter_in_a_timeline_box_gives_the_keys_back_to_the_views(qtbot, tmp_path,
                                                                  minimal_session):
    from PySide6.QtCore import Qt
    from PySide6.QtTest import QTest
    from PySide6.QtWidgets import QApplication

    win = make_window(qtbot, tmp_path, minimal_session)
    focused = QApplication.focusWidget

    def on_views() -> bool:
        return focused() is win.view or win.view.isAncestorOf(focused())

    spin = win.timeline.spin
    spin.setFocus()
    qtbot.waitUntil(spin.hasFocus, timeout=2000)
    spin.lineEdit().selectAll()
    QTest.keyClicks(focused(), "2")
    QTest.keyClick(focused(), Qt.Key.Key_Return)
    assert win.frames.frame == 2 and on_views(), focused()
    QTest.keyClick(focused(), Qt.Key.Key_Right)
    assert win.frames.frame == 3
    QTest.keyClick(focused(), Qt.Key.Key_Space)
    assert win.frames.playing
    QTest.keyClick(focused(), Qt.Key.Key_Space)
    assert not win.frames.playing

    right = win.timeline.offsets["right"]
    right.setFocus()
    qtbot.waitUntil(right.hasFocus, timeout=2000)
    right.lineEdit().selectAll()
    QTest.keyClicks(focused(), "1")
    QTest.keyClick(focused(), Qt.Key.Key_Enter)
    assert load_session(minimal_session).cameras["right"].start_frame == 1 and on_views()

    spin.setFocus()  # leaving the box by Tab: the focus goes where Tab sends it
    qtbot.waitUntil(spin.hasFocus, timeout=2000)
    QTest.keyClick(focused(), Qt.Key.Key_Tab)
    assert not on_views() and not spin.hasFocus()
