"""Marker detection by thresholding and morphology (Section 3.3 of the paper).

The chain: colour to grey, contrast enhancement, optional background removal,
level threshold (fixed or automatic), dilation, erosion, pruning of blobs
that are not dots (area, shape, brightness, contrast), and intensity-weighted
sub-pixel centroids. Each stage is a function of arrays with keyword-only
options (:func:`enhance_contrast`, :func:`remove_background`, :func:`threshold`,
:func:`clean`, :func:`measure_blobs`, :func:`prune`, :func:`centroid_weights`,
:func:`centroid_radii`, :func:`refine_centroids`); :func:`detect_dots` and
:func:`detect_batch` call them with the fields of a :class:`DetectionSettings`.

Coordinates are (u, v) = (x, y) pixels with pixel centres at integer
coordinates, as in OpenCV.
"""

from __future__ import annotations

import functools
import threading
from dataclasses import asdict, dataclass, fields, replace
from collections.abc import Sequence
from typing import Any, Literal, get_args

import cv2
import numpy as np

from analysis.errors import WorkbenchError
from analysis.settings import setting, validate

Enhance = Literal["none", "stretch", "clahe"]
ThresholdMode = Literal["fixed", "otsu", "triangle", "local"]
Background = Literal["none", "tophat", "box"]
ENHANCE_MODES = get_args(Enhance)
THRESHOLD_MODES = get_args(ThresholdMode)
BACKGROUND_MODES = get_args(Background)


@dataclass(frozen=True)
class DetectionSettings:
    """Every parameter of the detection chain.

    Attributes
    ----------
    invert : bool
        Dark dots on a light background: invert the grey image first.
    enhance : {"none", "stretch", "clahe"}
        Contrast enhancement: a linear stretch between two percentiles, or
        CLAHE (contrast-limited adaptive histogram equalisation).
    stretch_low, stretch_high : float
        Percentiles mapped to 0 and 255 by the linear stretch.
    clahe_clip : float
        CLAHE clip limit.
    clahe_tile : int
        CLAHE tiles per side.
    background : {"none", "tophat", "box"}
        Remove structures larger than dots before thresholding: a white
        top-hat with a disc of `background_radius`, or the grey level minus
        its box mean over about ``2 * background_radius + 1`` pixels (taken on
        the image reduced 2-5 times for boxes of 15 pixels and more: :func:`box_mean`).
    background_radius : int
        Pixels; larger than the largest dot radius.
    threshold_mode : {"fixed", "otsu", "triangle", "local"}
        Level threshold: `threshold` as given, Otsu's or the triangle method
        on the (background-removed) image, or a local mean threshold over
        `local_block` pixels minus `threshold`.
    threshold : float
        Grey level of the fixed threshold (or the offset of the local one).
    local_block : int
        Odd window size of the local threshold.
    min_threshold : float
        Automatic thresholds never go below this level.
    dilate, erode : int
        Radii of the disc structuring elements (0: skip), applied in that order.
    min_area, max_area : float
        Pixel area of a kept blob (after the morphology); `min_area` its area face-on
        (:func:`too_small`: an eccentric blob's area over its axis ratio).
    max_eccentricity : float
        Eccentricity (0 circle, 1 line) of the blob's moment ellipse.
    min_fill : float
        Blob area over the area of its moment ellipse (about 1 for a disc or
        an ellipse, less for rings, crosses and clusters).
    min_circularity : float
        Share of the blob's pixels inside the circle of equal area centred on
        its centroid: 1 for a disc, about 0.91 for a square, less for
        ellipses and irregular shapes.
    min_peak : float
        Least peak grey level of a blob (in the grey image, inverted if `invert`).
    min_contrast : float
        Least difference between a blob's peak and its local background.
    reject_border : bool
        Drop blobs touching the image (or region of interest) border.
    centroid_radius : float
        Radius of the window of the intensity-weighted centroid; 0 sets it
        from each blob's area (``radius_scale * sqrt(area / pi) + radius_pad``).
    radius_scale, radius_pad : float
        See `centroid_radius`.
    centroid_iterations : int
        Re-centring passes of the centroid window.
    centroid_level : float
        Weights are grey levels above ``background + centroid_level * (peak -
        background)`` (see :func:`refine_centroids`); 0 uses every level above
        the local background.
    centroid_smooth : float
        Gaussian sigma (pixels) applied to the centroid weights (0: none);
        with `centroid_background` this is a band-pass as in Crocker & Grier.
    centroid_background : int
        When > 0, the centroid weights are the grey levels minus their box
        mean over ``2 * centroid_background + 1`` pixels (clipped at 0).
    centroid_harmonics : int
        When > 0, each dot's background is not one level but each pixel's own:
        a Fourier series in the direction around the dot of this order, fitted
        to the ring; the weights are then the pixel's coverage of the dot,
        ``(grey - background) / (peak - background)``, above `centroid_level`,
        so that what lies around the dot (a shading gradient, a bar under it, the
        dark mouth beside a lip) does not pull the centre. 0: one ring median.
        Order 1 (the default) takes the held-back scenes' centroid RMS from 0.106 to
        0.072 px for about 6 % more tracking instructions.
    rois : dict
        ``{view: (x, y, width, height)}``: region of interest per view.

    Examples
    --------
    >>> s = DetectionSettings(threshold=90, max_area=300)
    >>> s.threshold
    90
    """

    invert: bool = setting(False, label="dark dots (invert)")
    enhance: Enhance = setting("none", label="contrast enhancement")
    stretch_low: float = setting(1.0, low=0, high=100, unit="%", label="stretch low percentile")
    stretch_high: float = setting(99.9, low=0, high=100, unit="%",
                                  label="stretch high percentile")
    clahe_clip: float = setting(2.0, low=0, label="CLAHE clip limit")
    clahe_tile: int = setting(8, low=0, label="CLAHE tiles per side")
    background: Background = setting("box", label="background removal")
    background_radius: int = setting(10, low=0, unit="px", label="background radius")
    threshold_mode: ThresholdMode = setting("fixed", label="threshold mode")
    threshold: float = setting(60.0, low=-255, high=255, unit="grey levels", label="threshold")
    local_block: int = setting(31, low=0, unit="px", label="local block")
    min_threshold: float = setting(10.0, low=0, high=255, unit="grey levels",
                                   label="min auto threshold")
    dilate: int = setting(1, low=0, unit="px", label="dilation radius")
    erode: int = setting(1, low=0, unit="px", label="erosion radius")
    min_area: float = setting(12.0, low=0, unit="px", label="min area")
    max_area: float = setting(400.0, low=0, unit="px", label="max area")
    max_eccentricity: float = setting(0.95, low=0, high=1, label="max eccentricity")
    min_fill: float = setting(0.8, low=0, label="min fill")
    min_circularity: float = setting(0.0, low=0, high=1, label="min circularity")
    min_peak: float = setting(0.0, low=0, high=255, unit="grey levels", label="min peak")
    min_contrast: float = setting(80.0, low=-255, high=255, unit="grey levels",
                                  label="min contrast")
    reject_border: bool = setting(True, label="reject border blobs")
    centroid_radius: float = setting(0.0, low=0, unit="px", label="centroid radius")
    radius_scale: float = setting(1.2, low=0, label="centroid radius scale")
    radius_pad: float = setting(1.5, unit="px", label="centroid radius pad")
    centroid_iterations: int = setting(1, low=0, label="centroid iterations")
    centroid_level: float = setting(0.5, low=0, high=1, label="centroid level")
    centroid_smooth: float = setting(0.0, low=0, unit="px", label="centroid smoothing sigma")
    centroid_background: int = setting(0, low=0, unit="px", label="centroid background radius")
    centroid_harmonics: int = setting(1, low=0, high=6, label="centroid background harmonics")
    rois: dict = setting(factory=dict, label="regions of interest")

    def __post_init__(self) -> None:
        validate(self, "detection setting")
        if self.min_area > self.max_area:
            raise WorkbenchError(f"detection setting 'min_area' ({self.min_area}) exceeds "
                                 f"'max_area' ({self.max_area})")
        if self.threshold_mode == "local" and self.local_block % 2 == 0:
            raise WorkbenchError(f"detection setting 'local_block' must be odd, "
                                 f"got {self.local_block}")
        for view, roi in self.rois.items():
            if len(roi) != 4 or roi[2] <= 0 or roi[3] <= 0:
                raise WorkbenchError(f"region of interest of view '{view}' must be "
                                     f"(x, y, width, height) with a positive size, got {roi!r}")

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["rois"] = {k: list(map(int, v)) for k, v in self.rois.items()}
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "DetectionSettings":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise WorkbenchError(f"unknown detection setting '{unknown[0]}'")
        data = dict(data)
        if "rois" in data:
            data["rois"] = {k: tuple(int(x) for x in v) for k, v in data["rois"].items()}
        return cls(**data)

    def updated(self, **changes: Any) -> "DetectionSettings":
        """A copy with some fields changed (validated)."""
        return replace(self, **changes)


@dataclass
class Dots:
    """Dots found in one image.

    Attributes
    ----------
    centroids : (n, 2) float ndarray
        Intensity-weighted sub-pixel centres (u, v).
    area : (n,) ndarray
        Blob pixel area after the morphology.
    mean, peak : (n,) ndarray
        Mean and largest grey level over the blob.
    contrast : (n,) ndarray
        Peak minus the local background (median of a ring around the dot).
    eccentricity : (n,) ndarray
        Of the blob's moment ellipse (0 for a circle).
    fill : (n,) ndarray
        Blob area over its moment ellipse's area.
    circularity : (n,) ndarray
        Share of the blob's pixels within its equal-area circle.
    """

    centroids: np.ndarray
    area: np.ndarray
    mean: np.ndarray
    peak: np.ndarray
    contrast: np.ndarray
    eccentricity: np.ndarray
    fill: np.ndarray
    circularity: np.ndarray

    def __len__(self) -> int:
        return int(self.centroids.shape[0])

    @classmethod
    def empty(cls) -> "Dots":
        z = np.zeros(0)
        return cls(np.zeros((0, 2)), z, z, z, z, z, z, z)

    def subset(self, keep: np.ndarray) -> "Dots":
        return Dots(*(getattr(self, f.name)[keep] for f in fields(self)))

    def looks(self) -> np.ndarray:
        """Each dot's appearance as a compact record (:data:`LOOK_DTYPE`, 4 bytes a dot).

        Area, contrast and peak rounded and clipped to their type's range: what the
        detection spool keeps of a dot beside its centroid, for the appearance check
        (:mod:`analysis.capture.appearance`).
        """
        got = self.__dict__.get("_looks")        # made with the batch's (detect_batch)
        return got if got is not None else compact_looks(self.area, self.contrast, self.peak)


LOOK_DTYPE = np.dtype([("area", "<u2"), ("contrast", "u1"), ("peak", "u1")])
"""A dot's appearance as the detection spool keeps it: pixel area (0: not known), contrast
against the ring around it and peak, in grey levels (of the grey image, inverted with
``invert``)."""


def compact_looks(area: np.ndarray, contrast: np.ndarray, peak: np.ndarray) -> np.ndarray:
    """Dots' area, contrast and peak as :data:`LOOK_DTYPE` records (rounded, clipped).

    Examples
    --------
    >>> compact_looks(np.array([30.0, 1e6]), np.array([91.6, -4.0]), np.array([200, 300])).tolist()
    [(30, 92, 200), (65535, 0, 255)]
    """
    # one little-endian word a dot (area, contrast, peak): a record array's fields
    # written one by one take several times longer
    a = np.clip(np.rint(area), 0, 65535).astype("<u4")
    c = np.clip(np.rint(contrast), 0, 255).astype("<u4")
    p = np.clip(np.rint(peak), 0, 255).astype("<u4")
    return (a | (c << 16) | (p << 24)).view(LOOK_DTYPE)


@dataclass
class ThresholdStages:
    """The intermediate images of :func:`detect_dots`, for a live preview.

    Every image has the size of the region of interest (``offset`` gives its
    top-left corner in the full image); masks are uint8 0/255.
    """

    gray: np.ndarray
    enhanced: np.ndarray
    background_removed: np.ndarray
    binary: np.ndarray
    dilated: np.ndarray
    eroded: np.ndarray
    pruned: np.ndarray
    level: float
    offset: tuple[int, int]
    dots: Dots

    def images(self) -> dict[str, np.ndarray]:
        """The stages in order, by name."""
        return {name: getattr(self, name) for name in
                ("gray", "enhanced", "background_removed", "binary", "dilated", "eroded", "pruned")}


def to_gray(image: np.ndarray) -> np.ndarray:
    """Grey levels of an image: ``(h, w)`` uint8 from ``(h, w)`` or RGB ``(h, w, 3)``.

    Uses the ITU-R BT.601 luma weights (as OpenCV). Other dtypes are scaled
    to 0..255 by their range (floats: 0..1).
    """
    image = np.asarray(image)
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim == 3 and image.shape[2] in (3, 4):
        if image.dtype != np.uint8:
            image = _to_uint8(image)
        return cv2.cvtColor(np.ascontiguousarray(image[:, :, :3]), cv2.COLOR_RGB2GRAY)
    if image.ndim != 2:
        raise WorkbenchError(f"expected a grey (h, w) or colour (h, w, 3) image, "
                             f"got shape {image.shape}")
    return image if image.dtype == np.uint8 else _to_uint8(image)


def _to_uint8(image: np.ndarray) -> np.ndarray:
    if np.issubdtype(image.dtype, np.floating):
        return np.clip(np.rint(image * 255.0), 0, 255).astype(np.uint8)
    top = float(np.iinfo(image.dtype).max)
    return np.clip(np.rint(image.astype(np.float64) * (255.0 / top)), 0, 255).astype(np.uint8)


@functools.lru_cache(maxsize=16)
def _disc(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def enhance_contrast(gray: np.ndarray, *, mode: Enhance = "none",
                     percentiles: tuple[float, float] = (1.0, 99.9), clip: float = 2.0,
                     tile: int = 8) -> np.ndarray:
    """Contrast enhancement: a linear stretch or CLAHE.

    Parameters
    ----------
    gray : (h, w) uint8 ndarray
    mode : {"none", "stretch", "clahe"}
        "stretch" maps the grey levels at `percentiles` to 0 and 255 (linearly,
        clipped); "clahe" is contrast-limited adaptive histogram equalisation.
    percentiles : (low, high) float
        Of the stretch, in percent.
    clip : float
        CLAHE clip limit.
    tile : int
        CLAHE tiles per side (at least 1).

    Returns
    -------
    (h, w) uint8 ndarray
        `gray` itself for "none" (and for a stretch of a flat image).

    Examples
    --------
    >>> img = np.array([[100, 110], [120, 130]], np.uint8)
    >>> enhance_contrast(img, mode="stretch", percentiles=(0, 100)).tolist()
    [[0, 85], [170, 255]]
    """
    if mode == "none":
        return gray
    if mode == "stretch":
        lo, hi = np.percentile(gray, list(percentiles))
        if hi <= lo:
            return gray
        lut = np.clip((np.arange(256) - lo) * (255.0 / (hi - lo)), 0, 255).astype(np.uint8)
        return cv2.LUT(gray, lut)
    tile = max(1, int(tile))
    clahe = cv2.createCLAHE(clipLimit=float(clip), tileGridSize=(tile, tile))
    return clahe.apply(gray)


def remove_background(image: np.ndarray, *, mode: Background = "box", radius: int = 10,
                      out: np.ndarray | None = None) -> np.ndarray:
    """Suppress structures larger than dots.

    Parameters
    ----------
    image : (h, w) uint8 ndarray
    mode : {"none", "tophat", "box"}
        A white top-hat with a disc of `radius`, or the image minus its box
        mean over about ``2 * radius + 1`` pixels (:func:`box_mean`; saturated at 0).
    radius : int
        Pixels, larger than the largest dot's radius (0: nothing removed).
    out : (h, w) uint8 ndarray, optional
        Written with the result (and used as scratch); not `image`.

    Returns
    -------
    (h, w) uint8 ndarray
        `image` itself for "none" or radius 0.
    """
    r = int(radius)
    if mode == "none" or r == 0:
        return image
    if mode == "tophat":
        return cv2.morphologyEx(image, cv2.MORPH_TOPHAT, _disc(r), dst=out)
    return cv2.subtract(image, box_mean(image, radius=r), dst=out)


@functools.lru_cache(maxsize=64)
def _reduction(radius: int) -> tuple[int, int]:
    """The factor f by which :func:`box_mean` reduces the image for a box of `radius`, and
    the odd box size k in reduced pixels: the largest f of 5, 4, 3, 2 with k at least 5 and
    ``f * k`` within a pixel of ``2 * radius + 1`` (boxes of 15 pixels and more); else
    (1, 2 * radius + 1)."""
    size = 2 * int(radius) + 1
    if size >= 15:
        for f in (5, 4, 3, 2):
            k = 2 * int(round(size / f / 2 - 0.5)) + 1         # the nearest odd size
            if k >= 5 and abs(f * k - size) <= 1:
                return f, k
    return 1, size


def box_mean(image: np.ndarray, *, radius: int = 10, offset: int = 0) -> np.ndarray:
    """The mean grey level over a box of about ``2 * radius + 1`` pixels around each pixel.

    A box of 15 pixels and more (radius 7 and more) is averaged on the image reduced by a
    factor f: the means of f x f blocks (``cv2.INTER_AREA``), their
    box mean over an odd number k >= 5 of blocks, and that interpolated back to every
    pixel (bilinear); f is the largest of 5, 4, 3 and 2 with ``f * k`` within a pixel of
    ``2 * radius + 1`` (the default 21-pixel box is 5 blocks of 4). The background it
    stands for is smooth on the scale of the box, so what that changes is a grey level or
    two (more at a sharp edge of the background), for about a third of the work of the
    full-size box. Boxes under 15 pixels are the exact box mean (``cv2.blur``).

    Parameters
    ----------
    image : (h, w) uint8 ndarray
    radius : int
        Pixels (at least 1).
    offset : int
        Added to the mean (saturated at 255), before the interpolation: the threshold
        ``mean + offset`` of :func:`threshold_above_background` in the same pass.

    Returns
    -------
    (h, w) uint8 ndarray
        A view into a buffer of this thread, valid until the next call (copy to keep it).

    Examples
    --------
    >>> flat = np.full((40, 48), 90, np.uint8)
    >>> int(box_mean(flat, radius=10).max()), int(box_mean(flat, radius=10, offset=5).min())
    (90, 95)
    """
    r = int(radius)
    h, w = image.shape
    low, f = _low_mean(image, r, offset)
    if f == 1:
        return low
    rows, cols = low.shape
    up = _scratch("up", (rows * f, cols * f))
    cv2.resize(low, (cols * f, rows * f), dst=up, interpolation=cv2.INTER_LINEAR)
    return up[:h, :w]


def _low_mean(image: np.ndarray, radius: int, offset: int) -> tuple[np.ndarray, int]:
    """The box mean of :func:`box_mean` plus `offset` before its interpolation: the
    ``(rows, cols)`` means of the image reduced `f` times (``rows * f >= h``, ``cols * f >=
    w``) and `f`; for f = 1 the full-size box mean (a buffer of this thread)."""
    h, w = image.shape
    f, k = _reduction(radius)
    if f == 1 or h < 2 * f or w < 2 * f:
        k = 2 * radius + 1
        mean = cv2.blur(image, (k, k), dst=_scratch("mean", (h, w)))
        return (cv2.add(mean, offset, dst=mean) if offset else mean), 1
    hh, ww = h // f, w // f
    small = _scratch("small", (hh + 1, ww + 1))
    if f == 4:     # two halvings: OpenCV's fast path (a direct quarter takes five times longer)
        half = cv2.resize(image[:hh * 4, :ww * 4], (ww * 2, hh * 2),
                          dst=_scratch("half", (hh * 2, ww * 2)), interpolation=cv2.INTER_AREA)
        cv2.resize(half, (ww, hh), dst=small[:hh, :ww], interpolation=cv2.INTER_AREA)
    else:
        cv2.resize(image[:hh * f, :ww * f], (ww, hh), dst=small[:hh, :ww],
                   interpolation=cv2.INTER_AREA)
    # the partial blocks at the bottom and right edges take their neighbours' means
    small[hh, :ww] = small[hh - 1, :ww]
    small[:, ww] = small[:, ww - 1]
    rows, cols = (hh + 1 if h > hh * f else hh), (ww + 1 if w > ww * f else ww)
    low = cv2.blur(small[:rows, :cols], (k, k), dst=_scratch("low", (rows, cols)))
    if offset:
        cv2.add(low, offset, dst=low)
    return low, f


@functools.lru_cache(maxsize=64)
def _linear_weights(n: int, f: int) -> tuple[np.ndarray, np.ndarray]:
    """The source pixels ``(n * f, 2)`` and fixed-point weights ``(n * f, 2)`` (11 bits,
    summing to 2048) of ``cv2.resize``'s ``INTER_LINEAR`` from `n` pixels to ``n * f``,
    computed as OpenCV computes them (in float32; the edges clamped)."""
    scale = n / (n * f)
    fx = ((np.arange(n * f) + 0.5) * scale - 0.5).astype(np.float32)
    sx = np.floor(fx)
    fx = (fx - sx).astype(np.float32)
    sx = sx.astype(np.int64)
    ofs = np.clip(np.column_stack([sx, sx + 1]), 0, n - 1)
    weight = np.column_stack([np.rint((np.float32(1) - fx) * np.float32(2048)),
                              np.rint(fx * np.float32(2048))]).astype(np.int64)
    if not np.all(weight.sum(axis=1) == 2048):
        raise AssertionError(f"interpolation weights of {n} x {f} do not sum to 2048")
    return ofs, weight


def points_above_background(image: np.ndarray, *, radius: int = 10, level: float = 60.0
                            ) -> np.ndarray | None:
    """The foreground pixels of :func:`threshold_above_background`: ``(n, 2)`` int32 (x, y)
    in raster order, as ``cv2.findNonZero`` gives them (None for none).

    The same pixels, without the full-size threshold map when the box mean is taken on
    the image reduced 4 times (:func:`box_mean`, the default radius): only the pixels
    above the least of the reduced means around them are compared with their interpolated
    threshold, OpenCV's interpolation to the bit
    (:func:`analysis.capture._detect_kernels.points_above`); most of a frame is not.
    About a quarter less CPU than the map, the comparison and ``cv2.findNonZero``.

    Examples
    --------
    >>> img = np.full((40, 48), 90, np.uint8)
    >>> img[18:22, 20:24] = 200
    >>> points_above_background(img, radius=10, level=60)[[0, -1]].tolist()
    [[20, 18], [23, 21]]
    """
    from analysis.capture._detect_kernels import points_above

    h, w = image.shape
    low, f = _low_mean(image, int(radius), int(np.floor(level)))
    if f != 4:
        up = low if f == 1 else box_mean(image, radius=radius, offset=int(np.floor(level)))
        got = cv2.findNonZero(cv2.compare(image, up, cv2.CMP_GT, dst=_scratch("mask", (h, w))))
        return None if got is None else got.reshape(-1, 2)
    rows, cols = low.shape
    bound = cv2.erode(low, _BLOCK3, dst=_scratch("bound", (rows, cols)))
    # each block's column maxima over its 4 rows, a block's 4 columns in one word
    tall = _blocks_buffer(rows, cols, w)
    full = h // 4
    cv2.max(image[0:4 * full:4], image[1:4 * full:4], dst=tall[:full, :w])
    cv2.max(tall[:full, :w], image[2:4 * full:4], dst=tall[:full, :w])
    cv2.max(tall[:full, :w], image[3:4 * full:4], dst=tall[:full, :w])
    if rows > full:
        cv2.reduce(image[4 * full:], 0, cv2.REDUCE_MAX, dst=tall[full:, :w])
    xofs, alpha = _linear_weights(cols, 4)
    yofs, beta = _linear_weights(rows, 4)
    out = _points_buffer(h * w)
    n = points_above(image, tall.view("<u4"), low, bound, xofs, alpha, yofs, beta, out)
    return out[:n].copy() if n else None


_BLOCK3 = np.ones((3, 3), np.uint8)


def _blocks_buffer(rows: int, cols: int, w: int) -> np.ndarray:
    """A ``(rows, 4 * cols)`` uint8 array of this thread for the blocks' column maxima of
    an image `w` pixels wide, its columns from `w` on zero (a block past the image's edge
    holds nothing above its bound): zeroed when made, kept while the sizes stay."""
    got = getattr(_IMAGES, "block_maxima", None)
    if got is None or got[0] != (rows, cols, w):
        got = ((rows, cols, w), np.zeros((rows, 4 * cols), np.uint8))
        _IMAGES.block_maxima = got
    return got[1]


def _points_buffer(n: int) -> np.ndarray:
    """An ``(n, 2)`` int32 scratch array of this thread, kept between calls."""
    got = getattr(_IMAGES, "points", None)
    if got is None or got.shape[0] < n:
        got = np.empty((n, 2), np.int32)
        _IMAGES.points = got
    return got[:n]


def threshold_above_background(image: np.ndarray, *, radius: int = 10, level: float = 60.0,
                               out: np.ndarray | None = None) -> np.ndarray:
    """The mask of :func:`remove_background` ("box") followed by :func:`threshold` ("fixed"),
    in one pass: ``image - mean > level`` is ``image > mean + level``.

    Parameters
    ----------
    image : (h, w) uint8 ndarray
    radius : int
        Of the box (:func:`box_mean`).
    level : float
        At least 0; grey levels, as the threshold takes them (the integer part).
    out : (h, w) uint8 ndarray, optional
        Written with the mask (0 or 255).

    Examples
    --------
    >>> img = np.full((40, 48), 90, np.uint8)
    >>> img[18:22, 20:24] = 200
    >>> mask = threshold_above_background(img, radius=10, level=60)
    >>> np.argwhere(mask).min(axis=0).tolist(), int(mask.sum() // 255)
    ([18, 20], 16)
    """
    above = box_mean(image, radius=radius, offset=int(np.floor(level)))
    return cv2.compare(image, above, cv2.CMP_GT, dst=out)


_IMAGES = threading.local()


def _scratch(name: str, shape: tuple[int, int]) -> np.ndarray:
    """A uint8 image of this thread kept between calls under `name` (reallocated when
    too small), as a view of `shape`."""
    got = getattr(_IMAGES, name, None)
    if got is None or got.shape[0] < shape[0] or got.shape[1] < shape[1]:
        got = np.empty((max(shape[0], 8), max(shape[1], 8)), np.uint8)
        setattr(_IMAGES, name, got)
    return got[:shape[0], :shape[1]]


def threshold(image: np.ndarray, *, mode: ThresholdMode = "fixed", level: float = 60.0,
              block: int = 31, floor: float = 10.0, out: np.ndarray | None = None
              ) -> tuple[np.ndarray, float]:
    """The level threshold: pixels brighter than the level are foreground.

    Parameters
    ----------
    image : (h, w) uint8 ndarray
    mode : {"fixed", "otsu", "triangle", "local"}
        The level: `level` as given, Otsu's or the triangle method (never below
        `floor`), or per pixel the mean over a `block` window plus `level`.
    level : float
        Grey level of the fixed threshold, or the offset of the local one.
    block : int
        Odd window size of the local threshold.
    floor : float
        Least level of the automatic methods.
    out : (h, w) uint8 ndarray, optional
        Written with the mask.

    Returns
    -------
    mask : (h, w) uint8 ndarray
        0 or 255.
    level : float
        The level used (NaN for "local").

    Examples
    --------
    >>> mask, used = threshold(np.array([[10, 200]], np.uint8), mode="otsu")
    >>> mask.tolist(), used
    ([[0, 255]], 10.0)
    """
    if mode == "local":
        mask = cv2.adaptiveThreshold(image, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY,
                                     int(block), -float(level), dst=out)
        return mask, float("nan")
    if mode == "fixed":
        level = float(level)
    else:
        flag = cv2.THRESH_OTSU if mode == "otsu" else cv2.THRESH_TRIANGLE
        found, _ = cv2.threshold(image, 0, 255, cv2.THRESH_BINARY | flag)
        level = max(float(found), float(floor))
    _, mask = cv2.threshold(image, level, 255, cv2.THRESH_BINARY, dst=out)
    return mask, level


def clean(binary: np.ndarray, *, dilate: int = 1, erode: int = 1,
          out: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Dilation, then erosion, of a mask by discs (a closing when the radii are equal).

    Parameters
    ----------
    binary : (h, w) uint8 ndarray
    dilate, erode : int
        Radii of the disc structuring elements, pixels (0: step skipped).
    out : ((h, w), (h, w)) uint8 ndarrays, optional
        Written with the dilated and the eroded mask (neither `binary`).

    Returns
    -------
    dilated, eroded : (h, w) uint8 ndarray
        A skipped step passes its input on.
    """
    dilated = cv2.dilate(binary, _disc(dilate), dst=None if out is None else out[0]) \
        if dilate else binary
    if erode:
        eroded = cv2.erode(dilated, _disc(erode), dst=None if out is None else out[1])
    elif out is not None:
        eroded = out[1]
        np.copyto(eroded, dilated)
    else:
        eroded = dilated
    return dilated, eroded


def _crop(gray: np.ndarray, settings: DetectionSettings, view: str | None
          ) -> tuple[np.ndarray, tuple[int, int]]:
    roi = settings.rois.get(view) if view is not None else None
    if roi is None:
        return gray, (0, 0)
    x, y, w, h = (int(a) for a in roi)
    H, W = gray.shape
    x0, y0, x1, y1 = max(x, 0), max(y, 0), min(x + w, W), min(y + h, H)
    if x1 <= x0 or y1 <= y0:
        raise WorkbenchError(f"region of interest {roi} of view '{view}' lies outside the "
                             f"{W}x{H} image")
    return gray[y0:y1, x0:x1], (x0, y0)


def _label_pixels(masks: list[np.ndarray]) -> tuple[np.ndarray, ...]:
    """8-connected blobs of several binary images, from their foreground pixels only.

    The foreground pixels (in raster order, image by image) are cut into runs
    (horizontal stretches within a row); a run touches the runs of the row
    above that overlap it or meet it diagonally. The connected components of
    that graph of runs are the blobs, numbered in the raster order of their
    first pixel, image by image (a compiled union-find over the runs:
    :func:`analysis.capture._detect_kernels.label_runs`).

    Returns
    -------
    lab, xs, ys, image : (N,) ndarrays
        Blob label, column, row and image index of every foreground pixel.
    n : int
        Number of blobs.
    """
    from analysis.capture._detect_kernels import label_runs

    pts, sizes = [], []
    for mask in masks:
        p = cv2.findNonZero(mask)
        pts.append(p.reshape(-1, 2) if p is not None else np.zeros((0, 2), np.int32))
        sizes.append(pts[-1].shape[0])
    if not sum(sizes):
        z = np.zeros(0, np.int64)
        return z, z, z, z, 0
    p = np.concatenate(pts).astype(np.int64)
    xs, ys = p[:, 0].copy(), p[:, 1].copy()
    image = np.repeat(np.arange(len(masks), dtype=np.int64), sizes)
    lab, n = label_runs(xs, ys, image)
    return lab, xs, ys, image, int(n)


@dataclass
class Blobs:
    """The connected blobs of one or several masks, with their measures (:func:`measure_blobs`).

    Attributes
    ----------
    area : (n,) ndarray
        Pixels.
    centre : (n, 2) ndarray
        Mean (u, v) of the blob's pixels.
    mean, peak : (n,) ndarray
        Mean and largest grey level over the blob.
    eccentricity, fill, circularity : (n,) ndarray
        As in :class:`Dots`.
    border : (n,) bool ndarray
        The blob touches the image border.
    image : (n,) int ndarray
        Index of the mask the blob is in.
    labels, cols, rows : (N,) int ndarrays
        Blob, column and row of every foreground pixel.
    """

    area: np.ndarray
    centre: np.ndarray
    mean: np.ndarray
    peak: np.ndarray
    eccentricity: np.ndarray
    fill: np.ndarray
    circularity: np.ndarray
    border: np.ndarray
    image: np.ndarray
    labels: np.ndarray
    cols: np.ndarray
    rows: np.ndarray


def measure_blobs(masks: Sequence[np.ndarray], grays: Sequence[np.ndarray]) -> Blobs:
    """The 8-connected blobs of binary images and their measures, all images at once.

    Parameters
    ----------
    masks : sequence of (h, w) uint8 ndarray
        Binary images of one size (non-zero is foreground).
    grays : sequence of (h, w) ndarray
        The grey levels of each mask's image (for `mean` and `peak`).

    Returns
    -------
    Blobs
        Numbered in raster order of their first pixel, image by image.

    Examples
    --------
    >>> mask = np.zeros((5, 6), np.uint8)
    >>> mask[1:3, 1:3] = 255
    >>> mask[4, 5] = 255
    >>> b = measure_blobs([mask], [mask])
    >>> b.area.tolist(), b.centre.tolist(), b.border.tolist()
    ([4.0, 1.0], [[1.5, 1.5], [5.0, 4.0]], [False, True])
    """
    h, w = masks[0].shape if len(masks) else (0, 0)
    return _blobs(*_label_pixels(list(masks)), grays, h, w)


@functools.lru_cache(maxsize=16)
def _element_rows(radius: int) -> np.ndarray:
    """The half-width of each row of the disc of `radius` (:func:`_disc`), rows ``-r..r``
    (kept: not to be written)."""
    disc = _disc(int(radius)) if radius else np.ones((1, 1), np.uint8)
    return (np.count_nonzero(disc, axis=1) // 2).astype(np.int64)


def _closed_blobs(points: Sequence[np.ndarray | None], grays: Sequence[np.ndarray],
                  shape: tuple[int, int], *, dilate: int, erode: int) -> Blobs:
    """:func:`measure_blobs` of the masks :func:`clean` makes of binary images, from the
    binary images' foreground pixels alone (`points`: ``cv2.findNonZero`` of each).

    The same blobs, pixels and measures as ``measure_blobs([clean(b)[1] ...], grays)``:
    the dilation and the erosion by discs are taken on each row's runs of pixels
    (:func:`analysis.capture._detect_kernels.closed_pixels`), not on whole images; the
    masks of dots are a small part of a frame.
    """
    from analysis.capture._detect_kernels import closed_pixels

    pts = [p.reshape(-1, 2) if p is not None else np.zeros((0, 2), np.int32) for p in points]
    bounds = np.zeros(len(pts) + 1, np.int64)
    np.cumsum([p.shape[0] for p in pts], out=bounds[1:])
    px = np.concatenate(pts) if pts else np.zeros((0, 2), np.int32)
    h, w = shape
    lab, xs, ys, image, n = closed_pixels(px, bounds, h, w, _element_rows(dilate),
                                          _element_rows(erode))
    return _blobs(lab, xs, ys, image, int(n), grays, h, w)


def _blobs(lab: np.ndarray, xs_i: np.ndarray, ys_i: np.ndarray, image: np.ndarray, n: int,
           grays: Sequence[np.ndarray], h: int, w: int) -> Blobs:
    """The measures of labelled pixels (:func:`_label_pixels`' results) as :class:`Blobs`."""
    from analysis.capture._detect_kernels import blob_measures, levels_at

    if n == 0:
        z = np.zeros(0)
        e = np.zeros(0, np.int64)
        return Blobs(z, np.zeros((0, 2)), z, z, z, z, z, np.zeros(0, bool), e, e, e, e)
    bounds = np.searchsorted(image, np.arange(len(grays) + 1))
    g = np.empty(lab.size, np.float64)
    for gray, a, b in zip(grays, bounds[:-1].tolist(), bounds[1:].tolist()):
        if b > a:
            # a compiled loop: numpy's fancy indexing of a few thousand pixels cost more
            levels_at(gray, ys_i[a:b], xs_i[a:b], g[a:b])
    area, mx, my, ecc, fill, circ, mean, peak, border = blob_measures(
        lab, xs_i, ys_i, g, n, h, w)
    image_of = np.zeros(n, np.int64)
    image_of[lab] = image
    return Blobs(area, np.column_stack([mx, my]), mean, peak, ecc, fill, circ, border, image_of,
                 lab, xs_i, ys_i)


def too_small(area: np.ndarray, eccentricity: np.ndarray, min_area: float) -> np.ndarray:
    """Which blobs are smaller than `min_area` face-on.

    A dot seen obliquely shrinks across the line of sight, not along it: its area face-on
    is its area over the axis ratio of its moment ellipse, ``sqrt(1 - e**2)`` (a mouth
    corner seen 75-80 degrees off its normal, a sliver about 2 px wide of a few pixels, is
    a dot of 12 px or more face-on; a round speck as small is not).

    Parameters
    ----------
    area, eccentricity : (n,) ndarray
        Blob pixel areas and moment-ellipse eccentricities.
    min_area : float

    Returns
    -------
    (n,) bool ndarray
    """
    area = np.asarray(area)
    small = area < min_area
    if small.any():
        e = np.asarray(eccentricity, np.float64)[small]
        small[small] = area[small] < min_area * np.sqrt(np.clip(1.0 - e * e, 1e-6, 1.0))
    return small


def prune(blobs: Blobs, *, min_area: float = 12.0, max_area: float = 400.0,
          max_eccentricity: float = 0.95, min_fill: float = 0.8, min_circularity: float = 0.0,
          min_peak: float = 0.0, reject_border: bool = True) -> np.ndarray:
    """Which blobs may be dots, by size, shape and brightness.

    Parameters
    ----------
    blobs : Blobs
    min_area, max_area : float
        Pixel area kept (inclusive; `min_area` face-on: :func:`too_small`).
    max_eccentricity, min_fill, min_circularity : float
        Shape limits (see :class:`DetectionSettings`).
    min_peak : float
        Least peak grey level.
    reject_border : bool
        Drop blobs touching the image border.

    Returns
    -------
    (n,) bool ndarray
    """
    keep = ~too_small(blobs.area, blobs.eccentricity, min_area) & (blobs.area <= max_area)
    keep &= (blobs.eccentricity <= max_eccentricity) & (blobs.fill >= min_fill)
    keep &= blobs.circularity >= min_circularity
    keep &= blobs.peak >= min_peak
    if reject_border:
        keep &= ~blobs.border
    return keep


def _masked_median(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Row-wise median of `values` where `mask` (0 for an empty row)."""
    k = mask.sum(axis=1)
    srt = np.sort(np.where(mask, values, np.inf), axis=1)
    rows = np.arange(values.shape[0])
    lo = srt[rows, np.maximum((k - 1) // 2, 0)]
    hi = srt[rows, np.maximum(k // 2, 0)]
    return np.where(k > 0, (lo + hi) / 2, 0.0)


def _masked_median_levels(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """:func:`_masked_median` of grey levels 0..255 (uint8 `values`), the same float32
    result: the masked values of all rows sorted at once as ``row * 256 + level``."""
    k = mask.sum(axis=1)
    n = k.size
    if not k.any():
        return np.zeros(n, np.float32)
    rows = np.arange(n, dtype=np.int32) * 256
    key = np.sort(np.repeat(rows, k) + values[mask])
    start = np.cumsum(k) - k
    top = key.size - 1
    lo = key[np.minimum(start + np.maximum((k - 1) // 2, 0), top)] - rows
    hi = key[np.minimum(start + k // 2, top)] - rows
    return np.where(k > 0, (lo.astype(np.float32) + hi.astype(np.float32)) / 2, 0.0)


def refine_centroids(image: np.ndarray, centres: np.ndarray, radius: np.ndarray, *,
                     iterations: int = 3, level: float = 0.0,
                     image_index: np.ndarray | None = None, harmonics: int = 0
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Intensity-weighted centroids in circular windows, background subtracted.

    Each dot's window is a disc of `radius` around its current centre; the
    weights are the grey levels minus the median of a ring two pixels wide
    just outside the disc (taken around the starting centre), clipped at zero.
    The window is re-centred `iterations` times. Each pass is one compiled loop over
    the dots and their pixels (:func:`analysis.capture._detect_kernels.refine_pass`,
    numba), with the float32 arithmetic the array version had; the results are that
    version's to the last bit on the tests' frames (``tests/test_detect_exact.py``).

    With `harmonics` > 0 the background is not one level but each pixel's own,
    ``a0 + sum_k (a_k cos k theta + b_k sin k theta)`` for k up to `harmonics`
    in the pixel's direction theta from the starting centre, fitted to the ring
    by least squares. A painted dot's pixel is ``c * paint + (1 - c) *
    background`` for its coverage ``c``, so the weights are the estimated
    coverage ``(grey - background) / (peak - background)`` less `level`,
    clipped at zero: symmetric about the dot's centre whatever lies around it
    (a gradient, a bar under the dot, a dark mouth beside a lip), where one
    level for the whole dot leaves the rim on the brighter side heavier.

    Parameters
    ----------
    image : (h, w) or (n_images, h, w) ndarray, or a sequence of (h, w) ndarrays
        Grey levels, dots bright (several images of one size with `image_index`).
    centres : (n, 2) ndarray
        Starting (u, v) centres.
    radius : (n,) ndarray
        Window radii in pixels.
    iterations : int
    level : float
        Fraction of the way from the background to the dot's peak subtracted
        from the weights: 0 weighs every grey level above the background; 0.5
        only the upper half, so that a non-uniform background around an opaque
        dot (an edge, a bar) does not pull the centre.
    image_index : (n,) int ndarray, optional
        The image of the stack each dot is in.
    harmonics : int
        Order of the background's Fourier series in the direction (0: one ring
        median for the dot).

    Returns
    -------
    centroids : (n, 2) ndarray
        Refined (u, v); a dot whose window holds no weight keeps its start.
    background : (n,) ndarray
        The ring median of each dot.
    """
    from analysis.capture._detect_kernels import refine_pass

    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    n = centres.shape[0]
    if n == 0:
        return centres.copy(), np.zeros(0)
    radius = np.broadcast_to(np.asarray(radius, dtype=np.float64), (n,))
    if isinstance(image, np.ndarray) and image.ndim == 2:
        image = [image]
        image_index = None
    elif isinstance(image, np.ndarray):
        image = list(image)
    which = (np.zeros(n, dtype=np.int64) if image_index is None
             else np.asarray(image_index, dtype=np.int64))
    half = int(np.ceil(radius.max() + 2.5))
    levels = all(im.dtype == np.uint8 for im in image)   # grey levels: kept as uint8
    kind = np.uint8 if levels else np.float32
    # the dots image by image (each dot's refinement is its own): one compiled call an image
    order = None if np.all(which[1:] >= which[:-1]) else np.argsort(which, kind="stable")
    if order is not None:
        centres, radius, which = centres[order], radius[order], which[order]
    bounds = np.searchsorted(which, np.arange(len(image) + 1)).tolist()
    spans = [(im if im.dtype == kind else im.astype(kind), a, b)
             for im, a, b in zip(image, bounds[:-1], bounds[1:]) if b > a]
    r2 = (radius ** 2).astype(np.float32)
    ring2 = ((radius + 2) ** 2).astype(np.float32)
    c = centres.copy()
    start = c.copy()
    bg, peak, floor = (np.zeros(n, np.float32) for _ in range(3))
    coef = np.zeros((n, 1 + 2 * int(harmonics)))
    for it in range(max(1, iterations)):
        new = np.empty_like(c)
        for im, a, b in spans:
            refine_pass(im, half, c[a:b], start[a:b], r2[a:b], ring2[a:b], it == 0,
                        float(level), int(harmonics), bg[a:b], peak[a:b], floor[a:b],
                        coef[a:b], new[a:b], levels)
        moved = np.abs(new - c).max()
        c = new
        if moved < 1e-3:
            break
    if order is not None:
        back = np.empty_like(order)
        back[order] = np.arange(n)
        c, bg = c[back], bg[back]
    return c, bg


def _ring_harmonics(ddx: np.ndarray, ddy: np.ndarray, d2: np.ndarray, order: int
                    ) -> list[np.ndarray]:
    """cos(k theta) and sin(k theta), k = 1..order, of every patch pixel's direction.

    From the offsets alone (Chebyshev recurrences), no trigonometric function:
    ``[cos 1, sin 1, cos 2, sin 2, ...]``, each ``(n, p, p)`` float32.
    """
    rho = np.sqrt(np.maximum(d2, 1e-12))
    c1 = ddx[:, None, :] / rho
    s1 = ddy[:, :, None] / rho
    out = [c1, s1]
    ck, sk = c1, s1
    for _ in range(1, order):
        ck, sk = ck * c1 - sk * s1, sk * c1 + ck * s1
        out += [ck, sk]
    return out


def _fit_ring(patch: np.ndarray, ring: np.ndarray, basis: list[np.ndarray],
              fallback: np.ndarray) -> np.ndarray:
    """Fourier series in the direction fitted to each dot's ring: ``(n, 1 + 2 order)``.

    ``a0 + sum_k a_k cos(k theta) + b_k sin(k theta)`` by least squares over the
    dot's ring pixels (`ring`); a dot with too few ring pixels in view keeps only
    ``a0`` = `fallback` (its ring median).
    """
    n = patch.shape[0]
    dot = np.broadcast_to(np.arange(n)[:, None, None], ring.shape)[ring]
    cols = [np.ones(dot.size, np.float32)] + [f[ring] for f in basis]
    m = len(cols)
    normal = np.empty((n, m, m))
    for i in range(m):
        for j in range(i, m):
            normal[:, i, j] = normal[:, j, i] = np.bincount(dot, cols[i] * cols[j], n)
    rhs = np.stack([np.bincount(dot, c * patch[ring], n) for c in cols], axis=1)
    # a small ridge keeps part-rings (a dot at the image edge) solvable, the series
    # then near the ring's mean in the directions not seen
    count = normal[:, 0, 0]
    ridge = 1e-3 * count[:, None, None] * np.eye(m)
    ridge[:, 0, 0] = 0.0
    ok = count >= 2 * m
    coef = np.zeros((n, m))
    if ok.any():
        coef[ok] = np.linalg.solve(normal[ok] + ridge[ok], rhs[ok][:, :, None])[:, :, 0]
    coef[~ok, 0] = fallback[~ok]
    return coef


def _eval_ring(coef: np.ndarray, basis: list[np.ndarray]) -> np.ndarray:
    """The fitted series (:func:`_fit_ring`) at every patch pixel: ``(n, p, p)`` float32."""
    c = coef.astype(np.float32)
    back = c[:, 0, None, None] + c[:, 1, None, None] * basis[0]
    for k, f in enumerate(basis[1:], start=2):
        back += c[:, k, None, None] * f
    return back


def centroid_weights(image: np.ndarray, *, smooth: float = 0.0, background: int = 0
                     ) -> np.ndarray:
    """The image the centroids are weighed on: smoothed and/or background removed.

    Parameters
    ----------
    image : (h, w) uint8 ndarray
    smooth : float
        Gaussian sigma, pixels (0: none).
    background : int
        When > 0, the grey levels minus their box mean over ``2 * background + 1``
        pixels (of the unsmoothed image), clipped at 0: with `smooth`, a
        band-pass as in Crocker & Grier.

    Returns
    -------
    (h, w) ndarray
        `image` itself when both are 0, float32 otherwise.
    """
    if smooth <= 0 and background <= 0:
        return image
    img = image.astype(np.float32)
    if smooth > 0:
        img = cv2.GaussianBlur(img, (0, 0), float(smooth))
    if background > 0:
        k = 2 * int(background) + 1
        img = np.maximum(img - cv2.blur(image.astype(np.float32), (k, k),
                                        borderType=cv2.BORDER_REFLECT), 0)
    return img


def centroid_radii(area: np.ndarray, *, radius: float = 0.0, scale: float = 1.2,
                   pad: float = 1.5) -> np.ndarray:
    """Window radius of each blob's centroid: `radius`, or ``scale * sqrt(area / pi) + pad``.

    Examples
    --------
    >>> centroid_radii(np.array([np.pi * 4]), scale=1.0, pad=0.5).tolist()
    [2.5]
    """
    area = np.asarray(area, dtype=np.float64)
    if radius > 0:
        return np.full(area.size, float(radius))
    return scale * np.sqrt(area / np.pi) + pad


def _steps(gray: np.ndarray, s: DetectionSettings, view: str | None,
           buffers: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None, *,
           stages: bool = False, points: bool = False) -> dict:
    """The image steps of one frame with the settings' values, up to the eroded mask.

    With `buffers` ``(out, t1, t2)`` the masks are written there (the eroded
    one into `out`), so only the eroded mask, `base` and `offset` are valid.
    The background-removed image (`flat`) is made only with `stages` or when the
    threshold needs it: a fixed threshold above a box background is one comparison
    with ``mean + level`` (:func:`threshold_above_background`), the same mask.
    With `points` the morphology is left to :func:`_measure` (:func:`_closed_blobs`):
    only the binary mask's foreground pixels (`points`), `base` and `offset` are valid.
    """
    crop, offset = _crop(to_gray(gray), s, view)
    base = cv2.bitwise_not(crop) if s.invert else crop
    out, t1, t2 = buffers if buffers is not None else (None, None, None)
    enhanced = enhance_contrast(base, mode=s.enhance, percentiles=(s.stretch_low, s.stretch_high),
                                clip=s.clahe_clip, tile=s.clahe_tile)
    fused = (s.background == "box" and s.background_radius > 0 and s.threshold_mode == "fixed"
             and s.threshold >= 0)
    flat = None
    if stages or not fused:
        flat = remove_background(enhanced, mode=s.background, radius=s.background_radius,
                                 out=t1)
    if fused and points and not stages:
        return dict(gray=crop, offset=offset, base=base, shape=enhanced.shape, eroded=None,
                    points=points_above_background(enhanced, radius=s.background_radius,
                                                   level=s.threshold))
    if fused:
        binary = threshold_above_background(enhanced, radius=s.background_radius,
                                            level=s.threshold, out=t2)
        level = float(s.threshold)
    else:
        binary, level = threshold(flat, mode=s.threshold_mode, level=s.threshold,
                                  block=s.local_block, floor=s.min_threshold, out=t2)
    if points and not stages:
        return dict(gray=crop, offset=offset, base=base, points=cv2.findNonZero(binary),
                    shape=binary.shape, eroded=None)
    dilated, eroded = clean(binary, dilate=s.dilate, erode=s.erode,
                            out=None if buffers is None else (t1, out))
    return dict(gray=crop, offset=offset, base=base, enhanced=enhanced, flat=flat,
                binary=binary, level=level, dilated=dilated, eroded=eroded)


_SCRATCH = threading.local()


def _buffers(shape: tuple[int, int], n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two (h, w) scratch images and n (h, w) masks of this thread, kept between calls.

    Writing the image steps into the same memory frame after frame spares the
    allocation (and first touch) of several fresh images per frame.
    """
    got = getattr(_SCRATCH, "buffers", None)
    if got is None or got[0].shape != shape or got[2].shape[0] < n:
        got = (np.empty(shape, np.uint8), np.empty(shape, np.uint8),
               np.empty((max(n, 16),) + shape, np.uint8))
        _SCRATCH.buffers = got
    return got


def _measure(steps: list[dict], s: DetectionSettings, *, pixels: bool = False
             ) -> tuple[list[Dots], tuple | None]:
    """Prune and locate the blobs of prepared frames (:func:`_steps`), all frames' blobs at once.

    Returns the dots of each frame and, with `pixels`, ``(rows, cols, image)`` of the
    kept blobs' pixels (for the preview's pruned mask).
    """
    grays = [st["base"] for st in steps]
    if all(st["eroded"] is None for st in steps):
        blobs = _closed_blobs([st["points"] for st in steps], grays, steps[0]["shape"],
                              dilate=s.dilate, erode=s.erode)
    else:
        blobs = measure_blobs([st["eroded"] for st in steps], grays)
    idx = np.flatnonzero(prune(blobs, min_area=s.min_area, max_area=s.max_area,
                               max_eccentricity=s.max_eccentricity, min_fill=s.min_fill,
                               min_circularity=s.min_circularity, min_peak=s.min_peak,
                               reject_border=s.reject_border))
    radius = centroid_radii(blobs.area[idx], radius=s.centroid_radius, scale=s.radius_scale,
                            pad=s.radius_pad)
    weights = [centroid_weights(st["base"], smooth=s.centroid_smooth,
                                background=s.centroid_background) for st in steps]
    cents, bg = refine_centroids(weights, blobs.centre[idx], radius,
                                 iterations=s.centroid_iterations, level=s.centroid_level,
                                 image_index=blobs.image[idx], harmonics=s.centroid_harmonics)
    contrast = blobs.peak[idx] - bg
    good = contrast >= s.min_contrast
    idx, cents, contrast = idx[good], cents[good], contrast[good]
    frame = blobs.image[idx]
    offsets = np.array([st["offset"] for st in steps], dtype=np.float64).reshape(-1, 2)
    cents = cents + offsets[frame]
    # each measure taken for the kept dots once; every frame's are slices of them
    area, mean, peak = blobs.area[idx], blobs.mean[idx], blobs.peak[idx]
    ecc, fill, circ = blobs.eccentricity[idx], blobs.fill[idx], blobs.circularity[idx]
    bounds = np.searchsorted(frame, np.arange(len(steps) + 1)).tolist()
    out = [Dots(centroids=cents[a:b], area=area[a:b], mean=mean[a:b], peak=peak[a:b],
                contrast=contrast[a:b], eccentricity=ecc[a:b], fill=fill[a:b],
                circularity=circ[a:b]) for a, b in zip(bounds[:-1], bounds[1:])]
    looks = compact_looks(area, contrast, peak)
    for d, a, b in zip(out, bounds[:-1], bounds[1:]):
        d._looks = looks[a:b]
    if not pixels:
        return out, None
    lab = blobs.labels
    kept = np.zeros(blobs.area.size, dtype=bool)
    kept[idx] = True
    on = kept[lab] if lab.size else np.zeros(0, bool)
    return out, (blobs.rows[on], blobs.cols[on], blobs.image[lab[on]] if lab.size else lab)


def detect_batch(frames, settings: DetectionSettings | None = None, *,
                 view: str | None = None) -> list[Dots]:
    """:func:`detect_dots` on several frames, with the per-blob work done for all at once.

    Parameters
    ----------
    frames : sequence of (h, w) or (h, w, 3) ndarray
        Images of one size.
    settings : DetectionSettings, optional
    view : str, optional

    Returns
    -------
    list of Dots
        One per frame, the same as :func:`detect_dots` gives.
    """
    settings = settings or DetectionSettings()
    grays = [to_gray(f) for f in frames]
    if not grays:
        return []
    shape = _crop(grays[0], settings, view)[0].shape
    t1, t2, masks = _buffers(shape, 1)
    # each frame's binary mask is kept only as its foreground pixels, and the
    # morphology is done on those (_closed_blobs): the same blobs
    if all(g.shape == grays[0].shape for g in grays):
        steps = [_steps(g, settings, view, (masks[0], t1, t2), points=True) for g in grays]
    else:
        steps = [_steps(g, settings, view) for g in grays]
    return _measure(steps, settings)[0]


def _detect(gray: np.ndarray, settings: DetectionSettings, view: str | None, stages: bool):
    st = _steps(gray, settings, view, stages=stages)
    dots_list, got = _measure([st], settings, pixels=stages)
    dots = dots_list[0]
    if not stages:
        return dots
    rows, cols, _ = got
    pruned = np.zeros_like(st["eroded"])
    pruned[rows, cols] = 255
    return ThresholdStages(gray=st["gray"], enhanced=st["enhanced"],
                           background_removed=st["flat"], binary=st["binary"],
                           dilated=st["dilated"], eroded=st["eroded"], pruned=pruned,
                           level=st["level"], offset=st["offset"], dots=dots)


def detect_dots(gray: np.ndarray, settings: DetectionSettings | None = None, *,
                view: str | None = None) -> Dots:
    """Find the painted dots in one image.

    Parameters
    ----------
    gray : (h, w) or (h, w, 3) ndarray
        The image (colour is converted to grey).
    settings : DetectionSettings, optional
    view : str, optional
        Selects the region of interest ``settings.rois[view]``.

    Returns
    -------
    Dots
        Centroids (n, 2) in full-image (u, v) pixels and per-dot measures.

    Examples
    --------
    >>> img = np.zeros((40, 40), np.uint8)
    >>> img = cv2.circle(img, (20, 15), 4, 255, -1)
    >>> dots = detect_dots(img, DetectionSettings(min_area=5))
    >>> np.round(dots.centroids, 2).tolist()
    [[20.0, 15.0]]
    """
    return _detect(gray, settings or DetectionSettings(), view, stages=False)


def threshold_stages(gray: np.ndarray, settings: DetectionSettings | None = None, *,
                     view: str | None = None) -> ThresholdStages:
    """The intermediate images of :func:`detect_dots` (same arguments), for a live preview."""
    return _detect(gray, settings or DetectionSettings(), view, stages=True)
