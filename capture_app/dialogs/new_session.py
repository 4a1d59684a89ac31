"""The "new session" dialog: session.json from two videos, audio, frame rate and prompts."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from PySide6.QtCore import Qt
from PySide6.QtWidgets import (QApplication, QCheckBox, QComboBox, QDialog, QDialogButtonBox,
                               QDoubleSpinBox, QFileDialog, QFormLayout, QHBoxLayout, QLabel,
                               QLineEdit, QPlainTextEdit, QPushButton, QSpinBox, QVBoxLayout,
                               QWidget)

from analysis.errors import ManifestError, WorkbenchError
from analysis.markers import DEFAULT_MARKERS
from analysis.session.manifest import (MANIFEST_NAME, CameraMedia, Session, load_helmet,
                                       load_session, write_session)

HELMET_NAME = "helmet.json"
"""Name of the helmet geometry copied into a new session folder."""
AUDIO_INSIDE = "Audio is inside the videos"
"""The check box that takes the sound from the videos, as messages name it."""

RESOURCES = Path(__file__).resolve().parents[2] / "resources"
VIDEO_FILTER = "Videos (*.mp4 *.avi *.mov *.mkv *.mpg *.dv);;All files (*)"
LANGUAGES = ("pt-br", "pt", "en-us", "en", "es", "fr", "de", "it")
"""Voices offered by the dialog (any installed eSpeak NG voice may be typed)."""
AUDIO_FILTER = "Audio (*.wav *.flac *.mp3 *.ogg *.m4a);;All files (*)"
MARKER_SETS = {
    "the paper's: P1 P2 P3 P4 P2b, R1..R15": DEFAULT_MARKERS,
    "face only: P1 P2 P3 P4 P2b": DEFAULT_MARKERS[:5],
}
"""Marker sets the dialog offers (any list of names may be typed)."""
SESSION_SUBFOLDER = "session"
"""Name of the new folder, beside the media, a new session defaults to."""


def parse_markers(text: str) -> tuple[str, ...]:
    """The marker names of a set chosen or typed in the dialog.

    Parameters
    ----------
    text : str
        One of :data:`MARKER_SETS`' names, or names separated by spaces or commas
        (``R1-R15`` or ``R1..R15`` for a numbered range).

    Returns
    -------
    tuple of str

    Raises
    ------
    WorkbenchError
        When a name repeats or a fiducial of the target is missing.
    """
    import re

    from analysis.markers import FIDUCIALS

    if text.strip() in MARKER_SETS:
        return tuple(MARKER_SETS[text.strip()])
    names: list[str] = []
    for word in re.split(r"[\s,;]+", text.strip()):
        span = re.fullmatch(r"([A-Za-z]+)(\d+)(?:-|\.\.)\1?(\d+)", word)
        if span:
            names += [f"{span[1]}{i}" for i in range(int(span[2]), int(span[3]) + 1)]
        elif word:
            names.append(word)
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise WorkbenchError(f"the marker set names {repeated[0]} twice")
    missing = [m for m in FIDUCIALS if m not in names]
    if missing:
        raise WorkbenchError("the marker set must hold the target's fiducials "
                             f"{', '.join(FIDUCIALS)} (missing: {', '.join(missing)})")
    return tuple(names)


def default_folder(media: Path) -> Path:
    """A new folder beside the media file `media` for its session (``session``, or
    ``session-2``... when that one already holds a session)."""
    parent = Path(media).resolve().parent
    for k in range(1, 1000):
        folder = parent / (SESSION_SUBFOLDER if k == 1 else f"{SESSION_SUBFOLDER}-{k}")
        if not (folder / MANIFEST_NAME).exists() and not folder.is_file():
            return folder
    return parent / SESSION_SUBFOLDER


def make_session(folder: str | Path, videos: dict[str, str | Path], *, fps: float,
                 audio: str | Path | None, helmet: str | Path,
                 start_frames: dict[str, int] | None = None,
                 prompts: list[str] | tuple[str, ...] = (),
                 language: str = "pt-br", speaker: str = "",
                 markers: tuple[str, ...] = DEFAULT_MARKERS) -> Session:
    """A :class:`Session` for these files (nothing written yet).

    Parameters
    ----------
    folder : str or Path
        The session folder (it need not exist yet).
    videos : dict of str to str or Path
        Video file of each view.
    fps : float
        Frame rate entered.
    audio : str or Path or None
        The audio file; None when the sound is inside the videos.
    helmet : str or Path
        The helmet geometry file chosen. The session's ``helmet_path`` is
        that file when it lies inside `folder`, else ``folder/helmet.json``,
        where :func:`build_session` copies it.
    start_frames : dict of str to int, optional
        Each view's ``start_frame`` (0 by default).
    prompts : sequence of str
        The words spoken; empty strings are dropped.
    language : str
        eSpeak NG voice of the language spoken (``pt-br``, ``en-us``...), written as the
        manifest's ``language``.
    speaker : str
        Who speaks (a name or code), written as ``speaker`` when given.
    markers : tuple of str
        The session's marker set (the paper's by default).

    Returns
    -------
    Session

    Raises
    ------
    WorkbenchError
        When a file is missing or the helmet file is not valid helmet geometry.
    """
    if not str(folder).strip():
        raise WorkbenchError("choose the session folder")
    folder = Path(folder).resolve()
    start_frames = start_frames or {}
    cameras = {}
    for view, video in videos.items():
        if not str(video).strip():
            raise WorkbenchError(f"choose the {view} video")
        path = Path(video).resolve()
        if not path.is_file():
            raise WorkbenchError("video file not found", path=path)
        cameras[view] = CameraMedia(view, path, int(start_frames.get(view, 0)))
    audio_path = Path(audio).resolve() if audio else None
    if audio_path is not None and not audio_path.is_file():
        raise WorkbenchError("audio file not found", path=audio_path)
    if not str(helmet).strip():
        raise WorkbenchError("choose the helmet geometry file (helmet.json)")
    source = Path(helmet).resolve()
    try:
        points = load_helmet(source)
    except ManifestError as exc:
        raise WorkbenchError(f"cannot be used as the helmet geometry: {exc.message}",
                             path=exc.path, line=exc.line) from None
    helmet_path = source if source.is_relative_to(folder) else folder / HELMET_NAME
    from capture_app import backend

    language = str(language).strip().lower()
    voices = backend.voices()
    if not language or (voices and language.split("+")[0] not in voices):
        raise WorkbenchError(f"eSpeak NG has no voice {language!r} for the language spoken "
                             "(pt-br, en-us, ...)")
    extra = {"language": language}
    if str(speaker).strip():
        extra["speaker"] = str(speaker).strip()
    return Session(folder=folder, fps=float(fps), cameras=cameras, audio=audio_path,
                   helmet_path=helmet_path, helmet=points,
                   markers=tuple(markers), prompts=tuple(p for p in prompts if p),
                   extra=extra)


def build_session(folder: str | Path, videos: dict[str, str | Path], **kwargs) -> Session:
    """Write ``session.json`` in `folder` (created if needed) and return it as loaded back.

    Takes the arguments of :func:`make_session`. A helmet file from outside
    the folder is copied into it as ``helmet.json``, so that the session
    names no file of the program's install folder. Nothing is written unless
    the folder holds no session yet and every media file has been read
    (:func:`check_folder`, :func:`check_media`); if writing fails, what this
    call wrote is removed.

    Raises
    ------
    WorkbenchError
        When the folder already holds a session or a different
        ``helmet.json``, a file is missing or is not what it should be, or the
        manifest does not validate.
    """
    session = make_session(folder, videos, **kwargs)
    check_folder(session.folder)
    check_media(session)
    copy_from = _helmet_to_copy(Path(kwargs["helmet"]).resolve(), session.helmet_path)
    made = [p for p in (session.folder, *session.folder.parents) if not p.exists()]
    session.folder.mkdir(parents=True, exist_ok=True)
    try:
        if copy_from is not None:
            _copy_atomic(copy_from, session.helmet_path)
        write_session(session)
        return load_session(session.folder)
    except BaseException:
        # check_folder found no session.json: the one there now is this call's own
        session.manifest_path.unlink(missing_ok=True)
        if copy_from is not None:
            session.helmet_path.unlink(missing_ok=True)
        for new_folder in made:  # deepest first
            try:
                new_folder.rmdir()
            except OSError:
                break
        raise


def _helmet_to_copy(source: Path, target: Path) -> Path | None:
    """The helmet file to copy to `target`, or None when `target` already holds it.

    Raises
    ------
    WorkbenchError
        When `target` exists with other contents (it is not overwritten).
    """
    if source == target:
        return None
    if target.exists():
        if target.is_file() and target.read_bytes() == source.read_bytes():
            return None
        raise WorkbenchError(f"already exists and differs from the helmet file chosen "
                             f"({source}): choose it as the helmet geometry, or another folder",
                             path=target)
    return source


def _copy_atomic(source: Path, target: Path) -> None:
    """Copy `source` to `target` through a temporary file and a rename."""
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=target.name + ".", suffix=".tmp")
    os.close(fd)
    try:
        shutil.copyfile(source, tmp)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def check_folder(folder: Path) -> None:
    """Refuse a session folder that is a file or already holds a ``session.json``.

    Raises
    ------
    WorkbenchError
        Naming the folder.
    """
    if folder.exists() and not folder.is_dir():
        raise WorkbenchError("is a file, not a folder: choose a folder for the session",
                             path=folder)
    if (folder / MANIFEST_NAME).exists():
        raise WorkbenchError(f"{folder} already holds a session ({MANIFEST_NAME}): open it with "
                             "File > Open session, or choose another folder")


def check_media(session: Session) -> None:
    """Read every media file of `session` before anything is written.

    Each video must open and decode its first frame at the session's frame
    rate; the audio file, when there is one, must hold readable sound and no
    pictures; without one, every video must carry an audio stream (the
    segmentation and the offsets need the sound).

    Raises
    ------
    WorkbenchError
        Naming the file and the problem.
    """
    from analysis.session.stereo import FPS_TOLERANCE

    seen: dict[Path, str] = {}
    rates: dict[str, tuple[Path, float]] = {}
    for view, cam in session.cameras.items():
        if cam.video in seen:
            raise WorkbenchError(f"is chosen as both the {seen[cam.video]} and the {view} video; "
                                 "choose each camera's own recording", path=cam.video)
        seen[cam.video] = view
        rates[view] = (cam.video, _probe_video(cam.video, view))
    first, (_, first_fps) = next(iter(rates.items()), ("", (None, session.fps)))
    for view, (path, fps) in rates.items():
        if abs(fps - first_fps) > FPS_TOLERANCE * first_fps:
            raise WorkbenchError(f"the {view} video runs at {fps:g} fps but the {first} video at "
                                 f"{first_fps:g} fps: convert them to one rate", path=path)
        if abs(fps - session.fps) > FPS_TOLERANCE * session.fps:
            raise WorkbenchError(f"the {view} video runs at {fps:g} fps but the frame rate "
                                 f"entered is {session.fps:g} fps: enter the videos' rate, or "
                                 "convert the videos to one rate", path=path)
    if session.audio is not None:
        _probe_audio(session.audio)
        return
    from analysis.session.audio import has_audio

    for cam in session.cameras.values():
        if not has_audio(cam.video):
            raise WorkbenchError(f"{cam.video} has no audio stream: choose an audio file, or "
                                 f"untick '{AUDIO_INSIDE}'")


def _probe_video(path: Path, view: str) -> float:
    """The frame rate of the video at `path`, after decoding its first frame."""
    from analysis.session.video import VideoReader

    try:
        with VideoReader(path, cache_size=1, threads=False) as reader:
            reader.frame(0)
            return float(reader.fps)
    except WorkbenchError as exc:
        raise WorkbenchError(f"cannot be used as the {view} video: {exc.message}",
                             path=path) from None
    except OSError as exc:
        raise WorkbenchError(f"cannot be used as the {view} video: {exc.strerror or exc}",
                             path=path) from None


def _probe_audio(path: Path) -> None:
    """Refuse an audio file that cannot be read, holds no sound, or is a video."""
    import av
    import soundfile as sf

    try:
        info = sf.info(str(path))
    except (sf.LibsndfileError, RuntimeError, TypeError):
        pass
    else:
        if info.frames == 0:
            raise WorkbenchError("cannot be used as the audio file: it holds no samples", path=path)
        return
    try:
        with av.open(str(path)) as container:
            pictures = [s for s in container.streams.video
                        if not s.disposition & av.stream.Disposition.attached_pic]
            if pictures:
                raise WorkbenchError("cannot be used as the audio file: it is a video; choose the "
                                     "sound recording, or tick 'Audio is inside the videos'",
                                     path=path)
            if not container.streams.audio:
                raise WorkbenchError("cannot be used as the audio file: it holds no audio stream",
                                     path=path)
            for _ in container.decode(container.streams.audio[0]):
                return
    except (av.error.FFmpegError, OSError, UnicodeDecodeError) as exc:
        raise WorkbenchError(f"cannot be used as the audio file: not readable audio ({exc})",
                             path=path) from None
    raise WorkbenchError("cannot be used as the audio file: its audio stream holds no samples",
                         path=path)


class NewSessionDialog(QDialog):
    """Choose the media and settings; "Create" writes session.json (``created`` is its folder)."""

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.setWindowTitle("New session")
        self.created: Path | None = None
        form = QFormLayout()
        self.left = self._path_row(form, "Left video", VIDEO_FILTER)
        self.right = self._path_row(form, "Right video", VIDEO_FILTER)
        self.audio = self._path_row(form, "Audio file", AUDIO_FILTER)
        self.audio_inside = QCheckBox(f"{AUDIO_INSIDE} (no separate file)", self)
        self.audio_inside.toggled.connect(lambda on: self.audio.setEnabled(not on))
        form.addRow("", self.audio_inside)
        self.helmet = self._path_row(form, "Helmet geometry", "JSON (*.json)")
        default_helmet = RESOURCES / "helmet.json"
        if default_helmet.is_file():
            self.helmet.setText(str(default_helmet))
        self.fps = QDoubleSpinBox(self)
        self.fps.setRange(1.0, 1000.0)
        self.fps.setDecimals(3)
        self.fps.setValue(50.0)
        form.addRow("Frame rate (fps)", self.fps)
        offsets = QHBoxLayout()
        self.starts = {}
        for view in ("left", "right"):
            spin = QSpinBox(self)
            spin.setRange(-100000, 100000)
            offsets.addWidget(QLabel(view))
            offsets.addWidget(spin)
            self.starts[view] = spin
        estimate = QPushButton("Estimate from audio", self)
        estimate.setToolTip("Cross-correlate the audio tracks of the videos (and the audio file)")
        estimate.clicked.connect(self.estimate_offsets)
        offsets.addWidget(estimate)
        form.addRow("Start frames", offsets)
        self.prompts = QPlainTextEdit(self)
        self.prompts.setPlaceholderText("papa\ntite\n... (one word per line, or separated by spaces)")
        self.prompts.setMaximumHeight(110)
        form.addRow("Prompts", self.prompts)
        self.language = QComboBox(self)
        self.language.setEditable(True)
        self.language.addItems(LANGUAGES)
        self.language.setToolTip("eSpeak NG voice of the language spoken: the aligner "
                                 "synthesizes the prompts with it")
        form.addRow("Language (voice)", self.language)
        self.speaker = QLineEdit(self)
        self.speaker.setPlaceholderText("name or code of the person speaking (optional)")
        form.addRow("Speaker", self.speaker)
        self.markers = QComboBox(self)
        self.markers.setEditable(True)
        self.markers.addItems(list(MARKER_SETS))
        self.markers.setToolTip("The markers painted and on the helmet; type names separated "
                                "by spaces (R1-R15 for a range) for another set")
        form.addRow("Marker set", self.markers)
        # the folder last, where the person sees what Create will write
        self.folder = self._path_row(form, "Session folder", directory=True)
        self.folder.setPlaceholderText("a new folder for session.json and the project")
        self.folder.setToolTip("Create writes session.json (and helmet.json) here; a new "
                               "folder beside the videos by default")
        self.where = QLabel("", self)
        self.where.setWordWrap(True)
        form.addRow("", self.where)
        self.folder.textChanged.connect(self._show_where)
        self._show_where()
        self.left.textChanged.connect(self._guess)
        self.error = QLabel("", self)
        self.error.setStyleSheet("color: #c01818")
        self.error.setWordWrap(True)
        buttons = QDialogButtonBox(QDialogButtonBox.StandardButton.Cancel, parent=self)
        self.create_button = buttons.addButton("Create", QDialogButtonBox.ButtonRole.AcceptRole)
        buttons.accepted.connect(self.create)
        buttons.rejected.connect(self.reject)
        lay = QVBoxLayout(self)
        lay.addLayout(form)
        lay.addWidget(self.error)
        lay.addWidget(buttons)
        self.resize(640, 480)

    def _path_row(self, form: QFormLayout, label: str, filter_: str = "",
                  directory: bool = False) -> QLineEdit:
        edit = QLineEdit(self)
        browse = QPushButton("...", self)
        browse.setMaximumWidth(32)

        def choose():
            if directory:
                got = QFileDialog.getExistingDirectory(self, label, edit.text())
            else:
                got, _ = QFileDialog.getOpenFileName(self, label, edit.text(), filter_)
            if got:
                edit.setText(got)

        browse.clicked.connect(choose)
        row = QHBoxLayout()
        row.addWidget(edit, 1)
        row.addWidget(browse)
        form.addRow(label, row)
        return edit

    def _show_where(self, *_) -> None:
        text = self.folder.text().strip()
        if not text:
            self.where.setText("choose the session folder (a new one beside the videos is "
                               "proposed once the left video is chosen)")
            return
        folder = Path(text).expanduser()
        state = ("already holds a session: choose another folder"
                 if (folder / MANIFEST_NAME).exists() else
                 "an existing folder" if folder.is_dir() else "a new folder")
        self.where.setText(f"Create writes {folder / MANIFEST_NAME} ({state})")

    def _guess(self, text: str) -> None:
        """Fill the folder (a new one beside the video) and the frame rate from the left
        video."""
        path = Path(text)
        if not path.is_file():
            return
        if not self.folder.text():
            self.folder.setText(str(default_folder(path)))
        try:
            from analysis.session.video import probe_video
            self.fps.setValue(probe_video(path).fps)
        except (ImportError, ValueError):
            pass

    def prompt_list(self) -> list[str]:
        """The prompts typed, split at white space."""
        return self.prompts.toPlainText().split()

    def _session(self, write: bool = True) -> Session:
        audio = None if self.audio_inside.isChecked() else (self.audio.text().strip() or None)
        if write and audio is None and not self.audio_inside.isChecked():
            raise WorkbenchError(f"choose the audio file (or tick '{AUDIO_INSIDE}')")
        return (build_session if write else make_session)(self.folder.text().strip(),
                             {"left": self.left.text().strip(), "right": self.right.text().strip()},
                             fps=self.fps.value(), audio=audio, helmet=self.helmet.text().strip(),
                             start_frames={v: s.value() for v, s in self.starts.items()},
                             prompts=self.prompt_list(),
                             language=self.language.currentText(),
                             speaker=self.speaker.text(),
                             markers=parse_markers(self.markers.currentText()))

    def estimate_offsets(self) -> None:
        """Fill the start frames from the audio tracks (writes nothing)."""
        try:
            from capture_app import backend
            session = self._session(write=False)
            estimates = backend.estimate_offsets(session)
        except WorkbenchError as exc:
            # the session.json it would name is not written yet: say the message alone
            unwritten = exc.path is not None and not Path(exc.path).exists()
            text = exc.message if unwritten else str(exc)
            self.error.setText("offsets not estimated: " + text.replace(
                "(the GUI's timeline has a box per camera)", "(the Start frames boxes above)"))
            return
        except (ValueError, OSError, ImportError) as exc:
            self.error.setText(str(exc))
            return
        for view, est in estimates.items():
            if view in self.starts:
                self.starts[view].setValue(est.frames)
        self.error.setText("estimated: " + ", ".join(
            f"{v} {e.frames} (score {e.score:.2f})" for v, e in estimates.items()))

    def create(self) -> None:
        """Write session.json and close; a problem is shown in the dialog instead.

        Nothing is written when the folder already holds a session or a media
        file cannot be read (see :func:`build_session`).
        """
        self.error.setText("reading the media files...")
        self.error.repaint()
        QApplication.setOverrideCursor(Qt.CursorShape.WaitCursor)
        try:
            session = self._session()
        except (ValueError, OSError) as exc:
            self.error.setText(str(exc))
            return
        finally:
            QApplication.restoreOverrideCursor()
        self.error.setText("")
        self.created = session.folder
        self.accept()

