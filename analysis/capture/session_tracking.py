"""Tracking a whole session: both views side by side, identities from its labels.

Identities come from one labelled frame (``labels.json`` or the project's
labels); each view is tracked by :mod:`analysis.capture.tracking` in its own
thread. A person's corrections (``store.put_correction``) are never
overwritten: they are kept apart by the store and applied when tracks are
read, and here they anchor the tracker from their frame on.

Without labels the markers are identified automatically (R1..R15 from the
helmet geometry, the fiducials by their layout:
:func:`~analysis.capture.identify.identify_markers`), and identities that do
not move with the helmet are handed back to the fiducials.

Process-wide state that the GUI shares is left alone unless asked: each view's
thread keeps itself (and the decoder threads it starts) on its own CPUs, which
on Linux is the calling thread's affinity only, restored when it is done;
OpenCV's thread count is changed only with ``opencv_threads`` (the command
line's opt-in), and restored afterwards.
"""

from __future__ import annotations

import csv
import os
import threading
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analysis.capture import track_checkpoint
from analysis.capture.track_file import StoredTracks, TrackFile
from analysis.capture.track_passes import ViewRows, link_and_fill_rows
from analysis.capture.identify import (identify_session_settings, nonrigid_reference_points,
                                       relabel_fiducials)
from analysis.capture.tracking import (FILLED, MISSING, Tracks, TrackingSettings,
                                       detect_all, detection_region)
from analysis.errors import WorkbenchError
from analysis.markers import DOUBTFUL, FIDUCIALS
from analysis.progress import Progress
from analysis.session.files import atomic_text

def load_tracking_settings(store) -> TrackingSettings:
    """The settings saved in the project (``documents/settings/tracking``), else defaults."""
    data = store.get_document("settings", "tracking")
    return TrackingSettings() if data is None else TrackingSettings.from_dict(data)


def save_tracking_settings(store, settings: TrackingSettings) -> None:
    store.put_document("settings", "tracking", settings.to_dict())


def _first_positions(session, store, view: str, markers: tuple[str, ...], labels
                     ) -> tuple[int, np.ndarray]:
    frame = labels.frame.get(view)
    if frame is None or not labels.points.get(view):
        raise WorkbenchError(
            f"no labelled frame for view '{view}': place the markers once (labels.json or "
            f"the GUI) so the tracker knows which dot is which", path=session.labels_path)
    return int(frame), labels.array(view, markers)


def track_session(session, store, *, settings: TrackingSettings | None = None,
                  progress: Progress = None, views: Iterable[str] | None = None,
                  identify: bool = True, opencv_threads: int | None = None,
                  resume: bool = True, checkpoint_every: int = 500) -> dict[str, StoredTracks]:
    """Track every view of a session and store the automatic results.

    Parameters
    ----------
    session : Session
    store : ProjectStore
        Receives ``put_tracks(view, uv, flags, meta)`` per view, uv (float32:
        :data:`~analysis.capture.track_checkpoint.TRACK_DTYPE`) indexed by session
        frame (rows a camera did not record are NaN and ``missing``).
        Corrections already in the store are left alone and anchor the tracker.
    settings : TrackingSettings, optional
        Default: the project's saved settings, else the defaults.
    progress : callable, optional
        ``progress(done, total)`` over the frames of all views; returning
        False cancels (:class:`~analysis.errors.Cancelled`). A cancelled,
        failed or killed run keeps its work (:mod:`~analysis.capture.track_checkpoint`).
    views : iterable of str, optional
        Only these views.
    identify : bool
        Without labels (no ``labels.json``, none in the project), find the
        markers automatically (:func:`~analysis.capture.identify.identify_markers`) and
        store them as the project's labels (source ``"automatic"``) instead of refusing.
    opencv_threads : int, optional
        OpenCV's thread count while two or more views are tracked side by side,
        restored afterwards. It is process-wide state, so the default (None)
        leaves it alone, as a GUI sharing the process needs; the command line
        passes 1, so that OpenCV's worker threads do not compete with the views'.
    resume : bool
        Reuse the detections an interrupted run saved with the same settings, and
        decode only the frames after them (linking is redone over every frame, so
        corrections still win). False starts over.
    checkpoint_every : int
        Frames of detections saved per transaction while a view is tracked. When
        a run is interrupted (cancel, Ctrl-C, an error) its tracks so far are stored
        too, flagged ``partial`` in their meta (complete tracks of an earlier run
        are kept instead).

    Returns
    -------
    dict[str, StoredTracks]
        Per view, its stored tracks (:class:`~analysis.capture.track_file.StoredTracks`):
        read from the project when asked, whole (``.uv``, ``.flags``) or a stored chunk
        at a time (``.blocks()``); holding them holds nothing of the recording.

    Notes
    -----
    Memory: a view's detections are saved in chunks as they come and read back a chunk
    at a time (:class:`~analysis.capture.track_checkpoint.DotSpool`), and the views are
    linked one at a time. A view's tracks are written to a temporary file as they are
    linked (:class:`~analysis.capture.track_file.TrackFile`), and gap closing, the helmet
    checks and the fill read and write it a block of frames at a time
    (:func:`~analysis.capture.track_passes.link_and_fill_rows`); the one-view checks read
    a block of frames at a time from it (the appearance check too: its typical
    appearance's windows, then the odd positions,
    :func:`~analysis.capture.appearance.doubtful_looks_blocks`), the stereo check a block
    of frames at a time
    (:func:`~analysis.capture.stereo_blocks.check_stereo_blocks`, which fits the face
    relations to at most :data:`~analysis.capture.stereo_blocks.FIT_FRAMES` frames), and
    the store's write a chunk at a time
    (:meth:`~analysis.session.store.ProjectStore.put_track_rows`); the helmet identities'
    check of automatic identification reads a block of frames at a time too
    (:func:`~analysis.capture.identify.nonrigid_reference_points`). The allocator keeps
    one arena (:func:`~analysis.allocator.limit_arenas`: one per thread grew with the
    recording) and its freed memory is handed back (:func:`release_memory`). What is
    still held for the whole recording: lists of short gaps and of a face marker's runs,
    and the appearance check's windows (a few numbers each, every 3 seconds).
    """
    from analysis.allocator import limit_arenas
    from analysis.session.labels import load_labels
    from analysis.session.stereo import StereoMedia

    limit_arenas(1)
    s = settings if settings is not None else load_tracking_settings(store)
    s = gates_for_rate(s, session.fps)
    views = tuple(views) if views is not None else session.views
    markers = tuple(session.markers)
    col = {name: j for j, name in enumerate(markers)}
    reference3d = np.array([session.helmet.get(m, (np.nan,) * 3) for m in markers], dtype=float)
    labels = load_labels(session, store)
    # calibrated: the stereo check decides a face marker on the dot of a helmet point a
    # view never tracks, by depth; before calibration the one-view unlinking does
    never_held = not (len(session.views) == 2
                      and all(store.get_calibration(v) for v in session.views))
    automatic: dict[str, np.ndarray] = {}          # view -> head's lateral image direction
    if identify and not all(labels.points.get(v) for v in views):
        found = identify_session_settings(session, settings=s.detection)
        auto, laterals = found.labels, found.laterals
        if found.proposal is not None:
            # the settings lost the face's dots: those proposed from the helmet's scale are
            # tracked with, and kept in the project for the next runs and the window
            from dataclasses import replace
            s = replace(s, detection=found.settings)
            saved = settings if settings is not None else load_tracking_settings(store)
            save_tracking_settings(store, replace(saved, detection=found.settings))
            store.log("track", "detection settings proposed from the helmet's scale: "
                               + "; ".join(found.proposal.lines()))
        for v in views:
            if not labels.points.get(v) and auto.points.get(v):
                labels.points[v] = auto.points[v]
                labels.frame[v] = auto.frame[v]
                automatic[v] = laterals[v]
    # each view's tracks, in a temporary file once linked (deleted when closed or dropped)
    results: dict[str, TrackFile] = {}
    with StereoMedia(session) as media:
        n_total = media.n_frames
        firsts = {v: _first_positions(session, store, v, markers, labels) for v in views}
        ranges = {v: media.frame_range(v) for v in views}
        total = sum(hi - lo for lo, hi in ranges.values())
        for view in views:
            lo, hi = ranges[view]
            if not lo <= firsts[view][0] < hi:
                raise WorkbenchError(f"labelled frame {firsts[view][0]} was not recorded by "
                                     f"camera '{view}' (frames {lo}..{hi - 1})",
                                     path=session.labels_path)
        shared = _SharedProgress(progress, views, total)
        view_dets: dict[str, _FromFrame] = {}
        why: dict[str, str] = {}                    # view -> why it found no dot at all
        cpus = dict(zip(views, _cpu_groups(len(views))))
        linking = threading.Lock()

        def one_view(view: str) -> TrackFile:
            with _on_cpus(cpus[view]):
                return track_one(view)

        def track_one(view: str) -> TrackFile:
            lo, hi = ranges[view]
            label_frame, first = firsts[view]
            anchors: dict[int, dict[int, tuple[float, float]]] = {}
            for c in store.corrections(view):
                if c.marker in col and lo <= c.frame < hi:
                    anchors.setdefault(c.frame - lo, {})[col[c.marker]] = (c.u, c.v)
            det, key = detection_region(s, first, anchors, view)
            start = label_frame - lo
            fp = track_checkpoint.fingerprint(view, det.to_dict(), key, (lo, hi),
                                              session.cameras[view].video)
            # saved as they come, read back a chunk at a time: not held for the whole view
            dets = track_checkpoint.DotSpool(store, view, fp, every=checkpoint_every,
                                             resume=resume)
            if len(dets):
                store.log("track", f"view {view}: resumed after the {len(dets)} frames an "
                                   f"interrupted run detected")
                shared.for_view(view)(len(dets), total)
            frames = (g for _, g in media.iter_gray(view, lo + len(dets), hi,
                                                    prefetch=s.prefetch))
            try:
                detect_all(frames, det, view=key, progress=shared.for_view(view),
                           total=total, out=dets, on_batch=dets.checkpoint)
            except BaseException:
                track_checkpoint.keep_partial(
                    store, view, dets, first, s, start=start, anchors=anchors,
                    reference3d=reference3d, n_total=n_total, lo=lo,
                    meta={"markers": list(markers), "settings": s.to_dict(),
                          "label_frame": label_frame,
                          "start_frame": int(session.cameras[view].start_frame)})
                raise
            if len(dets) and dets.n_dots == 0:
                from analysis.capture.propose_settings import why_no_dots
                why[view] = why_no_dots(media.frame(view, label_frame, gray=True), det, view=key)
            # one view links at a time: the linker's tracks of the whole recording (180
            # bytes a frame for 20 markers) are then held for one view, not both
            with linking:
                return link_one(view, dets, first, start, anchors, label_frame, lo)

        def link_one(view, dets, first, start, anchors, label_frame, lo) -> TrackFile:
            # the tracks go to a file as they are linked, by session frame (NaN and missing
            # in the rows the camera did not record), and are read back a block or a few
            # markers at a time: no step holds a view's tracks over the whole recording
            table = TrackFile(n_total, len(markers), markers)
            rows = ViewRows(table, lo, len(dets))
            link_and_fill_rows(dets, first, s, rows, start=start, anchors=anchors,
                               reference3d=reference3d, never_held=never_held)
            if view in automatic:
                # an automatic identity that does not move with the helmet was a mouth dot
                # (the view's tracks read a block of frames at a time)
                wrong = nonrigid_reference_points(_ViewUV(rows), reference3d)
                if wrong.any():
                    first = relabel_fiducials(first, wrong, markers, automatic[view])
                    firsts[view] = (label_frame, first)
                    rows.clear()
                    link_and_fill_rows(dets, first, s, rows, start=start, anchors=anchors,
                                       reference3d=reference3d, never_held=never_held)
            dets.release()
            release_memory()
            view_dets[view] = _FromFrame(dets, lo)
            return table

        # the views are independent: track them side by side (decoding and OpenCV
        # release the interpreter lock), so a two-camera session uses two cores;
        # OpenCV's own worker threads would then only compete with the views' (the
        # caller may limit them: `opencv_threads`). Each view keeps to its own cores (its
        # decoder's threads, started from its thread, too), so its frames stay in that
        # core's cache.
        with _opencv_threads(opencv_threads if len(views) > 1 else None), \
                ThreadPoolExecutor(max_workers=max(1, len(views)),
                                   thread_name_prefix="track") as pool:
            futures = {view: pool.submit(one_view, view) for view in views}
            try:
                for view in views:
                    results[view] = futures[view].result()
            except BaseException:
                shared.cancel()
                raise
    # the closed readers still hold their videos' indexes (9 bytes a frame and view)
    media = None
    for view in automatic:
        frame, first = firsts[view]
        placed = {m: (float(p[0]), float(p[1])) for m, p in zip(markers, first)
                  if np.isfinite(p[0])}
        store.put_labels(view, frame, placed, source="automatic")
        store.log("track", f"view {view}: {len(placed)} markers identified automatically "
                           f"in frame {frame}")
    _refuse_empty(session, results, markers, why)
    stereo = _stereo_pass(session, store, results, view_dets)
    if stereo is None:
        _one_view_checks(results, view_dets, fps=session.fps)
    view_dets.clear()                # the detections are not needed past the checks
    release_memory()
    out: dict[str, StoredTracks] = {}
    for view, tr in results.items():
        count = _flag_counts(tr)
        rows = (lambda a, b, tr=tr: (tr.uv[a:b], tr.flags[a:b]))    # a chunk at a time
        store.put_track_rows(view, tr.n_frames, rows, meta={
            "markers": list(markers), "settings": s.to_dict(), "label_frame": firsts[view][0],
            "start_frame": int(session.cameras[view].start_frame),
            "observed": count["observed"], "filled": count["filled"],
            "doubtful": count["doubtful"], "stereo_checked": stereo is not None})
        track_checkpoint.clear(store, view)
        release_memory()
        store.log("track", f"view {view}: {count['observed']} marker-frames observed, "
                           f"{count['filled']} filled, {count['missing']} missing")
        out[view] = StoredTracks(store, view, markers, tr.n_frames)
        tr.close()
    return out


class _ViewUV:
    """The positions of a :class:`~analysis.capture.track_passes.ViewRows`, indexed as an
    ``(n, m, 2)`` array by a slice of rows and columns (read when indexed)."""

    def __init__(self, rows: ViewRows) -> None:
        self.rows = rows
        self.shape = (rows.n, rows.m, 2)

    def __getitem__(self, key) -> np.ndarray:
        rows, cols = (key + (slice(None),))[:2] if isinstance(key, tuple) else (key, slice(None))
        a, b, _ = rows.indices(self.rows.n)
        return self.rows.read(a, b, cols)[0]


def _row_blocks(tr, rows: int = 16384):
    """``(first row, uv, flags)`` of `tr`'s rows, `rows` at a time (Tracks, TrackFile)."""
    for a in range(0, tr.flags.shape[0], rows):
        yield a, tr.uv[a:a + rows], tr.flags[a:a + rows]


def _flag_counts(tr) -> dict[str, int]:
    """Observed, filled, doubtful and missing marker-frames of `tr`, read a block at a
    time."""
    count = dict.fromkeys(("observed", "filled", "doubtful", "missing"), 0)
    for _, _, flags in _row_blocks(tr):
        count["observed"] += int((flags & (MISSING | FILLED) == 0).sum())
        count["filled"] += int((flags & FILLED != 0).sum())
        count["doubtful"] += int((flags & DOUBTFUL != 0).sum())
        count["missing"] += int((flags & MISSING != 0).sum())
    return count


@dataclass
class TrackingSummary:
    """What a person should know of a session's tracks (:func:`tracking_summary`).

    Attributes
    ----------
    tracked_share : dict of float
        Per view, the share of P1..P4's marker-frames with a position (measured or filled),
        of those the camera can see, taken as the frames between each marker's first and
        last position (a marker hidden for good at an end is not counted).
    doubtful_runs : int
        Runs of consecutive doubtful frames of one marker in one view.
    doubtful : int
        Doubtful marker-frames.
    suspected_swaps : int
        Marker-frames where two markers of one view sit on one dot (within 1 px).
    stereo_checked : bool
        Whether the tracks were checked against each other (cameras calibrated).
    """

    tracked_share: dict
    doubtful_runs: int
    doubtful: int
    suspected_swaps: int
    stereo_checked: bool

    def lines(self) -> list[str]:
        """The summary as lines of text, the last one a warning when something is doubtful."""
        share = ", ".join(f"{v} {100 * x:.1f} %" for v, x in self.tracked_share.items())
        out = [f"tracked P1..P4: {share} of the frames between first and last sighting; "
               f"{self.doubtful} doubtful positions in {self.doubtful_runs} runs; "
               f"{self.suspected_swaps} suspected swaps"]
        worries = []
        if any(x < 0.99 for x in self.tracked_share.values()):
            worries.append("P1..P4 less than 99 % tracked")
        if self.doubtful_runs:
            worries.append(f"{self.doubtful_runs} doubtful runs (see the gaps list of the "
                           f"tracking panel)")
        if self.suspected_swaps:
            worries.append(f"{self.suspected_swaps} marker-frames where two markers share a dot")
        if not self.stereo_checked:
            out.append("identities checked in each view alone: calibrate, then track again to "
                       "check them against the other view")
        if worries:
            out.append("WARNING: " + "; ".join(worries) + ": check these before building "
                       "on the trajectories")
        return out


def tracking_summary(session, store) -> TrackingSummary | None:
    """Tracked share, doubtful runs and suspected swaps of the stored tracks (None: none).

    Parameters
    ----------
    session : Session
    store : ProjectStore
    """
    share: dict[str, float] = {}
    runs = doubtful = swaps = 0
    checked = True
    any_tracks = False
    for view in session.views:
        got = store.track_meta(view)
        if got is None:
            continue
        any_tracks = True
        names = list(got.get("markers", []))
        fid = [names.index(m) for m in FIDUCIALS if m in names]
        # the stored chunks one at a time: each fiducial's sightings (a marker's share is
        # its sightings over the frames from its first to its last), the doubtful runs'
        # starts (a run going on from the chunk before is not counted again), the swaps
        seen = np.zeros(len(fid), int)
        first = np.full(len(fid), -1)
        last = np.full(len(fid), -1)
        before = None
        for a, uv, flags in store.iter_tracks(view, corrected=True, dtype=np.float32):
            has = np.isfinite(uv[..., 0])[:, fid]
            seen += has.sum(axis=0)
            rows = np.arange(a, a + has.shape[0])[:, None]
            now_first = np.where(has, rows, np.iinfo(int).max).min(axis=0)
            first = np.where((first < 0) & has.any(axis=0), now_first, first)
            last = np.maximum(last, np.where(has, rows, -1).max(axis=0))
            doubt = (flags & DOUBTFUL) != 0
            doubtful += int(doubt.sum())
            prev = np.vstack([np.zeros((1, doubt.shape[1]), bool) if before is None
                              else before, doubt[:-1]])
            runs += int((doubt & ~prev).sum())
            before = doubt[-1:]
            swaps += _shared_dots(uv)
            del uv, flags, has, doubt, prev
        span = int(np.where(first >= 0, last - first + 1, 0).sum())
        share[view] = float(seen.sum() / span) if span else 0.0
        checked &= bool(got.get("stereo_checked", False))
    if not any_tracks:
        return None
    return TrackingSummary(tracked_share=share, doubtful_runs=runs, doubtful=doubtful,
                           suspected_swaps=swaps, stereo_checked=checked)


def _shared_dots(uv: np.ndarray, block: int = 1024) -> int:
    """Pairs of markers within 1 px of each other, summed over frames, `block` frames at a
    time (an hour's pairwise distances at once would be gigabytes)."""
    i, j = np.triu_indices(uv.shape[1], k=1)
    count = 0
    for a in range(0, uv.shape[0], block):
        part = uv[a:a + block]
        d = np.linalg.norm(part[:, i] - part[:, j], axis=-1)
        count += int((np.nan_to_num(d, nan=np.inf) < 1.0).sum())
    return count


def _refuse_empty(session, results: dict[str, Tracks], markers: Sequence[str],
                  why: dict[str, str] | None = None) -> None:
    """Raise when no view found any marker in any frame (nothing is stored then);
    `why` says per view why the detector found no dot (:func:`why_no_dots`)."""
    if not results or any(np.isfinite(uv[..., 0]).any()
                          for tr in results.values() for _, uv, _ in _row_blocks(tr)):
        return
    said = "".join(f" In {v}'s labelled frame: {w}." for v, w in (why or {}).items())
    raise WorkbenchError(
        f"tracking found none of the {len(markers)} markers in any frame of "
        f"{', '.join(results)} (never found: {', '.join(markers)}): the detector finds no dot "
        f"where the labels are.{said} Try: `visemes track --settings-from-labels` (settings "
        f"from the labelled dots), check the labelled frame in the window (View > Tracking), "
        f"lower --threshold or --min-contrast of `visemes track`, or label the "
        f"dots again", path=session.labels_path)


NOMINAL_FPS = 50.0
"""The frame rate the gate settings are given for."""


def gates_for_rate(settings: TrackingSettings, fps: float) -> TrackingSettings:
    """The settings with the gates widened by ``NOMINAL_FPS / fps`` below 50 frames/s.

    A lip moves twice as far between frames at 25 frames/s as at 50: the gates
    (``gate``, ``gate_growth``, ``max_gate``) are in pixels per frame at 50 frames/s.
    """
    factor = NOMINAL_FPS / float(fps)
    if factor <= 1.0:
        return settings
    from dataclasses import replace
    return replace(settings, gate=settings.gate * factor,
                   gate_growth=settings.gate_growth * factor,
                   max_gate=settings.max_gate * factor)


class _FromFrame:
    """A view's detections indexed by session frame (none before the camera's first)."""

    def __init__(self, dets, first: int) -> None:
        self.dets, self.first = dets, first

    def __len__(self) -> int:
        return self.first + len(self.dets)

    def __getitem__(self, frame: int) -> np.ndarray:
        if frame < self.first:
            return np.zeros((0, 2))
        return self.dets[frame - self.first]

    def looks(self, frame: int) -> np.ndarray:
        """The dots' appearance (:meth:`~analysis.capture.tracking.FrameDots.looks`)."""
        if frame < self.first:
            from analysis.capture.detect import LOOK_DTYPE
            return np.zeros(0, LOOK_DTYPE)
        return self.dets.looks(frame - self.first)


def _stereo_pass(session, store, results: dict[str, Tracks],
                 dets: dict[str, list[np.ndarray]]):
    """Once both views are calibrated, check them against each other
    (:func:`~analysis.capture.stereo_check.check_stereo`, a block of frames at a time:
    :func:`~analysis.capture.stereo_blocks.check_stereo_blocks`): re-link, re-find and flag
    ``doubtful`` in `results` in place. None (nothing done) before calibration."""
    from analysis.capture.cameras import Camera, CameraGroup
    from analysis.capture.stereo_blocks import check_stereo_blocks

    views = [v for v in session.views if v in results]
    cals = {v: store.get_calibration(v) for v in views}
    if len(views) != 2 or not all(cals.values()):
        return None
    group = CameraGroup([Camera.from_dict(v, cals[v]) for v in views])
    markers = results[views[0]].markers
    check = check_stereo_blocks({v: results[v].uv for v in views},
                                {v: results[v].flags for v in views}, group, markers,
                                session.helmet, fps=session.fps, dets=dets, residuals=False)
    for v in views:
        store.log("track", f"view {v}: stereo check re-found {check.refound[v]}, re-linked "
                           f"{check.relinked[v]}, {_flag_counts(results[v])['doubtful']} "
                           f"doubtful")
    return check


def _one_view_checks(results: dict[str, Tracks], dets: dict | None = None, *,
                     fps: float = 50.0) -> None:
    """Before calibration, flag ``doubtful`` in `results` in place what each view's tracks
    show alone (:func:`~analysis.capture.plausible.doubtful_in_one_view`), and, with the
    view's detections `dets`, positions whose dot does not look like their marker's
    (:func:`~analysis.capture.appearance.doubtful_looks_blocks`, over windows of seconds at
    `fps`), every check a block of frames at a time."""
    from analysis.capture.appearance import doubtful_looks_blocks
    from analysis.capture.plausible import doubtful_in_one_view

    for view, tr in results.items():
        if dets and view in dets:
            # the typical appearance's windows, then the odd positions, a block at a time
            for c0, odd in doubtful_looks_blocks(tr.uv, tr.flags, dets[view],
                                                 tr.markers or None, fps=fps):
                if odd.any():
                    own = tr.flags[c0:c0 + odd.shape[0]]
                    own[odd] |= DOUBTFUL
                    tr.flags[c0:c0 + odd.shape[0]] = own
                del odd
        # every check looks a few frames along a track, a fill's run whole: a block of
        # frames at a time (with the frames either side they look at) keeps their working
        # memory that of a block, whatever the recording's length
        for c0, c1, a0, a1 in _check_blocks(tr, max(4 * _CHECK_REACH,
                                                    _CHECK_CELLS // max(tr.flags.shape[1], 1))):
            flags = tr.flags[a0:a1]
            bad = doubtful_in_one_view(tr.uv[a0:a1], flags)[c0 - a0:c1 - a0]
            own = flags[c0 - a0:c1 - a0]
            own[bad] |= DOUBTFUL
            tr.flags[c0:c1] = own               # a copy when `tr` is a TrackFile
            del flags, bad, own


def _check_blocks(tr, rows: int):
    """``(c0, c1, a0, a1)``: blocks ``c0..c1 - 1`` of about `rows` frames of `tr`'s, each
    seen over frames ``a0..a1 - 1``: :data:`_CHECK_REACH` more either side, and more
    until each filled run across the block's edges (judged whole, with the observations
    at its ends) ends that far from the frames seen (the recording's start and end
    apart)."""
    from analysis.markers import FILLED

    n = tr.flags.shape[0]
    for c0 in range(0, n, rows):
        c1 = min(n, c0 + rows)
        a0, a1 = max(0, c0 - _CHECK_REACH), min(n, c1 + _CHECK_REACH)
        while True:
            grow = False
            if a0 > 0:
                filled = (tr.flags[a0:c0 + 1] & FILLED) != 0     # up to the first own row
                run = np.argmin(filled[::-1], axis=0)            # each column's run there
                run[filled.all(axis=0)] = filled.shape[0]
                grow |= bool((c0 - run + 1 - a0 < _CHECK_REACH).any())
            if a1 < n:
                filled = (tr.flags[c1 - 1:a1] & FILLED) != 0
                run = np.argmin(filled, axis=0)
                run[filled.all(axis=0)] = filled.shape[0]
                grow |= bool((a1 - (c1 - 1 + run) < _CHECK_REACH).any())
            if not grow:
                break
            a0, a1 = max(0, a0 - (c0 - a0)), min(n, a1 + (a1 - c1))
        yield c0, c1, a0, a1


_CHECK_REACH = 32
"""Frames along a track the one-view checks look at around a frame (besides a fill's run,
seen whole): the excursions' steps and returns (up to 8 frames on) over the median move of
9 frames, the sightings and gaps of a few frames."""

_CHECK_CELLS = 1 << 16
"""Frames times markers the one-view checks take in one call (:func:`_one_view_checks`),
besides the frames they look at on either side."""

def release_memory() -> None:
    """Hand the memory the C allocator keeps after large frees back to the system (glibc's
    ``malloc_trim``, :func:`analysis.allocator.trim`; nothing elsewhere): detection and
    linking free much in small pieces, which would otherwise stay in the process's resident
    memory until it ends."""
    from analysis.allocator import trim

    trim()


def _cpu_groups(n: int) -> list[set[int] | None]:
    """The CPUs this process may use, dealt into `n` disjoint groups.

    A list of None when there are fewer CPUs than groups, only one group, or
    no CPU affinity on this system.
    """
    getaffinity = getattr(os, "sched_getaffinity", None)
    cpus = sorted(getaffinity(0)) if getaffinity is not None else []
    if n < 2 or len(cpus) < n:
        return [None] * n
    return [set(cpus[i::n]) for i in range(n)]


@contextmanager
def _on_cpus(cpus: set[int] | None):
    """The calling thread (and the threads it starts) kept on `cpus` for the block.

    On Linux ``sched_setaffinity(0, ...)`` sets the calling thread's affinity
    only, so the rest of the process (a GUI's threads) is not affected; it is
    restored when the block ends.
    """
    before = None
    if cpus is not None:
        try:
            before = os.sched_getaffinity(0)
            os.sched_setaffinity(0, cpus)
        except OSError:  # not allowed here: run anywhere
            before = None
    try:
        yield
    finally:
        if before is not None:
            with suppress(OSError):
                os.sched_setaffinity(0, before)


@contextmanager
def _opencv_threads(n: int | None):
    """OpenCV's (process-wide) thread count set to `n` for the block, then restored.

    None leaves it alone: neither read nor written.
    """
    if n is None:
        yield
        return
    import cv2

    before = cv2.getNumThreads()
    cv2.setNumThreads(n)
    try:
        yield
    finally:
        cv2.setNumThreads(before)


class _SharedProgress:
    """One ``progress(done, total)`` over views tracked in parallel threads.

    Each view reports its own count; the caller's callback sees their sum,
    called under a lock. Once it returns False (or a view fails), every view's
    next report cancels.
    """

    def __init__(self, progress: Progress, views: Sequence[str], total: int) -> None:
        self.progress = progress
        self.total = total
        self.done = {v: 0 for v in views}
        self.cancelled = False
        self.lock = threading.Lock()

    def cancel(self) -> None:
        self.cancelled = True

    def for_view(self, view: str) -> Callable[[int, int], bool]:
        def report(done: int, total: int) -> bool:
            with self.lock:
                self.done[view] = done
                if not self.cancelled and self.progress is not None:
                    if self.progress(sum(self.done.values()), self.total) is False:
                        self.cancelled = True
                return not self.cancelled
        return report


def export_markers2d(session, store, out_dir: str | Path) -> list[Path]:
    """Write ``markers2d.csv`` (frame, time_s, view, marker, u, v) from the corrected tracks.

    One row per view, session frame and marker with a position (observed,
    filled or set by hand); missing positions are left out.

    Returns
    -------
    list of Path
        The file written, or an empty list when no view has tracks.
    """
    out_dir = Path(out_dir)
    rows: list[tuple] = []
    for view in session.views:
        got = store.get_tracks(view, corrected=True)
        if got is None:
            continue
        uv, _, meta = got
        names = list(meta.get("markers", session.markers))
        f, j = np.nonzero(np.isfinite(uv[..., 0]))
        for frame, k in zip(f.tolist(), j.tolist()):
            rows.append((frame, view, names[k], uv[frame, k, 0], uv[frame, k, 1]))
    if not rows:
        return []
    out_dir.mkdir(parents=True, exist_ok=True)
    rows.sort(key=lambda r: (r[0], session.views.index(r[1]), r[2]))
    path = out_dir / "markers2d.csv"
    with atomic_text(path, newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frame", "time_s", "view", "marker", "u", "v"])
        for frame, view, marker, u, v in rows:
            w.writerow([frame, f"{frame / session.fps:.6f}", view, marker, f"{u:.4f}", f"{v:.4f}"])
    return [path]
