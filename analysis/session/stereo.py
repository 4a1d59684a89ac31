"""A session's cameras together, addressed by session frame, and their synchronisation.

Camera ``c`` shows session frame ``k`` at its own index ``k - start_frame[c]``
(``docs/formats.md``); :func:`estimate_start_frames` finds the start frames
from the sound each camera recorded.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from analysis.errors import WorkbenchError
from analysis.session.audio import (OffsetEstimate, estimate_lag, has_audio, read_audio,
                                    resample)
from analysis.session.video import VideoInfo, VideoReader, pixel_format

FPS_TOLERANCE = 1e-3
"""Relative difference of frame rates treated as equal."""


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
        if not views:                          # no video: the length session.json gives
            return 0, int(self.session.extra.get("n_frames", 0))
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
            pixel_format(format, gray)
            return None
        return self.readers[view].frame(index, gray=gray, format=format)

    def ready_frames(self, frame: int, *, format: str | None = None
                     ) -> dict[str, np.ndarray | None] | None:
        """Every view's picture of session `frame` if each is decoded already (None for a
        camera that did not record it), else None: never decodes, never waits."""
        out: dict[str, np.ndarray | None] = {}
        for view, reader in self.readers.items():
            index = self.video_index(view, frame)
            if index is not None:
                picture = reader.peek(index, format=format)
                if picture is None:
                    return None
                out[view] = picture
            else:
                out[view] = None
        return out

    def decode_ahead(self, frames, *, format: str | None = None, ready=None) -> None:
        """Decode session `frames` (in that order) in each reader's background thread
        (:meth:`VideoReader.decode_ahead`); ``ready(view, frame)`` as each picture is there."""
        frames = list(frames)
        for view, reader in self.readers.items():
            start = self.start_frame(view)
            indices = [f - start for f in frames if self.video_index(view, f) is not None]
            if indices:
                reader.decode_ahead(indices, format=format, ready=None if ready is None else
                                    (lambda i, v=view, s=start: ready(v, i + s)))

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
            tracks[view] = resample(x, r, rate)
    reference: np.ndarray | None = None
    base = 0
    if session.audio is not None:
        x, r = read_audio(session.audio)
        reference = resample(x, r, rate)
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
