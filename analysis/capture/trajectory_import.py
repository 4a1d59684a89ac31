"""Trajectories from other capture systems (Vicon, Qualisys, Optotrak, EMA): C3D or CSV.

A lab with 3D marker data of its own can run segmentation, targets, clustering
and the database without our video capture: :func:`import_trajectories` reads
a C3D or CSV file, maps its marker names onto P1..P4 (``P1=UL``), resamples it
to the session's frame rate, expresses it in the head frame (given, or fitted
per frame to named reference markers) and stores it as the session's
``trajectories``, with the same arrays and metadata keys as
:func:`~analysis.capture.reconstruct.reconstruct_session`.

Files accepted
--------------
- **C3D** (``.c3d``, read with the pure-Python ``c3d`` package): the POINT
  group's labels, rate and units (``mm``, ``cm`` or ``m``; converted to mm);
  a sample whose residual is negative (the C3D "invalid" mark) is missing. The
  per-sample residual becomes ``residual_mm``.
- **CSV** (``.csv``, comma-separated, a header row, UTF-8), in one of two layouts:

  - *wide*: a ``frame`` or ``time_s`` column, then ``NAME_x, NAME_y, NAME_z``
    per marker (``NAME.x`` and upper-case ``X`` are accepted too);
  - *long*: columns ``marker, x, y, z`` and ``frame`` or ``time_s`` (other
    columns such as ``residual_mm`` are kept when named so, else ignored): the
    layout of our own ``trajectories.csv`` export.

  An empty cell is a missing sample. With ``time_s`` the sampling rate is the
  median step; with ``frame`` only, it must be given (``rate``). Units are mm
  unless told (``units``).

Time and resampling
-------------------
A sample's session time is its time on the file's clock (``time_s``, or
``frame`` / rate; a C3D file's first sample is at 0) plus ``start_s`` (default 0:
the capture started with the audio). Each coordinate is interpolated at the session frames
``k / fps`` by a cubic spline through its valid samples (exact where the
frames coincide with samples); a session frame falls in a gap, and stays NaN,
when the valid samples around it are more than ``max_gap_s`` apart (default:
one sample period, i.e. never across a missing sample) or it is outside the
samples. A frame interpolated across missing samples (a shorter gap) is flagged
``filled``. Before resampling to a lower rate the data are low-passed at 0.4
times the session rate (zero-phase Butterworth, per run of valid samples).
"""

from __future__ import annotations

import csv
import io
import math
import shutil
import tempfile
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from analysis.errors import WorkbenchError
from analysis.markers import FIDUCIALS, REFERENCE_POINTS, TRACK_FLAGS

__all__ = ["MarkerData", "read_c3d", "read_trajectory_csv", "read_marker_file",
           "parse_mapping", "resample", "ImportedTrajectories", "imported_trajectories",
           "import_trajectories"]

_UNITS = {"mm": 1.0, "cm": 10.0, "m": 1000.0}


@dataclass
class MarkerData:
    """3D marker samples as read from a file.

    Attributes
    ----------
    names : list of str
        Marker labels as the file gives them.
    points : (n_samples, n_markers, 3) ndarray
        mm, NaN where missing.
    rate : float
        Samples per second.
    residual : (n_samples, n_markers) ndarray
        The file's per-sample residual, mm (NaN when it has none).
    path : Path
    format : str
        ``'c3d'``, ``'csv-wide'`` or ``'csv-long'``.
    """

    names: list[str]
    points: np.ndarray
    rate: float
    residual: np.ndarray
    path: Path
    format: str
    t_first: float = 0.0
    """Time of the first sample on the file's own clock, s (its first ``time_s``, or
    first ``frame`` / rate; 0 for C3D)."""

    def column(self, name: str) -> int:
        """Index of marker `name`; a WorkbenchError naming the file and the marker if absent."""
        try:
            return self.names.index(name)
        except ValueError:
            shown = ", ".join(self.names[:30]) + (" ..." if len(self.names) > 30 else "")
            raise WorkbenchError(f"no marker '{name}' in the file (it has: {shown})",
                                 path=self.path) from None


def _printable(names: list[str], what: str, path: Path, line: int | None) -> None:
    """A WorkbenchError for the first of `names` holding a control character (a line break
    inside quotes, say): names are shown in one-line messages."""
    bad = next((n for n in names if not n.isprintable()), None)
    if bad is not None:
        raise WorkbenchError(f"the {what} {bad!r} holds a control character", path=path,
                             line=line)


# -- readers --------------------------------------------------------------------------------

def read_c3d(path: str | Path) -> MarkerData:
    """Read the 3D points of a C3D file (POINT group), in mm.

    Raises
    ------
    WorkbenchError
        When the file cannot be read as C3D, holds no 3D points, or has units
        other than mm, cm or m.
    """
    import c3d

    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise WorkbenchError(f"cannot read the file: {exc.strerror or exc}", path=path) from None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            reader = c3d.Reader(io.BytesIO(raw))
            n_used = int(reader.point_used)
            labels = [str(s).strip() for s in reader.point_labels][:n_used]
            rate = float(reader.point_rate)
            units_param = reader.get("POINT:UNITS")
            units = units_param.string_value.strip().lower() if units_param is not None else "mm"
            frames = [p for _, p, _ in reader.read_frames(copy=True)]
    except Exception as exc:      # the c3d package raises many kinds on a bad file
        raise WorkbenchError(f"not a readable C3D file ({type(exc).__name__}: {exc})",
                             path=path) from None
    if n_used == 0 or not frames:
        raise WorkbenchError("the C3D file holds no 3D points", path=path)
    if units not in _UNITS:
        raise WorkbenchError(f"C3D point units {units!r} are not mm, cm or m", path=path)
    if not (math.isfinite(rate) and rate > 0):
        raise WorkbenchError(f"C3D point rate {rate!r} is not positive", path=path)
    if len(labels) < n_used:
        labels += [f"M{i + 1}" for i in range(len(labels), n_used)]
    data = np.stack(frames).astype(float)                 # (n, m, 5): x, y, z, residual, cameras
    invalid = data[:, :, 3] < 0
    scale = _UNITS[units]
    points = data[:, :, :3] * scale
    points[invalid] = np.nan
    residual = np.where(invalid, np.nan, data[:, :, 3] * scale)
    return MarkerData(names=labels, points=points, rate=rate, residual=residual, path=path,
                      format="c3d")


def _float(cell: str, path: Path, line: int, column: str) -> float:
    cell = cell.strip()
    if cell == "" or cell.lower() in ("nan", "na"):
        return math.nan
    try:
        return float(cell)
    except ValueError:
        raise WorkbenchError(f"column '{column}': {cell!r} is not a number", path=path,
                             line=line) from None


_AXIS_SUFFIXES = {"_x": 0, "_y": 1, "_z": 2, ".x": 0, ".y": 1, ".z": 2, ":x": 0, ":y": 1, ":z": 2}


def read_trajectory_csv(path: str | Path, *, rate: float | None = None,
                        units: str = "mm") -> MarkerData:
    """Read marker trajectories from a CSV file (wide or long layout; module docstring).

    Parameters
    ----------
    path : str or Path
    rate : float, optional
        Samples per second; required when the file has ``frame`` and no ``time_s``.
    units : {'mm', 'cm', 'm'}

    Raises
    ------
    WorkbenchError
        Naming the file and line: no header, neither ``frame`` nor ``time_s``,
        no marker columns, a cell that is not a number, times not increasing,
        an unknown rate.
    """
    path = Path(path)
    if units not in _UNITS:
        raise WorkbenchError(f"units must be mm, cm or m, got {units!r}")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise WorkbenchError(f"cannot read the file as UTF-8 text: {exc}", path=path) from None
    rows = list(csv.reader(io.StringIO(text)))
    rows = [r for r in rows if any(c.strip() for c in r)]
    if len(rows) < 2:
        raise WorkbenchError("expected a header row and at least one row of samples", path=path)
    header = [h.strip() for h in rows[0]]
    _printable(header, "column name", path, 1)
    lower = [h.lower() for h in header]
    if "time_s" not in lower and "frame" not in lower:
        raise WorkbenchError(f"no 'frame' or 'time_s' column (header: {', '.join(header)})",
                             path=path, line=1)
    scale = _UNITS[units]
    body = rows[1:]
    for i, r in enumerate(body):
        if len(r) < len(header):
            raise WorkbenchError(f"{len(r)} cells for {len(header)} columns", path=path,
                                 line=i + 2)
    if {"marker", "x", "y", "z"} <= set(lower):
        fmt = "csv-long"
        cm, cx, cy, cz = (lower.index(k) for k in ("marker", "x", "y", "z"))
        cres = lower.index("residual_mm") if "residual_mm" in lower else None
        keycol = lower.index("time_s") if "time_s" in lower else lower.index("frame")
        keys = np.array([_float(r[keycol], path, i + 2, header[keycol]) for i, r in enumerate(body)])
        if not np.isfinite(keys).all():
            raise WorkbenchError(f"an empty '{header[keycol]}' cell", path=path,
                                 line=int(np.flatnonzero(~np.isfinite(keys))[0]) + 2)
        names = list(dict.fromkeys(r[cm].strip() for r in body))
        _printable(names, "marker name", path, None)
        if "" in names:
            raise WorkbenchError("an empty 'marker' cell", path=path,
                                 line=[r[cm].strip() for r in body].index("") + 2)
        uniq = np.unique(keys)
        points = np.full((len(uniq), len(names), 3), np.nan)
        residual = np.full((len(uniq), len(names)), np.nan)
        row_of = np.searchsorted(uniq, keys)
        col_of = {n: j for j, n in enumerate(names)}
        for i, r in enumerate(body):
            j = col_of[r[cm].strip()]
            points[row_of[i], j] = [_float(r[c], path, i + 2, header[c]) for c in (cx, cy, cz)]
            if cres is not None:
                residual[row_of[i], j] = _float(r[cres], path, i + 2, header[cres])
        key_name = lower[keycol]
    else:
        fmt = "csv-wide"
        columns: dict[str, list[int | None]] = {}
        for c, h in enumerate(header):
            hl = h.lower()
            for suffix, axis in _AXIS_SUFFIXES.items():
                if hl.endswith(suffix) and len(h) > len(suffix):
                    columns.setdefault(h[:-len(suffix)], [None, None, None])[axis] = c
                    break
        names = [n for n, cols in columns.items() if all(c is not None for c in cols)]
        partial = [n for n, cols in columns.items() if any(c is None for c in cols)]
        if partial:
            raise WorkbenchError(f"marker '{partial[0]}' lacks one of its _x, _y, _z columns",
                                 path=path, line=1)
        if not names:
            raise WorkbenchError("no marker columns: expected NAME_x, NAME_y, NAME_z (wide) "
                                 "or marker, x, y, z (long)", path=path, line=1)
        keycol = lower.index("time_s") if "time_s" in lower else lower.index("frame")
        key_name = lower[keycol]
        keys = np.array([_float(r[keycol], path, i + 2, header[keycol]) for i, r in enumerate(body)])
        if not np.isfinite(keys).all():
            raise WorkbenchError(f"an empty '{header[keycol]}' cell", path=path,
                                 line=int(np.flatnonzero(~np.isfinite(keys))[0]) + 2)
        points = np.array([[[_float(r[c], path, i + 2, header[c]) for c in columns[n]]
                            for n in names] for i, r in enumerate(body)], dtype=float)
        residual = np.full(points.shape[:2], np.nan)
        uniq = keys
    steps = np.diff(uniq)
    if (steps <= 0).any():
        bad = int(np.flatnonzero(steps <= 0)[0])
        raise WorkbenchError(f"'{key_name}' does not increase (row {bad + 2} to {bad + 3})",
                             path=path)
    if key_name == "time_s":
        if len(uniq) < 2:
            raise WorkbenchError("one sample: the sampling rate cannot be told", path=path)
        step = float(np.median(steps))
        file_rate = float(f"{1.0 / step:.6g}")       # times written to a few decimals
        step = 1.0 / file_rate
        if rate is not None and abs(rate - file_rate) > 1e-3 * rate:
            raise WorkbenchError(f"the times say {file_rate:g} samples/s, not {rate:g}", path=path)
        _check_span(float(uniq[-1] - uniq[0]), key_name, path)
        index = np.rint((uniq - uniq[0]) / step).astype(int)
        t_first = float(uniq[0])
    else:
        if rate is None:
            raise WorkbenchError("the file numbers frames and gives no time_s: give its "
                                 "sampling rate (--rate)", path=path)
        file_rate = float(rate)
        _check_span(float(uniq[-1] - uniq[0]) / file_rate, key_name, path)
        index = np.rint(uniq - uniq[0]).astype(int)
        t_first = float(uniq[0]) / file_rate
    n = int(index[-1]) + 1
    full = np.full((n, len(names), 3), np.nan)
    full[index] = points * scale
    res = np.full((n, len(names)), np.nan)
    res[index] = residual * (scale if fmt == "csv-long" else 1.0)
    return MarkerData(names=names, points=full, rate=file_rate, residual=res, path=path,
                      format=fmt, t_first=t_first)


MAX_SPAN_S = 6 * 3600.0
"""Longest time a trajectory file may span: a session lasts minutes; more is a wrong time,
frame number or unit (read as is, it would fill memory with empty samples)."""


def _check_span(span_s: float, key_name: str, path: Path) -> None:
    if not span_s <= MAX_SPAN_S:
        raise WorkbenchError(f"the samples span {span_s:.6g} s by their '{key_name}' column, "
                             f"more than {MAX_SPAN_S / 3600:g} hours: is a time or frame number "
                             "wrong, or in another unit?", path=path)


def read_marker_file(path: str | Path, *, rate: float | None = None,
                     units: str | None = None) -> MarkerData:
    """:func:`read_c3d` or :func:`read_trajectory_csv` by the file's suffix."""
    path = Path(path)
    if not path.is_file():
        raise WorkbenchError("file not found", path=path)
    suffix = path.suffix.lower()
    if suffix == ".c3d":
        data = read_c3d(path)
        if rate is not None and abs(rate - data.rate) > 1e-6 * data.rate:
            raise WorkbenchError(f"the C3D file says {data.rate:g} samples/s, not {rate:g}",
                                 path=path)
        if units is not None and units != "mm":
            raise WorkbenchError("a C3D file names its own units (--units is for CSV)",
                                 path=path)
        return data
    if suffix in (".csv", ".txt"):
        return read_trajectory_csv(path, rate=rate, units=units or "mm")
    raise WorkbenchError(f"unknown trajectory file type '{path.suffix}' (expected .c3d or .csv)",
                         path=path)


def parse_mapping(text: str | Sequence[str] | dict[str, str], *, what: str = "--map"
                  ) -> dict[str, str]:
    """``"P1=UL,P2=LC"`` (or a list of ``"P1=UL"``, or a dict) as ``{"P1": "UL", ...}``.

    A bare name ``"LFHD"`` maps to itself.
    """
    if isinstance(text, dict):
        return {str(k).strip(): str(v).strip() for k, v in text.items()}
    items = text.split(",") if isinstance(text, str) else list(text)
    out: dict[str, str] = {}
    for item in (i.strip() for i in items):
        if not item:
            continue
        ours, _, theirs = item.partition("=")
        ours, theirs = ours.strip(), (theirs.strip() if _ else ours.strip())
        if not ours or not theirs:
            raise WorkbenchError(f"{what}: {item!r} is not NAME=FILE_MARKER")
        if ours in out:
            raise WorkbenchError(f"{what}: {ours} is mapped twice")
        out[ours] = theirs
    return out


# -- resampling -----------------------------------------------------------------------------

def _lowpass_runs(x: np.ndarray, rate: float, cutoff: float) -> np.ndarray:
    """Zero-phase low-pass of each run of finite samples of the columns of ``x`` (n, k)."""
    from scipy.signal import butter, sosfiltfilt

    sos = butter(4, cutoff / (rate / 2), output="sos")
    out = x.copy()
    for c in range(x.shape[1]):
        ok = np.isfinite(x[:, c])
        edges = np.flatnonzero(np.diff(np.r_[0, ok.astype(int), 0]))
        for a, b in zip(edges[::2], edges[1::2]):
            if b - a > 27:                                   # sosfiltfilt's default padding
                out[a:b, c] = sosfiltfilt(sos, x[a:b, c])
    return out


def resample(points: np.ndarray, rate: float, times: np.ndarray, *, t_first: float = 0.0,
             max_gap_s: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Resample trajectories to other instants, leaving long gaps empty.

    Parameters
    ----------
    points : (n_samples, n_markers, 3) ndarray
        NaN where missing; sample i is at ``t_first + i / rate``.
    rate : float
    times : (n_out,) ndarray
        Instants wanted, s.
    t_first : float
    max_gap_s : float, optional
        Longest span between two valid samples to interpolate across, s
        (default one sample period: never across a missing sample).

    Returns
    -------
    out : (n_out, n_markers, 3) ndarray
        NaN in gaps and outside the samples.
    filled : (n_out, n_markers) bool ndarray
        Interpolated across missing samples (a gap shorter than `max_gap_s`).

    Examples
    --------
    >>> x = np.arange(10.0)[:, None, None] * np.ones((1, 1, 3))
    >>> x[4:6] = np.nan
    >>> out, filled = resample(x, 10.0, np.array([0.25, 0.45, 0.85]))
    >>> out[:, 0, 0].round(3).tolist(), filled[:, 0].tolist()
    ([2.5, nan, 8.5], [False, False, False])
    """
    from scipy.interpolate import make_interp_spline

    points = np.asarray(points, dtype=float)
    times = np.asarray(times, dtype=float)
    n, m, _ = points.shape
    period = 1.0 / rate
    max_gap = period if max_gap_s is None else max(float(max_gap_s), period)
    flat = points.reshape(n, m * 3)
    out = np.full((len(times), m * 3), np.nan)
    filled = np.zeros((len(times), m), dtype=bool)
    src_t = t_first + np.arange(n) * period
    for j in range(m):
        ok = np.isfinite(flat[:, 3 * j:3 * j + 3]).all(axis=1)
        if ok.sum() < 2:                       # one sample: kept at its own instant only
            at = np.abs(times - src_t[ok][:, None]).min(axis=0) <= 1e-6 * period if ok.any() \
                else np.zeros(len(times), dtype=bool)
            out[at, 3 * j:3 * j + 3] = flat[ok, 3 * j:3 * j + 3][0]
            continue
        ts, vs = src_t[ok], flat[ok, 3 * j:3 * j + 3]
        k = min(3, len(ts) - 1)
        spline = make_interp_spline(ts, vs, k=k)
        tol = 1e-6 * period
        i = np.searchsorted(ts, times + tol, side="right")       # ts[i - 1] <= time (+ tol)
        lo = ts[np.clip(i - 1, 0, len(ts) - 1)]
        hi = ts[np.clip(i, 0, len(ts) - 1)]
        on_sample = (i > 0) & (np.abs(times - lo) <= tol)
        inside = (i > 0) & ((i < len(ts)) | on_sample)
        span = np.where(on_sample, 0.0, hi - lo)
        use = inside & (span <= max_gap + 1e-9)
        out[use, 3 * j:3 * j + 3] = spline(times[use])
        filled[use, j] = span[use] > period + 1e-9
    return out.reshape(len(times), m, 3), filled


# -- into the session's trajectories --------------------------------------------------------

@dataclass
class ImportedTrajectories:
    """What :func:`imported_trajectories` made: the arrays and meta ``reconstruct`` stores."""

    arrays: dict[str, np.ndarray]
    meta: dict[str, Any]
    markers: list[str]
    n_frames: int
    missing: dict[str, int]
    """Per marker, session frames without a position."""


def imported_trajectories(data: MarkerData, mapping: dict[str, str], fps: float, *,
                          reference: dict[str, str] | None = None,
                          helmet: dict[str, np.ndarray] | None = None,
                          n_frames: int | None = None, start_s: float = 0.0,
                          max_gap_s: float | None = None) -> ImportedTrajectories:
    """Map, resample and take `data` into the head frame, as the session's trajectories.

    Parameters
    ----------
    data : MarkerData
    mapping : dict
        ``{our name: file marker}``; P1..P4 required, P2b optional, others kept too.
    fps : float
        The session's frame rate.
    reference : dict, optional
        ``{name: file marker}`` of markers rigid with the head. Absent: the data
        are already in the head frame (``head_R`` identity). Given: the head pose
        is fitted per frame (:func:`~analysis.capture.headframe.fit_head_poses`,
        Kabsch with outlier check) to the model of these markers: the points of
        `helmet` for names it holds (``R1=LFHD``, our helmet's R1), else the
        markers' own layout in the first frame where all of them are seen (the
        head frame then has the capture system's axes at that frame, origin at
        their centroid).
    helmet : dict, optional
        ``{name: (3,)}`` head-frame positions (the session's ``helmet.json``).
    n_frames : int, optional
        Session frames wanted (default: as many as the file covers).
    start_s : float
        Session time of the file clock's zero (module docstring).
    max_gap_s : float, optional
        As in :func:`resample`.

    Returns
    -------
    ImportedTrajectories

    Raises
    ------
    WorkbenchError
        Naming the file and the marker: a marker not in the file, a mapped
        marker never seen, fewer than three reference markers, no frame with
        all reference markers (for a model from the data).
    """
    from analysis.capture.headframe import fit_head_poses, to_head_frame
    from analysis.capture.reconstruct import inputs_digest

    missing_fid = [m for m in FIDUCIALS if m not in mapping]
    if missing_fid:
        raise WorkbenchError(f"the marker map gives no {', '.join(missing_fid)} "
                             f"(e.g. --map P1=UL,P2=LC,P3=LL,P4=CH)")
    reference = dict(reference or {})
    overlap = set(mapping) & set(reference)
    if overlap:
        raise WorkbenchError(f"{sorted(overlap)[0]} is both a face marker and a reference")
    ours = list(mapping) + list(reference)
    cols = [data.column(mapping.get(n) or reference[n]) for n in ours]
    for name, c in zip(ours, cols):
        if not np.isfinite(data.points[:, c]).all(axis=1).any():
            raise WorkbenchError(f"marker '{data.names[c]}' ({name}) has no valid sample",
                                 path=data.path)
    raw = data.points[:, cols]
    t_first = start_s + data.t_first
    duration = (len(raw) - 1) / data.rate
    if n_frames is None:
        n_frames = int(math.floor((t_first + duration) * fps + 1e-9)) + 1
    if n_frames < 1:
        raise WorkbenchError("the file ends before the session's first frame", path=data.path)
    times = np.arange(n_frames) / fps
    if data.rate > fps * 1.25:
        raw = _lowpass_runs(raw.reshape(len(raw), -1), data.rate, 0.4 * fps).reshape(raw.shape)
    world, filled = resample(raw, data.rate, times, t_first=t_first, max_gap_s=max_gap_s)
    res_src = data.residual[:, cols][:, :, None].repeat(3, axis=2)
    res_mm = resample(np.nan_to_num(res_src, nan=0.0), data.rate, times, t_first=t_first,
                      max_gap_s=max_gap_s)[0][:, :, 0]
    res_mm[np.isnan(world[..., 0])] = np.nan
    if np.isnan(data.residual[:, cols]).all():
        res_mm[:] = np.nan
    n_ref = len(reference)
    head_model_note = "given: the file is in the head frame"
    if n_ref:
        if n_ref < 3:
            raise WorkbenchError(f"{n_ref} reference marker(s): the head pose needs at least "
                                 "three rigid with the head")
        ref_world = world[:, len(mapping):]
        names = list(reference)
        if helmet is not None and all(n in helmet for n in names):
            model = np.array([helmet[n] for n in names], dtype=float)
            head_model_note = f"fitted per frame to {', '.join(names)} of helmet.json"
        else:
            seen = np.isfinite(ref_world).all(axis=(1, 2))
            if not seen.any():
                raise WorkbenchError("no frame shows all the reference markers "
                                     f"({', '.join(reference.values())}) at once", path=data.path)
            k0 = int(np.flatnonzero(seen)[0])
            model = ref_world[k0] - ref_world[k0].mean(axis=0)
            head_model_note = (f"fitted per frame to {', '.join(reference.values())} as laid "
                               f"out at session frame {k0} (capture axes, origin at their centroid)")
        poses = fit_head_poses(model, ref_world)
        R, t, rms = poses.R, poses.t, poses.rms
        head = to_head_frame(world, R, t)
        rejected_ref = poses.rejected
    else:
        R = np.repeat(np.eye(3)[None], n_frames, axis=0)
        t = np.zeros((n_frames, 3))
        rms = np.zeros(n_frames)
        head = world.copy()
        rejected_ref = np.zeros((n_frames, 0), dtype=bool)
    flags = (np.where(np.isnan(head[..., 0]), TRACK_FLAGS["missing"], 0)
             | np.where(filled & np.isfinite(head[..., 0]), TRACK_FLAGS["filled"], 0))
    rejected = np.zeros((n_frames, len(REFERENCE_POINTS)), dtype=bool)
    meta = {"markers": ours, "fps": float(fps), "views": [],
            "world_frame": f"the coordinates of {data.path.name}",
            "n_rejected": int(rejected_ref.sum()),
            "frames_without_pose": int(np.isnan(t[:, 0]).sum()),
            "inputs": inputs_digest({}, {}),
            "imported": {"file": data.path.name, "format": data.format,
                         "rate": data.rate, "start_s": float(start_s),
                         "map": dict(mapping), "reference": reference,
                         "head_frame": head_model_note,
                         "max_gap_s": None if max_gap_s is None else float(max_gap_s)}}
    arrays = {"head": head, "world": world,
              "residual_px": np.full(head.shape[:2], np.nan), "residual_mm": res_mm,
              "head_R": R, "head_t": t, "rejected": rejected, "head_rms_mm": rms,
              "flags": flags.astype(np.uint8)}
    missing = {n: int(np.isnan(head[:, j, 0]).sum()) for j, n in enumerate(ours)}
    return ImportedTrajectories(arrays=arrays, meta=meta, markers=ours, n_frames=n_frames,
                                missing=missing)


def _default_helmet() -> Path:
    return Path(__file__).resolve().parents[2] / "resources" / "helmet.json"


def import_trajectories(folder: str | Path, file: str | Path, mapping: dict[str, str], *,
                        reference: dict[str, str] | None = None, fps: float | None = None,
                        rate: float | None = None, units: str | None = None,
                        start_s: float = 0.0, max_gap_s: float | None = None,
                        audio: str | Path | None = None, prompts: Sequence[str] = (),
                        helmet: str | Path | None = None, replace: bool = False):
    """Import a C3D or CSV file's trajectories into a session (made when `folder` holds none).

    An existing session (``session.json`` there) keeps its frame rate and gets
    the trajectories (refused when it has some, unless `replace`). Otherwise
    `folder` (absent or empty) becomes a session without video: ``session.json``
    with ``"cameras": {}``, the frame rate `fps` (default 50), the audio file
    copied in (segmentation needs it), the prompts, a copy of the helmet file
    (`helmet`, default the workbench's), and ``project.sqlite`` with the
    trajectories. Nothing is written when anything is wrong.

    Returns
    -------
    (Session, ImportedTrajectories)

    Raises
    ------
    WorkbenchError
        A bad file, a missing marker, a folder that is not empty, a session
        that already has trajectories.
    """
    from analysis.session.manifest import MANIFEST_NAME, load_helmet, load_session
    from analysis.session.store import open_store

    folder = Path(folder)
    data = read_marker_file(file, rate=rate, units=units)
    existing = (folder / MANIFEST_NAME).is_file()
    if existing:
        session = load_session(folder)
        if fps is not None and abs(fps - session.fps) > 1e-9:
            raise WorkbenchError(f"the session runs at {session.fps:g} frames/s, not {fps:g}",
                                 path=session.manifest_path)
        if audio is not None or prompts or helmet is not None:
            raise WorkbenchError("--audio, --prompts and --helmet are for a new session; this "
                                 "one has its own session.json", path=session.manifest_path)
        n_frames = session.extra.get("n_frames") if not session.cameras else None
        imported = imported_trajectories(data, mapping, session.fps, reference=reference,
                                         helmet=session.helmet, n_frames=n_frames,
                                         start_s=start_s, max_gap_s=max_gap_s)
        with open_store(session) as store:
            if store.get_arrays("trajectories") is not None and not replace:
                raise WorkbenchError("the session already has trajectories (give --replace to "
                                     "replace them)", path=session.project_path)
            store.put_arrays("trajectories", imported.arrays, imported.meta)
            store.log("import-trajectories", _log_line(data, imported))
        return session, imported

    if folder.exists() and (not folder.is_dir() or any(folder.iterdir())):
        raise WorkbenchError("neither a session (no session.json) nor an empty folder for a "
                             "new one", path=folder)
    fps = 50.0 if fps is None else float(fps)
    if not (math.isfinite(fps) and 0 < fps <= 1000):
        raise WorkbenchError(f"frame rate must be between 0 and 1000, got {fps!r}")
    helmet_src = Path(helmet) if helmet is not None else _default_helmet()
    helmet_points = load_helmet(helmet_src)
    audio_src = None
    if audio is not None:
        audio_src = Path(audio)
        if not audio_src.is_file():
            raise WorkbenchError("audio file not found", path=audio_src)
    imported = imported_trajectories(data, mapping, fps, reference=reference,
                                     helmet=helmet_points, start_s=start_s, max_gap_s=max_gap_s)
    parent = folder.resolve().parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}-", dir=parent))
    try:
        import json

        shutil.copyfile(helmet_src, tmp / "helmet.json")
        manifest: dict[str, Any] = {"version": 1, "fps": fps, "cameras": {},
                                    "audio": None, "helmet": "helmet.json",
                                    "prompts": list(prompts), "markers": imported.markers,
                                    "n_frames": imported.n_frames,
                                    "created_by": f"visemes import-trajectories {data.path.name}"}
        if audio_src is not None:
            name = "audio" + audio_src.suffix.lower()
            shutil.copyfile(audio_src, tmp / name)
            manifest["audio"] = name
        (tmp / MANIFEST_NAME).write_text(json.dumps(manifest, indent=1, ensure_ascii=False) + "\n",
                                         encoding="utf-8")
        session = load_session(tmp)
        with open_store(session) as store:
            store.put_arrays("trajectories", imported.arrays, imported.meta)
            store.log("import-trajectories", _log_line(data, imported))
        if folder.exists():
            folder.rmdir()
        tmp.rename(folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return load_session(folder), imported


def _log_line(data: MarkerData, imported: ImportedTrajectories) -> str:
    gaps = ", ".join(f"{n} {k}" for n, k in imported.missing.items() if k)
    return (f"{data.path.name} ({data.format}, {data.points.shape[0]} samples at {data.rate:g}/s) "
            f"-> {imported.n_frames} frames, {len(imported.markers)} markers"
            + (f"; frames without a position: {gaps}" if gaps else ""))
