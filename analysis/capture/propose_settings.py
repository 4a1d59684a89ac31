"""Detection settings proposed from labelled dots, and why a detection found nothing.

A person who has placed the markers in one frame has shown what a dot looks
like: its polarity, brightness above the surround, size and shape.
:func:`propose_detection_settings` measures the labelled dots and searches a
small grid of settings built from those measures for the one that finds every
labelled dot and the fewest other blobs near them. :func:`why_no_dots` says,
stage by stage, why a detection found nothing ("no region above the threshold
60; the image spans 93-140").
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any, Mapping

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from analysis.capture.detect import (DetectionSettings, detect_dots, measure_blobs,
                                     threshold_stages, too_small)
from analysis.errors import WorkbenchError


@dataclass
class DotMeasures:
    """What the labelled dots of one view look like (:func:`measure_labelled_dots`).

    Attributes
    ----------
    points : (n, 2) ndarray
        The labelled positions (u, v).
    contrast : (n,) ndarray
        Peak (dots bright; inverted first when `dark`) minus the ring median around the dot.
    area : (n,) ndarray
        Pixels above half the way from the surround to the peak, connected to the peak.
    dark : bool
        The dots are darker than their surround (most of them).
    """

    points: np.ndarray
    contrast: np.ndarray
    area: np.ndarray
    dark: bool


@dataclass
class SettingsProposal:
    """The result of :func:`propose_detection_settings`.

    Attributes
    ----------
    settings : DetectionSettings
    found : dict
        ``{view: labelled dots found (within `tolerance` px)}``.
    labelled : dict
        ``{view: labelled dots}``.
    extra : dict
        ``{view: dots found that no label names, inside the labels' region}``.
    tried : int
        Settings tried.
    frames : dict
        ``{view: session frame of its labels}`` (:func:`propose_session_settings`; empty
        when the images were given).
    before_found, before_extra : dict
        `found` and `extra` under the settings the proposal started from (`base`).
    """

    settings: DetectionSettings
    found: dict[str, int] = field(default_factory=dict)
    labelled: dict[str, int] = field(default_factory=dict)
    extra: dict[str, int] = field(default_factory=dict)
    tried: int = 0
    frames: dict[str, int] = field(default_factory=dict)
    before_found: dict[str, int] = field(default_factory=dict)
    before_extra: dict[str, int] = field(default_factory=dict)

    def lines(self) -> list[str]:
        """The report, one line per view and one for the settings."""
        s = self.settings
        out = [f"{v}: {self.found[v]} of {self.labelled[v]} labelled dots found, "
               f"{self.extra[v]} other dots near them"
               + (f" (before: {self.before_found[v]} found, {self.before_extra[v]} other)"
                  if v in self.before_found else "") for v in self.labelled]
        out.append(f"settings: {'dark dots (inverted), ' if s.invert else ''}box background "
                   f"radius {s.background_radius} px, threshold {s.threshold:g}, min contrast "
                   f"{s.min_contrast:g}, area {s.min_area:g}-{s.max_area:g} px, dilate/erode "
                   f"{s.dilate}/{s.erode}, min fill {s.min_fill:g}, max eccentricity "
                   f"{s.max_eccentricity:g} ({self.tried} settings tried)")
        return out


def _gray(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    if image.dtype != np.uint8:
        image = np.clip(image, 0, 255).astype(np.uint8)
    return image


def _disc_stats(gray: np.ndarray, points: np.ndarray, r_in: float, r_ring: tuple[float, float]
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per point: the largest and smallest grey level within `r_in`, and the ring median."""
    h, w = gray.shape
    half = int(np.ceil(r_ring[1]))
    offs = np.arange(-half, half + 1)
    iu = np.rint(points[:, 0]).astype(int)
    iv = np.rint(points[:, 1]).astype(int)
    rows = np.clip(iv[:, None] + offs, 0, h - 1)
    cols = np.clip(iu[:, None] + offs, 0, w - 1)
    patch = gray[rows[:, :, None], cols[:, None, :]].astype(float)
    d2 = offs[:, None] ** 2 + offs[None, :] ** 2
    inner = d2 <= r_in ** 2
    ring = (d2 > r_ring[0] ** 2) & (d2 <= r_ring[1] ** 2)
    flat = patch.reshape(len(points), -1)
    return (flat[:, inner.ravel()].max(axis=1), flat[:, inner.ravel()].min(axis=1),
            np.median(flat[:, ring.ravel()], axis=1))


def measure_labelled_dots(gray: np.ndarray, points: np.ndarray, *, max_radius: int = 15
                          ) -> DotMeasures:
    """Polarity, contrast and area of labelled dots in one image.

    Parameters
    ----------
    gray : (h, w) ndarray
    points : (n, 2) ndarray
        Labelled (u, v) positions (NaN rows are dropped).
    max_radius : int
        Largest dot radius looked for, pixels.

    Returns
    -------
    DotMeasures
    """
    gray = _gray(gray)
    pts = np.asarray(points, float).reshape(-1, 2)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if pts.shape[0] == 0:
        raise WorkbenchError("no labelled dot to measure")
    # the polarity and the size from rings growing out to max_radius: the surround is
    # the first ring whose median stops changing
    hi, lo, ring = _disc_stats(gray, pts, 1.5, (max_radius - 2.0, float(max_radius)))
    dark = bool(np.median(ring - lo) > np.median(hi - ring))
    base = 255 - gray if dark else gray
    peak, _, bg = _disc_stats(base, pts, 1.5, (max_radius - 2.0, float(max_radius)))
    half = bg + 0.5 * (peak - bg)
    size = 2 * max_radius + 1
    offs = np.arange(-max_radius, max_radius + 1)
    h, w = base.shape
    iu = np.rint(pts[:, 0]).astype(int)
    iv = np.rint(pts[:, 1]).astype(int)
    rows = np.clip(iv[:, None] + offs, 0, h - 1)
    cols = np.clip(iu[:, None] + offs, 0, w - 1)
    patches = base[rows[:, :, None], cols[:, None, :]] > half[:, None, None]
    areas = np.zeros(len(pts))
    for k in range(len(pts)):                    # one small patch per labelled dot
        mask = patches[k].astype(np.uint8)
        n, lab = cv2.connectedComponents(mask, connectivity=8)
        centre = lab[max_radius - 1:max_radius + 2, max_radius - 1:max_radius + 2]
        ids = centre[centre > 0]
        if ids.size:
            areas[k] = np.count_nonzero(lab == np.bincount(ids).argmax())
    areas = np.minimum(areas, size * size)
    # the contrast the detector measures: the peak over a ring just outside the dot
    r = np.sqrt(np.maximum(areas, 1) / np.pi)
    r_dot = float(np.median(r))
    p2, _, bg2 = _disc_stats(base, pts, max(1.5, r_dot), (r_dot + 1.5, r_dot + 3.5))
    return DotMeasures(points=pts, contrast=p2 - bg2, area=areas, dark=dark)


def _match(found: np.ndarray, labelled: np.ndarray, tol: float) -> int:
    """Labelled points with a found dot within `tol` (one dot each)."""
    if found.shape[0] == 0 or labelled.shape[0] == 0:
        return 0
    d = np.linalg.norm(labelled[:, None] - found[None], axis=2)
    cost = np.where(d <= tol, d, 1e6)
    r, c = linear_sum_assignment(cost)
    return int((cost[r, c] < 1e6).sum())


def _in_region(points: np.ndarray, labelled: np.ndarray, margin: float) -> np.ndarray:
    lo = labelled.min(axis=0) - margin
    hi = labelled.max(axis=0) + margin
    return np.all((points >= lo) & (points <= hi), axis=1)


def propose_detection_settings(gray_frames_by_view: Mapping[str, np.ndarray],
                               labels: Mapping[str, Mapping[str, tuple[float, float]]], *,
                               base: DetectionSettings | None = None, tolerance: float = 2.0,
                               margin: float = 40.0) -> tuple[DetectionSettings, SettingsProposal]:
    """Detection settings under which the labelled dots are found, and little else.

    The labelled dots of each view are measured (:func:`measure_labelled_dots`): their
    polarity sets `invert`, their size the background radius, the area limits and the
    morphology, their contrast the threshold and `min_contrast`. A small grid around
    those values (threshold and contrast as shares of the weakest dots', shape limits)
    is tried with :func:`~analysis.capture.detect.detect_dots` on every view; the
    settings finding the most labelled dots, then the fewest other dots inside the
    labels' bounding box grown by `margin`, are proposed.

    Parameters
    ----------
    gray_frames_by_view : mapping
        ``{view: (h, w) image}``: the labelled frame of each view.
    labels : mapping
        ``{view: {marker: (u, v)}}`` (NaN positions are ignored). A view without
        labels is left out.
    base : DetectionSettings, optional
        Settings kept where the proposal has nothing to say (regions of interest,
        centroid options); default the defaults.
    tolerance : float
        A labelled dot counts as found with a detection within this many pixels.
    margin : float
        Pixels around the labels' bounding box in which other dots are counted.

    Returns
    -------
    settings : DetectionSettings
    report : SettingsProposal

    Raises
    ------
    WorkbenchError
        When no view has both a frame and labels.
    """
    base = base or DetectionSettings()
    views = [v for v in gray_frames_by_view if labels.get(v)]
    if not views:
        raise WorkbenchError("no labelled frame to propose detection settings from: place "
                             "the markers in one frame first")
    grays = {v: _gray(gray_frames_by_view[v]) for v in views}
    pts = {v: np.array([p for p in labels[v].values()], float).reshape(-1, 2) for v in views}
    pts = {v: p[np.isfinite(p).all(axis=1)] for v, p in pts.items()}
    meas = {v: measure_labelled_dots(grays[v], pts[v]) for v in views}
    dark = sum(m.dark for m in meas.values()) * 2 > len(views)
    contrast = np.concatenate([m.contrast for m in meas.values()])
    area = np.concatenate([m.area for m in meas.values()])
    area = area[area > 0] if (area > 0).any() else np.array([12.0])
    weak = max(float(np.percentile(contrast, 5)), 2.0)
    a_lo, a_hi = float(np.percentile(area, 5)), float(np.percentile(area, 95))
    r_hi = np.sqrt(a_hi / np.pi)
    small = a_lo < 15
    morph = 0 if small else 1
    candidates = []
    for share in (0.3, 0.45, 0.6):
        for c_share in (0.4, 0.7):
            for fill, ecc in ((0.8, 0.95), (0.6, 0.98)):
                candidates.append(replace(
                    base, invert=dark, enhance="none", background="box",
                    background_radius=int(max(4, np.ceil(2 * r_hi + 2))),
                    threshold_mode="fixed", threshold=round(max(1.0, share * weak), 1),
                    min_contrast=round(c_share * weak, 1), min_peak=0.0,
                    dilate=morph, erode=morph, min_area=float(max(1, np.floor(0.4 * a_lo))),
                    max_area=float(np.ceil(3 * a_hi + 10)), min_fill=fill,
                    max_eccentricity=ecc, min_circularity=0.0, rois={}))
    def score(settings: DetectionSettings) -> tuple[dict[str, int], dict[str, int]]:
        found, extra = {}, {}
        for v in views:
            got = detect_dots(grays[v], settings, view=v).centroids
            found[v] = _match(got, pts[v], tolerance)
            near = got[_in_region(got, pts[v], margin)]
            extra[v] = max(0, near.shape[0] - found[v])
        return found, extra

    best = None
    for cand in candidates:
        found, extra = score(cand)
        key = (sum(found.values()), -sum(extra.values()))
        if best is None or key > best[0]:
            best = (key, cand, found, extra)
    _, chosen, found, extra = best
    chosen = replace(chosen, rois=dict(base.rois))
    before_found, before_extra = score(base)
    report = SettingsProposal(settings=chosen, found=found,
                              labelled={v: int(pts[v].shape[0]) for v in views}, extra=extra,
                              tried=len(candidates), before_found=before_found,
                              before_extra=before_extra)
    return chosen, report


@dataclass(frozen=True)
class SettingChange:
    """One setting a proposal changes (:func:`changed_settings`).

    Attributes
    ----------
    name : str
        The field (``"threshold"``), as files and the command line name it.
    label : str
        Its label with the unit, ``"threshold (grey levels)"``.
    old, new
        The values before and after.
    """

    name: str
    label: str
    old: Any
    new: Any

    def text(self) -> str:
        """``"threshold (grey levels): 60 -> 8.4"``."""
        return f"{self.label}: {_value(self.old)} -> {_value(self.new)}"


def _value(x: Any) -> str:
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:g}"
    return str(x)


def changed_settings(old: DetectionSettings, new: DetectionSettings) -> list[SettingChange]:
    """The fields `new` changes from `old`, in the dataclass's order.

    Examples
    --------
    >>> [c.text() for c in changed_settings(DetectionSettings(),
    ...                                     DetectionSettings(threshold=8.5, invert=True))]
    ['dark dots (invert): no -> yes', 'threshold (grey levels): 60 -> 8.5']
    """
    out = []
    for f in fields(new):
        a, b = getattr(old, f.name), getattr(new, f.name)
        if a != b:
            label = f.metadata.get("label") or f.name.replace("_", " ")
            unit = f.metadata.get("unit")
            out.append(SettingChange(f.name, f"{label} ({unit})" if unit else label, a, b))
    return out


def why_no_dots(gray: np.ndarray, settings: DetectionSettings | None = None, *,
                view: str | None = None) -> str:
    """Why :func:`~analysis.capture.detect.detect_dots` finds nothing (or few dots).

    Follows the detection stage by stage and names the first one that leaves
    nothing: the threshold (with the grey levels the image spans before and after
    the background removal), the area, shape or border limits, or the contrast.
    Where some dots are found, how many and what pruned the other regions.

    Returns
    -------
    str
        One sentence, e.g. ``"no region above the threshold 60; the image spans
        93-140 (after background removal 0-21)"`` or ``"1 dot found; of the 13 regions
        above the threshold 60: 12 smaller than 12 px; the image spans 0-255"``.
    """
    s = settings or DetectionSettings()
    st = threshold_stages(_gray(gray), s, view=view)
    found = len(st.dots)
    g, flat = st.gray, st.background_removed
    span = f"the image spans {int(g.min())}-{int(g.max())}"
    if s.background != "none" and s.background_radius:
        span += f" (after background removal {int(flat.min())}-{int(flat.max())})"
    hint = ("; the dots may be dark: try invert" if not s.invert and not found and
            np.median(g) - g.min() > 2 * (g.max() - np.median(g)) else "")
    level = st.level
    if not np.count_nonzero(st.binary):
        what = f"threshold {level:g}" if np.isfinite(level) else \
            f"local threshold (block mean + {s.threshold:g})"
        return f"no region above the {what}; {span}{hint}"
    blobs = measure_blobs([st.eroded], [flat])
    if blobs.area.size == 0:
        return (f"the regions above the threshold {level:g} vanished in the erosion "
                f"(radius {s.erode}); {span}")
    n = blobs.area.size
    reasons = [(np.count_nonzero(too_small(blobs.area, blobs.eccentricity, s.min_area)),
                f"smaller than {s.min_area:g} px"),
               (np.count_nonzero(blobs.area > s.max_area), f"larger than {s.max_area:g} px"),
               (np.count_nonzero((blobs.eccentricity > s.max_eccentricity)
                                 | (blobs.fill < s.min_fill)
                                 | (blobs.circularity < s.min_circularity)),
                "not round enough (eccentricity, fill, circularity)"),
               (np.count_nonzero(blobs.border) if s.reject_border else 0, "on the border")]
    said = ", ".join(f"{k} {why}" for k, why in reasons if k)
    if found:
        # a few dots found, the others pruned: say by what (a rig too far for the least area)
        dots = f"{found} dot{'s' if found != 1 else ''} found"
        return f"{dots}; of the {n} regions above the threshold {level:g}: {said}; {span}" \
            if said and found < n else dots
    if said:
        return f"{n} regions above the threshold {level:g}, none kept: {said}; {span}{hint}"
    return (f"{n} regions above the threshold {level:g}, none with a contrast of "
            f"{s.min_contrast:g} over its surround; {span}{hint}")


def propose_session_settings(session, store=None, *, base: DetectionSettings | None = None
                             ) -> tuple[DetectionSettings, SettingsProposal]:
    """:func:`propose_detection_settings` from a session's labelled frames.

    The labels are the project's where a view has any, else ``labels.json``
    (:func:`~analysis.session.labels.load_labels`); each view's labelled frame is read
    from its video.

    Raises
    ------
    WorkbenchError
        When no view has labels (naming where they would be), or a labelled frame was
        not recorded by its camera.
    """
    from analysis.session.labels import load_labels
    from analysis.session.stereo import StereoMedia

    labels = load_labels(session, store)
    views = [v for v in session.views if labels.points.get(v)]
    if not views:
        where = "labels.json" if session.labels_path.is_file() else \
            "the project (the window's Label step)"
        raise WorkbenchError(f"no labelled dots to propose detection settings from: place the "
                             f"markers in one frame ({where}) first", path=session.folder)
    frames = {}
    with StereoMedia(session) as media:
        for v in views:
            gray = media.frame(v, int(labels.frame[v]), gray=True)
            if gray is None:
                raise WorkbenchError(f"labelled frame {labels.frame[v]} was not recorded by "
                                     f"camera '{v}'", path=session.labels_path)
            frames[v] = gray
    settings, report = propose_detection_settings(frames, {v: labels.points[v] for v in views},
                                                  base=base)
    report.frames = {v: int(labels.frame[v]) for v in views}
    return settings, report
