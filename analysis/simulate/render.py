"""Images a camera would record of the simulated speaker.

A frame is built from whole-frame numpy and OpenCV operations, never a loop over
pixels: the head's ellipsoids are ray-cast at quarter resolution and shaded
(skin, lips, eyes), upsampled, then the helmet bars, the mouth opening with the
teeth, specular highlights, and the painted dots (analytically anti-aliased by
4 x 4 supersampling over small patches, foreshortened as ellipses) are drawn;
then blur and sensor noise. Distractors the detector must reject: highlights
of other shapes and sizes, the teeth, the helmet bars and their bright edges,
noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from analysis.animation.tmj import JawPose
from analysis.simulate.cameras import TruthCamera
from analysis.simulate.geometry import (HEAD_SHAPES, ellipsoid_normals, occluded,
                                         ray_ellipsoids)

_SUB = (np.arange(4) - 1.5) / 4.0
LIGHT = np.array([0.35, 0.75, 0.6]) / np.linalg.norm([0.35, 0.75, 0.6])
EYES = np.array([[32.0, 24.0, 78.0], [-32.0, 24.0, 78.0]])
_BOX = ((-78.0, 78.0), (-100.0, 122.0), (-97.0, 112.0))   # head-frame bounds of HEAD_SHAPES

# Helmet bars as chains of reference points (head frame): forehead band, side rods, visor.
HELMET_BARS = (("R1", "R2", "R3", "R4", "R5", "R6", "R7"),
               ("R7", "R8", "R9", "R10"), ("R1", "R11", "R12", "R13"),
               ("R3", "R15", "R14", "R5"))


@dataclass(frozen=True)
class Look:
    """How a scene looks beyond its geometry (the defaults: the nominal scene).

    Attributes
    ----------
    skin_albedo : float
        Multiplies the brightness of the head.
    light_azimuth_deg : float
        The light turned about the vertical.
    mouth_detail : bool
        Lower teeth, tongue and moist glints inside the open mouth.
    bar_edge_grey : float
        Grey of the helmet bars' bright edge.
    """

    skin_albedo: float = 1.0
    light_azimuth_deg: float = 0.0
    mouth_detail: bool = False
    bar_edge_grey: float = 172.0

    @property
    def light(self) -> np.ndarray:
        """Unit direction towards the light (world frame)."""
        if self.light_azimuth_deg == 0.0:
            return LIGHT
        a = np.radians(self.light_azimuth_deg)
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]) @ LIGHT


@dataclass
class DotSet:
    """Ellipses to paint: ``(n,)`` arrays except ``centres`` ``(n, 2)`` and ``minor_dir`` ``(n, 2)``."""

    centres: np.ndarray
    radius: np.ndarray
    ratio: np.ndarray
    minor_dir: np.ndarray
    value: np.ndarray


def draw_dots(image: np.ndarray, dots: DotSet) -> None:
    """Paint anti-aliased ellipses into a float32 image in place.

    Coverage of each pixel (pixel centres at integer coordinates, as OpenCV) is
    the fraction of its 4 x 4 sub-samples inside the ellipse; the pixel becomes
    ``(1 - c) * old + c * value``.

    Parameters
    ----------
    image : (h, w) float32 ndarray
    dots : DotSet
        Major radius ``radius`` px, minor radius ``radius * ratio`` along ``minor_dir``.
    """
    if len(dots.centres) == 0:
        return
    h, w = image.shape
    half = int(np.ceil(dots.radius.max())) + 2
    grid = np.arange(-half, half + 1)
    base = np.floor(dots.centres + 0.5).astype(int)                        # (n, 2)
    gx = base[:, 0, None] + grid[None, :]                                   # (n, P)
    gy = base[:, 1, None] + grid[None, :]
    sx = gx[:, :, None] + _SUB[None, None, :] - dots.centres[:, 0, None, None]   # (n, P, S)
    sy = gy[:, :, None] + _SUB[None, None, :] - dots.centres[:, 1, None, None]
    b = dots.minor_dir
    # along the minor (b) and major (a = b rotated) axes; (n, Py, Px, Sy, Sx)
    db = (b[:, 0, None, None, None, None] * sx[:, None, :, None, :]
          + b[:, 1, None, None, None, None] * sy[:, :, None, :, None])
    da = (-b[:, 1, None, None, None, None] * sx[:, None, :, None, :]
          + b[:, 0, None, None, None, None] * sy[:, :, None, :, None])
    r = dots.radius[:, None, None, None, None]
    q = np.maximum(dots.ratio, 0.05)[:, None, None, None, None]
    inside = (da / r) ** 2 + (db / (r * q)) ** 2 <= 1.0
    cov = inside.mean(axis=(3, 4), dtype=np.float32)                       # (n, Py, Px)
    yy = np.broadcast_to(gy[:, :, None], cov.shape)
    xx = np.broadcast_to(gx[:, None, :], cov.shape)
    keep = (cov > 0) & (yy >= 0) & (yy < h) & (xx >= 0) & (xx < w)
    yy, xx, c = yy[keep], xx[keep], cov[keep]
    val = np.broadcast_to(dots.value[:, None, None], cov.shape)[keep]
    image[yy, xx] = image[yy, xx] * (1 - c) + val * c


def draw_blobs(image: np.ndarray, centres: np.ndarray, sigma_major: np.ndarray,
               sigma_minor: np.ndarray, angle: np.ndarray, gain: np.ndarray) -> None:
    """Add soft elliptical Gaussian highlights to a float32 image in place.

    Parameters
    ----------
    centres : (n, 2) ndarray
    sigma_major, sigma_minor, angle, gain : (n,) ndarrays
        Gaussian widths in px, orientation of the major axis (radians), peak added value.
    """
    if len(centres) == 0:
        return
    h, w = image.shape
    half = int(np.ceil(3 * sigma_major.max())) + 1
    grid = np.arange(-half, half + 1)
    base = np.floor(centres + 0.5).astype(int)
    gx = base[:, 0, None] + grid[None, :]
    gy = base[:, 1, None] + grid[None, :]
    dx = (gx - centres[:, 0, None])[:, None, :]
    dy = (gy - centres[:, 1, None])[:, :, None]
    c, s = np.cos(angle)[:, None, None], np.sin(angle)[:, None, None]
    u = c * dx + s * dy
    v = -s * dx + c * dy
    g = gain[:, None, None] * np.exp(-0.5 * ((u / sigma_major[:, None, None]) ** 2
                                             + (v / sigma_minor[:, None, None]) ** 2))
    yy = np.broadcast_to(gy[:, :, None], g.shape)
    xx = np.broadcast_to(gx[:, None, :], g.shape)
    keep = (yy >= 0) & (yy < h) & (xx >= 0) & (xx < w) & (g > 0.5)
    image[yy[keep], xx[keep]] += g[keep].astype(np.float32)


class CameraRenderer:
    """Renders one camera's frames.

    The pixel rays of the quarter-resolution background grid are computed once
    (through the lens distortion, with ``cv2.undistortPoints``).

    Parameters
    ----------
    camera : TruthCamera
    scale : int
        Background ray-casting subsampling (4: one ray per 4 x 4 pixels).
    look : Look, optional
        Skin, light, mouth and bars of the scene.
    """

    def __init__(self, camera: TruthCamera, *, scale: int = 4, look: Look | None = None):
        self.camera = camera
        self.look = look or Look()
        self.scale = scale
        w, h = camera.size
        self.size = (w, h)
        gx = np.arange(w // scale) * scale + (scale - 1) / 2
        gy = np.arange(h // scale) * scale + (scale - 1) / 2
        px = np.stack(np.meshgrid(gx, gy), axis=-1).reshape(-1, 1, 2).astype(np.float64)
        norm = cv2.undistortPoints(px, camera.K, camera.dist).reshape(len(gy), len(gx), 2)
        rays = np.concatenate([norm, np.ones(norm.shape[:2] + (1,))], axis=-1)
        self.rays_world = (rays @ camera.R).astype(np.float32)       # R^T d, (gh, gw, 3)
        self.centre = camera.centre
        yy = np.linspace(-1, 1, len(gy))[:, None]
        self.backdrop = np.ascontiguousarray(np.broadcast_to(
            46 + 10 * yy, (len(gy), len(gx))), dtype=np.float32)

    def background(self, head_R: np.ndarray, head_t: np.ndarray,
                   jaw: JawPose | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Shaded head at full resolution: grey ``(h, w)`` float32 and a skin mask at half resolution.

        Parameters
        ----------
        head_R, head_t : ndarray
            Head pose, ``world = R @ head + t``.
        jaw : JawPose, optional
            Jaw opening, which moves the jaw, lower lip and chin shapes.
        """
        from analysis.simulate.cameras import project
        origin = (head_R.T @ (self.centre - head_t)).astype(np.float32)
        corners = np.stack(np.meshgrid(*[(lo, hi) for lo, hi in _BOX], indexing="ij"), -1)
        uv = project(corners.reshape(-1, 3) @ head_R.T + head_t, self.camera)
        gh, gw = self.backdrop.shape
        s = self.scale
        x0, y0 = np.clip(np.floor(uv.min(axis=0) / s).astype(int) - 1, 0, None)
        x1, y1 = np.minimum(np.ceil(uv.max(axis=0) / s).astype(int) + 2, (gw, gh))
        grey = self.backdrop.copy()
        skin = np.zeros((gh, gw), np.float32)
        if x1 > x0 and y1 > y0:
            dirs = self.rays_world[y0:y1, x0:x1] @ head_R.astype(np.float32)   # head frame
            t, idx = ray_ellipsoids(origin, dirs, jaw=jaw)
            hit = np.isfinite(t)
            pts = origin + dirs[hit] * t[hit][:, None]
            k = idx[hit]
            n = ellipsoid_normals(pts, k, jaw=jaw)
            lam = np.clip(n @ (head_R.T @ self.look.light).astype(np.float32), 0, None)
            albedo = np.array([e.albedo for e in HEAD_SHAPES], dtype=np.float32)[k]
            eye = np.min(np.linalg.norm(pts[:, None, :] - EYES.astype(np.float32), axis=-1), axis=-1)
            lips = (k == 2) | (k == 4)
            albedo = albedo * np.where(eye < 9, 0.35, 1.0) * np.where(lips, 0.82, 1.0)
            if self.look.skin_albedo != 1.0:
                albedo = albedo * np.float32(self.look.skin_albedo)
            sub = grey[y0:y1, x0:x1]
            sub[hit] = albedo * (38 + 118 * lam)
            ssub = skin[y0:y1, x0:x1]
            ssub[hit] = np.where(lips, 1.6, 1.0)
        w, h = self.size
        grey = cv2.GaussianBlur(grey, (0, 0), 0.45)      # soften the silhouettes' steps
        full = cv2.resize(grey, (w, h), interpolation=cv2.INTER_LINEAR)
        skin = cv2.resize(skin, (w // 2, h // 2), interpolation=cv2.INTER_LINEAR)
        return full, skin

    def helmet_bars(self, image: np.ndarray, helmet_world: dict[str, np.ndarray],
                    head_R: np.ndarray, head_t: np.ndarray, helmet_uv: np.ndarray) -> None:
        """Draw the helmet's dark bars with a thin bright edge, in place.

        The bright edge is broken near every reference point so that it never
        touches a helmet dot.
        """
        from analysis.simulate.cameras import project
        segs = []
        for chain in HELMET_BARS:
            pts = np.array([helmet_world[n] for n in chain])
            segs.append(np.concatenate([np.linspace(pts[i], pts[i + 1], 24, endpoint=False)
                                        for i in range(len(pts) - 1)] + [pts[-1:]]))
        seg = np.concatenate(segs)
        head = (seg - head_t) @ head_R
        hidden = occluded(head, head_R.T @ (self.centre - head_t), margin=2.0)
        uv = project(seg, self.camera)
        ok = ~hidden & np.all(np.isfinite(uv), axis=1)
        near = np.min(np.linalg.norm(uv[:, None] - helmet_uv[None], axis=-1), axis=1) < 13
        edge = uv + np.array([0.0, -3.0])
        bounds = np.cumsum([0] + [len(x) for x in segs])
        for mask, arr, colour, thick in ((ok, uv, 62.0, 6),
                                         (ok & ~near, edge, float(self.look.bar_edge_grey), 1)):
            polys = []
            for lo, hi in zip(bounds[:-1], bounds[1:]):
                polys += [np.round(arr[lo + a:lo + b] * 16).astype(np.int32)
                          for a, b in _runs(mask[lo:hi]) if b - a >= 2]
            if polys:
                cv2.polylines(image, polys, False, colour, thick, cv2.LINE_AA, shift=4)

    def mouth(self, image: np.ndarray, head_R: np.ndarray, head_t: np.ndarray,
              opening_mm: float, markers_head: np.ndarray) -> None:
        """Draw the mouth opening (dark) and the upper teeth (bright) when the lips part."""
        if opening_mm < 0.4:
            return
        from analysis.simulate.cameras import project
        p1, p2, p3, p2b = markers_head[0], markers_head[1], markers_head[2], markers_head[4]
        yc = 0.5 * (p1[1] + p3[1])
        zc = 0.5 * (p1[2] + p3[2]) - 4.0
        half_w = 0.42 * (p2[0] - p2b[0])
        a = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        ring = np.stack([half_w * np.cos(a), yc + 0.5 * opening_mm * np.sin(a),
                         zc - 8.0 * (np.cos(a) ** 2)], axis=1)
        tw, th = 0.55 * half_w, min(3.5, 0.35 * opening_mm)
        ytop = yc + 0.5 * opening_mm * 0.92
        teeth = np.array([[-tw, ytop, zc], [tw, ytop, zc], [tw, ytop - th, zc], [-tw, ytop - th, zc]])
        polys = [(ring, 22.0), (teeth, 212.0)]
        glints = np.zeros((0, 3))
        if self.look.mouth_detail:
            ybot = yc - 0.5 * opening_mm * 0.92
            lower = np.array([[-0.8 * tw, ybot + th, zc], [0.8 * tw, ybot + th, zc],
                              [0.8 * tw, ybot, zc], [-0.8 * tw, ybot, zc]])
            b = np.linspace(0, np.pi, 12)
            tongue = np.stack([0.6 * half_w * np.cos(b), ybot + th + 0.3 * opening_mm * np.sin(b),
                               np.full_like(b, zc - 3.0)], axis=1)
            polys = [(ring, 22.0), (tongue, 96.0), (teeth, 212.0)]
            if opening_mm > 3.0:
                polys.append((lower, 190.0))
            # moist glints: on the teeth's edge and the lips' inner rims, moving with the opening
            x = half_w * np.array([-0.35, 0.1, 0.45])
            glints = np.array([[x[0], ytop - th, zc + 1.0], [x[1], ytop - 0.4 * th, zc + 1.0],
                               [x[2], ybot + 0.5, zc + 2.0]])
        for poly, colour in polys:
            uv = project(poly @ head_R.T + head_t, self.camera)
            if not np.all(np.isfinite(uv)):
                continue
            cv2.fillPoly(image, [np.round(uv * 16).astype(np.int32)], colour, cv2.LINE_AA, shift=4)
        if len(glints):
            uv = project(glints @ head_R.T + head_t, self.camera)
            ok = np.all(np.isfinite(uv), axis=1)
            n = int(ok.sum())
            size = min(1.0 + 0.15 * opening_mm, 2.2)
            draw_blobs(image, uv[ok], np.full(n, size), np.full(n, 0.8 * size), np.zeros(n),
                       np.full(n, 150.0))


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Start and end (exclusive) of the runs of True in a 1-D mask."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def finish(image: np.ndarray, *, blur_px: float, noise: np.ndarray | None) -> np.ndarray:
    """Blur, add sensor noise and quantise to uint8.

    Parameters
    ----------
    image : (h, w) float32 ndarray
    blur_px : float
        Gaussian blur sigma in pixels (0 for none).
    noise : (h, w) float32 ndarray or None
        Noise to add after the blur.
    """
    if blur_px > 0:
        image = cv2.GaussianBlur(image, (0, 0), blur_px)
    if noise is not None:
        image = image + noise
    return np.clip(image + 0.5, 0, 255).astype(np.uint8)


def to_yuv420(grey: np.ndarray, skin_half: np.ndarray) -> np.ndarray:
    """A yuv420p frame ``(h * 3 // 2, w)`` with skin-coloured chroma where the face is."""
    h, w = grey.shape
    u = np.clip(128 - 14 * skin_half, 0, 255).astype(np.uint8)
    v = np.clip(128 + 18 * skin_half, 0, 255).astype(np.uint8)
    return np.concatenate([grey, u.reshape(h // 4, w), v.reshape(h // 4, w)], axis=0)
