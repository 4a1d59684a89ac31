"""Frame-accurate reading of a session's videos and audio, and camera synchronisation.

Every video is indexed once by demuxing (no decoding): the sorted presentation
time stamps of its packets give frame index -> time stamp, and the keyframes
give the seek points. Random access (:meth:`VideoReader.frame`) seeks to the
keyframe at or before the wanted frame and decodes forward; sequential access
(:meth:`VideoReader.iter_gray`) decodes once from a start frame, optionally in
a decode-ahead thread.

Camera ``c`` shows session frame ``k`` at its own index ``k - start_frame[c]``
(DESIGN "Conventions"). Interlaced material can be read as fields: twice the
rate, each field brought back to full height by interpolating the missing
lines, so that both fields share the frame's pixel grid.
"""

from __future__ import annotations

import math
import queue
import threading
from collections import OrderedDict
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analysis.errors import WorkbenchError

FPS_TOLERANCE = 1e-3
"""Relative difference of frame rates treated as equal."""

_FIELD_MODES = (None, "top", "bottom")


@dataclass(frozen=True)
class VideoInfo:
    """What a video file holds, as read by :func:`probe_video`.

    Attributes
    ----------
    path : Path
    n_frames : int
        Frames actually present in the stream (counted from its packets).
    fps : float
        Nominal frame rate of the stream.
    width, height : int
        Decoded picture size in pixels.
    codec : str
    has_audio : bool
        Whether the file also carries an audio stream.
    declared_frames : int
        The frame count the container header declares (0 when it declares none).
    """

    path: Path
    n_frames: int
    fps: float
    width: int
    height: int
    codec: str
    has_audio: bool
    declared_frames: int = 0

    @property
    def duration(self) -> float:
        """Length in seconds, ``n_frames / fps``."""
        return self.n_frames / self.fps


def _open_container(path: Path):
    import av

    path = Path(path)
    if not path.is_file():
        raise WorkbenchError("video file not found", path=path)
    try:
        container = av.open(str(path))
    except (av.error.FFmpegError, OSError, UnicodeDecodeError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc)  # FFmpeg's words, not its errno
        raise WorkbenchError(f"not a readable video file ({reason})", path=path) from None
    if not container.streams.video:
        container.close()
        raise WorkbenchError("holds no video stream", path=path)
    return container


def _index_packets(container, stream, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Sorted presentation time stamps of every frame and the keyframe flags."""
    import av

    pts: list[int] = []
    key: list[bool] = []
    try:
        for packet in container.demux(stream):
            if packet.size == 0:
                continue
            t = packet.pts if packet.pts is not None else packet.dts
            if t is None:
                t = pts[-1] + 1 if pts else 0
            pts.append(int(t))
            key.append(bool(packet.is_keyframe))
    except av.error.FFmpegError as exc:
        raise WorkbenchError(f"video stream is damaged after {len(pts)} frames ({exc})",
                             path=path) from None
    if not pts:
        raise WorkbenchError("video stream holds no frames", path=path)
    pts_arr = np.asarray(pts, dtype=np.int64)
    key_arr = np.asarray(key, dtype=bool)
    order = np.argsort(pts_arr, kind="stable")
    pts_arr, key_arr = pts_arr[order], key_arr[order]
    if np.any(np.diff(pts_arr) == 0):
        keep = np.concatenate([[True], np.diff(pts_arr) != 0])
        pts_arr, key_arr = pts_arr[keep], key_arr[keep]
    if not key_arr.any():
        key_arr[0] = True
    return pts_arr, key_arr


def probe_video(path: str | Path) -> VideoInfo:
    """Frame count, frame rate and size of a video file.

    Raises
    ------
    WorkbenchError
        Naming the file when it is missing, unreadable, has no video stream or
        no frames.
    """
    return VideoReader(path, cache_size=0).info


class VideoReader:
    """Frame-accurate random and sequential access to one video file.

    Parameters
    ----------
    path : str or Path
    cache_size : int
        Decoded frames kept for random access (least recently used dropped).
    fields : {None, "top", "bottom"}
        None reads frames. "top" or "bottom" reads interlaced material as
        fields, that field first: twice the frame rate, each field
        interpolated back to the full frame height.
    threads : bool
        Let FFmpeg decode with threads.
    allow_truncated : bool
        Accept a file whose header declares more frames than it holds (read
        what is there) instead of refusing it.

    Raises
    ------
    WorkbenchError
        Naming the file when it is missing, unreadable, truncated or empty.

    Examples
    --------
    >>> reader = VideoReader("left.mp4")            # doctest: +SKIP
    >>> rgb = reader.frame(10)                      # (h, w, 3) uint8
    >>> for index, gray in reader.iter_gray(0, 100):  # (h, w) uint8
    ...     pass
    """

    def __init__(self, path: str | Path, *, cache_size: int = 32, fields: str | None = None,
                 threads: bool = True, allow_truncated: bool = False) -> None:
        if fields not in _FIELD_MODES:
            raise WorkbenchError(f"field order must be 'top', 'bottom' or none, got {fields!r}")
        self.path = Path(path)
        self.fields = fields
        self._threads = threads
        self._cache_size = int(cache_size)
        self._cache: OrderedDict[tuple[int, str], np.ndarray] = OrderedDict()
        self._lock = threading.RLock()
        container = _open_container(self.path)
        try:
            stream = container.streams.video[0]
            rate = stream.average_rate or stream.guessed_rate or stream.base_rate
            if not rate or float(rate) <= 0:
                raise WorkbenchError("video stream declares no frame rate", path=self.path)
            self._pts, self._key = _index_packets(container, stream, self.path)
            ctx = stream.codec_context
            self._frame_info = VideoInfo(
                path=self.path, n_frames=int(self._pts.size), fps=float(rate),
                width=int(ctx.width), height=int(ctx.height), codec=str(ctx.name),
                has_audio=bool(container.streams.audio), declared_frames=int(stream.frames or 0))
        finally:
            container.close()
        if self._frame_info.width <= 0 or self._frame_info.height <= 0:
            raise WorkbenchError("video stream declares no picture size", path=self.path)
        declared, present = self._frame_info.declared_frames, self._frame_info.n_frames
        if declared > present and not allow_truncated:
            raise WorkbenchError(f"video stream is truncated: the header declares {declared} "
                                 f"frames but only {present} are present", path=self.path)
        self._pts_index = {int(t): i for i, t in enumerate(self._pts)}
        self._keyframes = np.flatnonzero(self._key)
        self._container = None
        self._stream = None
        self._decoder: Iterator | None = None
        self._decoder_fmt = ""
        self._next_index = -1

    # -- description ---------------------------------------------------------
    @property
    def info(self) -> VideoInfo:
        """The file's :class:`VideoInfo` in the reader's units (fields when reading fields)."""
        if self.fields is None:
            return self._frame_info
        f = self._frame_info
        return VideoInfo(path=f.path, n_frames=2 * f.n_frames, fps=2 * f.fps, width=f.width,
                         height=f.height, codec=f.codec, has_audio=f.has_audio,
                         declared_frames=2 * f.declared_frames)

    @property
    def n_frames(self) -> int:
        return self.info.n_frames

    @property
    def fps(self) -> float:
        return self.info.fps

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)`` of the returned pictures."""
        return self._frame_info.height, self._frame_info.width

    def __len__(self) -> int:
        return self.n_frames

    # -- lifecycle -------------------------------------------------------------
    def close(self) -> None:
        with self._lock:
            self._drop_decoder()
            self._cache.clear()

    def __enter__(self) -> "VideoReader":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self._drop_decoder()
        except Exception:
            pass

    def _drop_decoder(self) -> None:
        self._decoder = None
        self._next_index = -1
        if self._container is not None:
            self._container.close()
        self._container = None
        self._stream = None

    # -- decoding ----------------------------------------------------------------
    def _open_stream(self):
        container = _open_container(self.path)
        stream = container.streams.video[0]
        if self._threads:
            stream.thread_type = "AUTO"
        return container, stream

    def _decode_from(self, container, stream, start: int, fmt: str) -> Iterator[tuple[int, np.ndarray]]:
        """Decoded (frame index, picture) from the keyframe at or before `start` onwards."""
        import av

        k = int(self._keyframes[np.searchsorted(self._keyframes, start, side="right") - 1])
        if k > 0:
            container.seek(int(self._pts[k]), stream=stream, backward=True, any_frame=False)
        expected = k
        try:
            for packet in container.demux(stream):
                for frame in packet.decode():
                    t = frame.pts
                    index = self._pts_index.get(int(t)) if t is not None else None
                    if index is None:
                        index = expected
                    expected = index + 1
                    if index < start:
                        continue
                    yield index, frame.to_ndarray(format=fmt)
        except av.error.FFmpegError as exc:
            raise WorkbenchError(f"cannot decode frame {expected} ({exc})", path=self.path) from None
        if expected < self._frame_info.n_frames:
            raise WorkbenchError(f"video stream is truncated: decoding stopped at frame "
                                 f"{expected} of {self._frame_info.n_frames}", path=self.path)

    def _check_index(self, index: int, n: int) -> int:
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)):
            raise WorkbenchError(f"frame index must be an integer, got {index!r}", path=self.path)
        index = int(index)
        if not 0 <= index < n:
            raise WorkbenchError(f"frame {index} is outside the recording (0..{n - 1})",
                                 path=self.path)
        return index

    def _raw_frame(self, index: int, fmt: str) -> np.ndarray:
        """Frame `index` of the file (never fields), decoded and cached."""
        key = (index, fmt)
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        # Keep decoding forward when the wanted frame is close ahead; seek otherwise.
        near = (self._decoder is not None and self._decoder_fmt == fmt
                and self._next_index <= index
                and not np.any((self._keyframes > self._next_index) & (self._keyframes <= index)))
        if not near:
            self._drop_decoder()
            self._container, self._stream = self._open_stream()
            self._decoder = self._decode_from(self._container, self._stream, index, fmt)
            self._decoder_fmt = fmt
        for got, picture in self._decoder:
            self._next_index = got + 1
            if self._cache_size:
                self._cache[(got, fmt)] = picture
                while len(self._cache) > self._cache_size:
                    self._cache.popitem(last=False)
            if got >= index:
                if got != index:
                    raise WorkbenchError(f"frame {index} could not be decoded (got {got})",
                                         path=self.path)
                return picture
        self._drop_decoder()
        raise WorkbenchError(f"frame {index} could not be decoded", path=self.path)

    def frame(self, index: int, *, gray: bool = False, format: str | None = None) -> np.ndarray:
        """One picture by index (frames, or fields when reading fields).

        Parameters
        ----------
        index : int
            Index in the file: ``0 <= index < n_frames``.
        gray : bool
            Return grey levels instead of colour (same as ``format="gray"``).
        format : {None, "rgb", "gray", "bgra"}
            Pixel layout; None means "gray" when `gray`, else "rgb". "bgra"
            gives bytes B, G, R, 255 per pixel: the memory layout of a Qt
            ``QImage.Format_RGB32`` picture on a little-endian machine.

        Returns
        -------
        (h, w, 3) uint8 ndarray (RGB), (h, w) uint8 ndarray (grey) or
        (h, w, 4) uint8 ndarray (BGRA), C-contiguous.

        Raises
        ------
        WorkbenchError
            When `index` is outside the recording, the frame cannot be decoded
            or `format` is unknown.
        """
        index = self._check_index(index, self.n_frames)
        fmt = _pixel_format(format, gray)
        with self._lock:
            if self.fields is None:
                return self._raw_frame(index, fmt)
            return split_field(self._raw_frame(index // 2, fmt), self._parity(index))

    def _parity(self, field_index: int) -> int:
        first = 0 if self.fields == "top" else 1
        return first ^ (field_index % 2)

    def iter_gray(self, start: int = 0, stop: int | None = None, *,
                  prefetch: int = 0) -> Iterator[tuple[int, np.ndarray]]:
        """Grey pictures in order, decoded once (fast sequential reading).

        Parameters
        ----------
        start, stop : int
            Half-open range of indices (frames, or fields when reading fields).
        prefetch : int
            When > 0, decode up to this many pictures ahead in a thread.

        Yields
        ------
        index : int
        gray : (h, w) uint8 ndarray
        """
        n = self.n_frames
        stop = n if stop is None else min(int(stop), n)
        start = max(int(start), 0)
        if start >= stop:
            return iter(())
        source = self._iter_gray(start, stop)
        return _prefetched(source, prefetch) if prefetch > 0 else source

    def _iter_gray(self, start: int, stop: int) -> Iterator[tuple[int, np.ndarray]]:
        if self.fields is None:
            raw_start, raw_stop = start, stop
        else:
            raw_start, raw_stop = start // 2, (stop + 1) // 2
        container, stream = self._open_stream()
        try:
            for index, picture in self._decode_from(container, stream, raw_start, "gray"):
                if index >= raw_stop:
                    break
                if self.fields is None:
                    yield index, picture
                    continue
                for j in (2 * index, 2 * index + 1):
                    if start <= j < stop:
                        yield j, split_field(picture, self._parity(j))
        finally:
            container.close()


_PIXEL_FORMATS = {"rgb": "rgb24", "gray": "gray", "bgra": "bgra"}


def _pixel_format(format: str | None, gray: bool) -> str:
    """FFmpeg pixel format for a :meth:`VideoReader.frame` `format` argument."""
    if format is None:
        return "gray" if gray else "rgb24"
    if format not in _PIXEL_FORMATS:
        raise WorkbenchError(f"picture format must be one of {', '.join(_PIXEL_FORMATS)}, "
                             f"got {format!r}")
    return _PIXEL_FORMATS[format]


def split_field(picture: np.ndarray, parity: int) -> np.ndarray:
    """One field of an interlaced picture, interpolated back to full height.

    Parameters
    ----------
    picture : (h, w) or (h, w, c) ndarray
        An interlaced frame.
    parity : {0, 1}
        0 keeps the even rows (top field), 1 the odd rows (bottom field).

    Returns
    -------
    ndarray, same shape and dtype as `picture`
        The kept rows in place and each missing row the mean of the kept rows
        above and below it (the nearest one at the picture's edges), so both
        fields of a frame share the frame's pixel grid: a point at row v of
        the field image is at row v of the frame.
    """
    h = picture.shape[0]
    out = np.empty_like(picture)
    kept = picture[parity::2]
    out[parity::2] = kept
    missing = np.arange(1 - parity, h, 2)
    above = np.clip((missing - 1 - parity) // 2, 0, kept.shape[0] - 1)
    below = np.clip((missing + 1 - parity) // 2, 0, kept.shape[0] - 1)
    mean = (kept[above].astype(np.uint16) + kept[below] + 1) // 2
    out[missing] = mean.astype(picture.dtype)
    return out


def _prefetched(source: Iterator, depth: int) -> Iterator:
    """Run `source` in a thread, `depth` items ahead; errors re-raised in the consumer."""
    q: queue.Queue = queue.Queue(maxsize=depth)
    done = object()
    stop = threading.Event()

    def work() -> None:
        try:
            for item in source:
                while not stop.is_set():
                    try:
                        q.put(item, timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
            q.put(done)
        except BaseException as exc:  # handed to the consumer
            q.put(exc)

    thread = threading.Thread(target=work, daemon=True, name="video-prefetch")
    thread.start()
    try:
        while True:
            item = q.get()
            if item is done:
                return
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        while thread.is_alive():
            try:
                q.get_nowait()
            except queue.Empty:
                thread.join(0.05)


# -- audio ----------------------------------------------------------------------
def read_audio(path: str | Path, *, mono: bool = True) -> tuple[np.ndarray, int]:
    """Samples of an audio file, or of the audio stream inside a video file.

    Parameters
    ----------
    path : str or Path
    mono : bool
        Average the channels.

    Returns
    -------
    samples : (n,) float32 ndarray, or (n, channels) when not `mono`
        In [-1, 1].
    rate : int
        Samples per second.

    Raises
    ------
    WorkbenchError
        Naming the file when it is missing, unreadable or holds no audio.
    """
    import soundfile as sf

    path = Path(path)
    if not path.is_file():
        raise WorkbenchError("audio file not found", path=path)
    try:
        data, rate = sf.read(str(path), dtype="float32", always_2d=True)
    except (sf.LibsndfileError, RuntimeError, TypeError):
        data, rate = _read_audio_av(path)
    if data.shape[0] == 0:
        raise WorkbenchError("audio stream holds no samples", path=path)
    return (data.mean(axis=1) if mono else data), int(rate)


def _read_audio_av(path: Path) -> tuple[np.ndarray, int]:
    import av

    try:
        container = av.open(str(path))
    except (av.error.FFmpegError, OSError) as exc:
        raise WorkbenchError(f"not a readable audio file ({exc})", path=path) from None
    try:
        if not container.streams.audio:
            raise WorkbenchError("holds no audio stream", path=path)
        stream = container.streams.audio[0]
        rate = int(stream.codec_context.sample_rate or stream.rate)
        resampler = av.AudioResampler(format="flt", layout="mono", rate=rate)
        chunks = []
        try:
            for frame in container.decode(stream):
                for out in resampler.resample(frame):
                    chunks.append(out.to_ndarray().reshape(-1))
            for out in resampler.resample(None):
                chunks.append(out.to_ndarray().reshape(-1))
        except av.error.FFmpegError as exc:
            raise WorkbenchError(f"audio stream is damaged ({exc})", path=path) from None
    finally:
        container.close()
    data = np.concatenate(chunks) if chunks else np.zeros(0, np.float32)
    return data.astype(np.float32)[:, None], rate


def has_audio(path: str | Path) -> bool:
    """Whether a media file carries an audio stream (False for an unreadable file)."""
    import av

    try:
        with av.open(str(path)) as container:
            return bool(container.streams.audio)
    except (av.error.FFmpegError, OSError):
        return False


@dataclass(frozen=True)
class OffsetEstimate:
    """Delay between two recordings of the same sound.

    Attributes
    ----------
    lag_s : float
        ``t_reference - t_other``: how much later a sound occurs in the
        reference than in the other recording, in seconds (sub-sample, by a
        parabola through the correlation peak).
    frames : int
        `lag_s` in frames, rounded: the other camera's ``start_frame`` minus
        the reference's.
    score : float
        Normalised correlation at the peak (about 1 for the same signal, near 0
        for unrelated ones).
    """

    lag_s: float
    frames: int
    score: float


def estimate_lag(reference: np.ndarray, other: np.ndarray, rate: int, *, fps: float,
                 max_lag_s: float | None = None) -> OffsetEstimate:
    """Delay between two recordings of one sound, by cross-correlation.

    Parameters
    ----------
    reference, other : (n,) ndarray
        Mono samples at the same `rate`.
    rate : int
        Samples per second.
    fps : float
        Frame rate used to express the lag in frames.
    max_lag_s : float, optional
        Search only lags up to this magnitude.

    Returns
    -------
    OffsetEstimate
    """
    from scipy import signal

    a = np.asarray(reference, dtype=np.float64).ravel()
    b = np.asarray(other, dtype=np.float64).ravel()
    if a.size < 2 or b.size < 2:
        raise WorkbenchError("audio too short to estimate an offset")
    a = a - a.mean()
    b = b - b.mean()
    norm = math.sqrt(float(a @ a) * float(b @ b))
    if norm == 0:
        raise WorkbenchError("audio is silent: cannot estimate the offset; set it by hand")
    corr = signal.correlate(a, b, mode="full", method="fft") / norm
    lags = signal.correlation_lags(a.size, b.size, mode="full")
    if max_lag_s is not None:
        keep = np.abs(lags) <= max_lag_s * rate
        corr, lags = corr[keep], lags[keep]
    i = int(np.argmax(corr))
    shift = 0.0
    if 0 < i < corr.size - 1:
        y0, y1, y2 = corr[i - 1], corr[i], corr[i + 1]
        denom = y0 - 2 * y1 + y2
        if denom < 0:
            shift = 0.5 * (y0 - y2) / denom
    lag_s = (lags[i] + shift) / rate
    return OffsetEstimate(lag_s=float(lag_s), frames=int(round(lag_s * fps)), score=float(corr[i]))


def _resample(x: np.ndarray, rate: int, target: int) -> np.ndarray:
    if rate == target:
        return x
    from scipy import signal

    g = math.gcd(int(rate), int(target))
    return signal.resample_poly(x, target // g, rate // g).astype(np.float32)


# -- a session's media -------------------------------------------------------------
class StereoMedia:
    """Both cameras of a session, addressed by session frame.

    Parameters
    ----------
    session : Session
    cache_size : int
        Frames cached per camera for random access.

    Raises
    ------
    WorkbenchError
        When a video is unreadable, or the cameras' frame rates differ from
        each other or from the session's.
    """

    def __init__(self, session, *, cache_size: int = 32) -> None:
        self.session = session
        fields = None
        if getattr(session, "interlaced", False):
            fields = session.extra.get("field_order", "top") if isinstance(
                getattr(session, "extra", None), dict) else "top"
        self.readers: dict[str, VideoReader] = {
            view: VideoReader(cam.video, cache_size=cache_size, fields=fields)
            for view, cam in session.cameras.items()}
        check_frame_rates({v: r.info for v, r in self.readers.items()}, session.fps)

    @property
    def views(self) -> tuple[str, ...]:
        return tuple(self.readers)

    @property
    def fps(self) -> float:
        return float(self.session.fps)

    def start_frame(self, view: str) -> int:
        return int(self.session.cameras[view].start_frame)

    def video_index(self, view: str, frame: int) -> int | None:
        """Index in `view`'s file showing session `frame`; None outside its recording."""
        index = int(frame) - self.start_frame(view)
        return index if 0 <= index < self.readers[view].n_frames else None

    def frame_range(self, view: str | None = None) -> tuple[int, int]:
        """Half-open range of session frames recorded by `view` (by any camera when None)."""
        views = self.views if view is None else (view,)
        lo = min(self.start_frame(v) for v in views)
        hi = max(self.start_frame(v) + self.readers[v].n_frames for v in views)
        return lo, hi

    @property
    def n_frames(self) -> int:
        """Session frames 0 .. n_frames-1 cover every camera's recording."""
        return max(0, self.frame_range()[1])

    def frame(self, view: str, frame: int, *, gray: bool = False,
              format: str | None = None) -> np.ndarray | None:
        """`view`'s picture of session `frame`, or None if that camera did not record it.

        `gray` and `format` as in :meth:`VideoReader.frame`.
        """
        if view not in self.readers:
            raise WorkbenchError(f"'{view}' is not a view of this session "
                                 f"(views: {', '.join(self.views)})")
        index = self.video_index(view, frame)
        if index is None:
            _pixel_format(format, gray)
            return None
        return self.readers[view].frame(index, gray=gray, format=format)

    def frames(self, frame: int, *, gray: bool = False) -> dict[str, np.ndarray | None]:
        """Every view's picture of session `frame` (None for a camera that did not record it)."""
        return {view: self.frame(view, frame, gray=gray) for view in self.views}

    def iter_gray(self, view: str, start: int | None = None, stop: int | None = None, *,
                  prefetch: int = 0) -> Iterator[tuple[int, np.ndarray]]:
        """(session frame, grey picture) of `view` in order, over its recorded frames."""
        lo, hi = self.frame_range(view)
        start = lo if start is None else max(int(start), lo)
        stop = hi if stop is None else min(int(stop), hi)
        offset = self.start_frame(view)
        for index, gray in self.readers[view].iter_gray(start - offset, stop - offset,
                                                        prefetch=prefetch):
            yield index + offset, gray

    def audio(self) -> tuple[np.ndarray, int]:
        """The session's audio (mono samples, rate); WorkbenchError if it has none."""
        if self.session.audio is None:
            raise WorkbenchError("the session has no audio file", path=self.session.manifest_path)
        return read_audio(self.session.audio)

    def close(self) -> None:
        for reader in self.readers.values():
            reader.close()

    def __enter__(self) -> "StereoMedia":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def check_frame_rates(infos: dict[str, VideoInfo], fps: float | None = None) -> None:
    """Refuse cameras whose frame rates differ (from each other, or from `fps`).

    Raises
    ------
    WorkbenchError
        Naming the file whose rate differs.
    """
    items = list(infos.items())
    if not items:
        return
    ref_view, ref = items[0]
    for view, info in items[1:]:
        if abs(info.fps - ref.fps) > FPS_TOLERANCE * ref.fps:
            raise WorkbenchError(f"camera '{view}' runs at {info.fps:g} fps but camera "
                                 f"'{ref_view}' at {ref.fps:g} fps; convert them to one rate",
                                 path=info.path)
    if fps is not None and abs(ref.fps - fps) > FPS_TOLERANCE * fps:
        raise WorkbenchError(f"video runs at {ref.fps:g} fps but session.json says {fps:g}",
                             path=ref.path)


def estimate_start_frames(session, *, max_lag_s: float = 10.0,
                          rate: int = 8000) -> dict[str, OffsetEstimate]:
    """Estimate each camera's ``start_frame`` from the audio tracks inside the videos.

    With a session audio file, each camera's track is correlated with it (the
    session clock): ``start_frame = round(lag * fps)``. Without one, the first
    camera with sound is the reference and keeps its ``start_frame``.

    Parameters
    ----------
    session : Session
    max_lag_s : float
        Largest offset searched, in seconds.
    rate : int
        All tracks are resampled to this rate before correlating.

    Returns
    -------
    dict[str, OffsetEstimate]
        Per view with an audio track: its estimated ``start_frame`` in
        ``.frames`` and the lag and peak score.

    Raises
    ------
    WorkbenchError
        When fewer than two recordings carry sound.
    """
    tracks: dict[str, np.ndarray] = {}
    for view, cam in session.cameras.items():
        if has_audio(cam.video):
            x, r = read_audio(cam.video)
            tracks[view] = _resample(x, r, rate)
    reference: np.ndarray | None = None
    base = 0
    if session.audio is not None:
        x, r = read_audio(session.audio)
        reference = _resample(x, r, rate)
    elif tracks:
        first = next(iter(tracks))
        reference = tracks[first]
        base = int(session.cameras[first].start_frame)
    if reference is None or len(tracks) + (session.audio is not None) < 2:
        raise WorkbenchError("the cameras carry no audio track to compare; set start_frame "
                             "by hand (the GUI's timeline has a box per camera)",
                             path=session.manifest_path)
    out: dict[str, OffsetEstimate] = {}
    for view, x in tracks.items():
        est = estimate_lag(reference, x, rate, fps=session.fps, max_lag_s=max_lag_s)
        out[view] = OffsetEstimate(lag_s=est.lag_s, frames=est.frames + base, score=est.score)
    return out
