"""The shared timeline: which session frame every view shows, and playback."""

from __future__ import annotations

from PySide6.QtCore import QElapsedTimer, QObject, Qt, QTimer, Signal


class FrameModel(QObject):
    """The current session frame, the frame range and the frame rate.

    A setter returns early when nothing changes, so views that write back
    what they were told never loop (napari ``Dims`` style).

    Parameters
    ----------
    n_frames : int
        Number of session frames; valid frames are ``0 .. n_frames - 1``.
    fps : float
        Session frame rate; frame k is at ``k / fps`` seconds on the audio clock.
    """

    frameChanged = Signal(int)
    rangeChanged = Signal(int)
    playingChanged = Signal(bool)
    scrubbingChanged = Signal(bool)
    """The timeline's slider is held (dragged): the views draw the frames that are decoded
    and decode the latest one asked for, rather than make the drag wait for each."""
    strideChanged = Signal(int)
    """Playback shows every n-th frame (1: all), evenly, when drawing one takes longer
    than a frame period."""

    def __init__(self, n_frames: int = 0, fps: float = 50.0, parent: QObject | None = None):
        super().__init__(parent)
        self._n_frames = max(0, int(n_frames))
        self._fps = float(fps)
        self._frame = 0
        self._playing = False
        self._scrubbing = False
        self._timer = QTimer(self)
        self._timer.setTimerType(Qt.TimerType.PreciseTimer)
        self._timer.timeout.connect(self._tick)
        self._clock = QElapsedTimer()
        self._play_from = 0
        #: Skip frames during playback to keep to the frame rate (False: show every frame).
        self.realtime = True
        self.stride = 1
        self._cost_ms = 0.0  # smoothed time to show one frame during playback
        self._reports = False  # the views say when they drew a frame (frame_drawn)
        self._asked: dict[int, float] = {}  # frames playback asked for, not drawn yet: when
        self._elapsed_ms = self._clock.elapsed  # (a test may give a clock of its own)
        self._t0 = 0
        self._update_interval()

    # -- range ---------------------------------------------------------------
    @property
    def n_frames(self) -> int:
        return self._n_frames

    @property
    def fps(self) -> float:
        return self._fps

    def set_range(self, n_frames: int, fps: float | None = None) -> None:
        """Set the number of frames (and the frame rate); clamps the current frame."""
        n_frames = max(0, int(n_frames))
        if fps is not None and float(fps) != self._fps:
            if not float(fps) > 0:
                raise ValueError(f"fps must be positive, got {fps!r}")
            self._fps = float(fps)
            self._update_interval()
        if n_frames != self._n_frames:
            self._n_frames = n_frames
            self.rangeChanged.emit(n_frames)
        self.set_frame(self._frame)

    # -- current frame -------------------------------------------------------
    @property
    def frame(self) -> int:
        return self._frame

    @frame.setter
    def frame(self, value: int) -> None:
        self.set_frame(value)

    def set_frame(self, value: int) -> None:
        """Show session frame `value`, clamped to the range."""
        value = int(value)
        value = min(max(value, 0), max(self._n_frames - 1, 0))
        if value == self._frame:
            return
        self._frame = value
        self.frameChanged.emit(value)

    def step(self, delta: int = 1) -> None:
        """Move by `delta` frames (clamped)."""
        self.set_frame(self._frame + int(delta))

    @property
    def time_s(self) -> float:
        """Time of the current frame on the audio clock, in seconds."""
        return self._frame / self._fps

    def frame_at(self, time_s: float) -> int:
        """The session frame nearest to `time_s` seconds."""
        return int(round(float(time_s) * self._fps))

    # -- playback ------------------------------------------------------------
    @property
    def playing(self) -> bool:
        return self._playing

    def set_playing(self, playing: bool) -> None:
        """Start or stop playback (at the session frame rate, from the start if at the end)."""
        playing = bool(playing) and self._n_frames > 1
        if playing == self._playing:
            return
        self._playing = playing
        if playing:
            if self._frame >= self._n_frames - 1:
                self.set_frame(0)
            self._play_from = self._frame
            self._cost_ms = 0.0
            self._asked: dict[int, float] = {}
            self._set_stride(1)
            self._clock.start()
            self._t0 = self._elapsed_ms()
            self._timer.start()
        else:
            self._timer.stop()
        self.playingChanged.emit(playing)

    @property
    def scrubbing(self) -> bool:
        return self._scrubbing

    def set_scrubbing(self, scrubbing: bool) -> None:
        """The slider is held (True) or let go (False): see ``scrubbingChanged``."""
        if bool(scrubbing) != self._scrubbing:
            self._scrubbing = bool(scrubbing)
            self.scrubbingChanged.emit(self._scrubbing)

    def toggle_playing(self) -> None:
        """Play if paused, pause if playing."""
        self.set_playing(not self._playing)

    def _update_interval(self) -> None:
        self._timer.setInterval(max(1, int(round(1000.0 / self._fps))))

    def max_stride(self) -> int:
        """The longest stride playback drops frames by: at least 12.5 frames a second are
        drawn (4 at 50 fps); beyond it playback runs slower than the clock."""
        return max(2, int(round(self._fps / 12.5)))

    def _set_stride(self, stride: int) -> None:
        if stride != self.stride:
            self.stride = stride
            self.strideChanged.emit(stride)

    def _tick(self) -> None:
        # follow the wall clock: when showing a frame takes longer than a frame period,
        # playback shows every n-th frame (evenly: frames play_from + k * n), n from the
        # measured time to show one, rather than slowing down or jumping unevenly
        if self._frame >= self._n_frames - 1:
            self.set_playing(False)
            return
        if not self.realtime:
            self.set_frame(self._frame + 1)
            return
        due = int((self._elapsed_ms() - self._t0) * self._fps / 1000.0)
        step = self.stride
        target = self._play_from + (due // step) * step
        if target <= self._frame:
            return  # the next frame shown is not due yet
        if target > self._frame + step:
            # behind by more than a stride: a longer stride (up to max_stride; beyond it
            # playback runs slower), from the next frame on, the clock taken from there,
            # so that the frames shown stay evenly spaced
            step = min(step + 1, self.max_stride())
            target = self._frame + step
            self._play_from = target
            self._t0 = self._elapsed_ms()
            self._set_stride(step)
        target = min(target, self._n_frames - 1)
        before = self._elapsed_ms()
        if self._reports:
            # views that draw a frame once it is decoded say when (frame_drawn): a frame
            # asked for before this one and not drawn yet is at least this late
            late = [before - t for f, t in self._asked.items() if f < target]
            self._asked = {f: t for f, t in self._asked.items() if f >= target}
            self._asked[target] = before
            self.set_frame(target)
            if late:
                self._note_cost(float(max(late)))
            return
        self.set_frame(target)
        self._note_cost(float(self._elapsed_ms() - before))

    def frame_drawn(self, frame: int) -> None:
        """The views drew `frame`. Views that draw a frame during playback only once it is
        decoded (maybe after the next tick) call this: playback then measures the cost of
        showing a frame from the tick that asked for it to its drawing, not by the time
        ``set_frame`` took."""
        if not self._playing:
            return
        self._reports = True
        asked = self._asked.pop(frame, None)
        if asked is not None:
            self._note_cost(float(self._elapsed_ms() - asked))

    def _note_cost(self, cost: float) -> None:
        """Take one measured cost of showing a frame (ms) into the stride."""
        period = 1000.0 / self._fps
        step = self.stride
        self._cost_ms = cost if self._cost_ms == 0.0 else 0.8 * self._cost_ms + 0.2 * cost
        # hysteresis: a little slack before dropping more, and before dropping fewer
        want = max(1, int(self._cost_ms / (0.9 * period)) + 1) if self._cost_ms > 0.9 * period \
            else 1
        # each skipped frame is decoded all the same: a longer stride costs more per frame
        # shown, so it is kept to MAX_STRIDE (at least ~12 frames a second drawn)
        want = min(want, self.max_stride())
        if want > step or (want < step and self._cost_ms < 0.7 * period * (step - 1)):
            self._play_from = self._frame
            self._t0 = self._elapsed_ms()
            self._set_stride(want)
