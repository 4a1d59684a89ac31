"""Sound output for the segmentation editor, where the machine has it.

Tried in order: Qt's own (``QtMultimedia.QAudioSink``, in PySide6-Addons), then
``sounddevice`` (PortAudio). With neither, or with no output device, :attr:`AudioOut.reason`
says why and :meth:`AudioOut.play` does nothing: everything else works the same.

:meth:`AudioOut.position` says where the span being played is, on the sink's own clock
(Qt: the audio processed) or on the wall clock (sounddevice, or no sound: a silent play
still advances, so a play-head moves the same with or without sound output).
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QBuffer, QByteArray, QElapsedTimer, QIODevice, QObject


class AudioOut(QObject):
    """Plays spans of mono float samples."""

    def __init__(self, parent: QObject | None = None):
        super().__init__(parent)
        self.kind: str | None = None
        self.reason = ""
        self._sink = self._buffer = None
        self._sd = None
        self._clock = QElapsedTimer()
        self._span: tuple[float, float] | None = None
        try:
            from PySide6.QtMultimedia import QMediaDevices
            if QMediaDevices.defaultAudioOutput().isNull():
                self.reason = "no sound output device"
            else:
                self.kind = "qt"
        except ImportError:
            try:
                import sounddevice
                sounddevice.query_devices(kind="output")
                self._sd, self.kind = sounddevice, "sounddevice"
            except Exception as exc:  # no PortAudio, no device: both mean no sound
                self.reason = ("no sound output (neither QtMultimedia nor sounddevice is "
                               f"usable: {exc.__class__.__name__})")

    @property
    def available(self) -> bool:
        return self.kind is not None

    def play(self, samples: np.ndarray, sample_rate: int, t0: float, t1: float) -> bool:
        """Play ``samples`` from `t0` to `t1` s (stopping what plays); False without sound
        (the span is then played silently: :meth:`position` advances all the same)."""
        self.stop()
        self._span = (float(t0), max(float(t1), float(t0)))
        self._clock.start()
        if not self.available:
            return False
        a = max(int(t0 * sample_rate), 0)
        b = min(int(np.ceil(t1 * sample_rate)), len(samples))
        if b <= a:
            return True
        x = np.clip(np.asarray(samples[a:b], np.float32), -1.0, 1.0)
        if self.kind == "sounddevice":
            self._sd.play(x, int(sample_rate))
            return True
        from PySide6.QtMultimedia import QAudioFormat, QAudioSink, QMediaDevices
        fmt = QAudioFormat()
        fmt.setSampleRate(int(sample_rate))
        fmt.setChannelCount(1)
        fmt.setSampleFormat(QAudioFormat.SampleFormat.Int16)
        pcm = (x * 32767).astype("<i2").tobytes()
        self._buffer = QBuffer(self)
        self._buffer.setData(QByteArray(pcm))
        self._buffer.open(QIODevice.OpenModeFlag.ReadOnly)
        self._sink = QAudioSink(QMediaDevices.defaultAudioOutput(), fmt, self)
        self._sink.start(self._buffer)
        return True

    def position(self) -> float | None:
        """Seconds into the recording where the span being played is now (None: nothing is
        being played, or it has ended)."""
        if self._span is None:
            return None
        t0, t1 = self._span
        if self._sink is not None:
            done = self._sink.processedUSecs() / 1e6
        else:
            done = self._clock.nsecsElapsed() / 1e9
        if t0 + done >= t1:
            return None
        return t0 + done

    def stop(self) -> None:
        """Stop playing."""
        self._span = None
        if self.kind == "sounddevice" and self._sd is not None:
            self._sd.stop()
        if self._sink is not None:
            self._sink.stop()
            self._sink = None
        if self._buffer is not None:
            self._buffer.close()
            self._buffer = None
