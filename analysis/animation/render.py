"""Software rendering of the face and the MP4 export (works without a display).

A z-buffer rasteriser: every pixel centre in a triangle's bounding box is tested with
barycentric coordinates, the nearest fragment of each pixel wins and takes the
Gouraud-interpolated colour of its triangle. It is compiled with numba where installed;
the same in vectorised numpy (all candidate pixels at once, ``np.minimum.at`` on the
depth buffer) is the fallback. Front faces
are skin (lips redder), lit by a Lambert key light and a fill; back faces, seen through
the open mouth, are the dark mouth cavity. Frames are encoded as H.264 with the audio
(AAC) through :class:`analysis.simulate.video.VideoEncoder`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from analysis.animation.face_mesh import FaceMesh, vertex_normals
from analysis.errors import WorkbenchError

SKIN = np.array([0.86, 0.67, 0.56])
LIPS = np.array([0.72, 0.36, 0.36])
CAVITY = np.array([0.22, 0.06, 0.07])
BACKGROUND = np.array([0.23, 0.25, 0.28])
KEY = np.array([0.35, 0.45, 1.0]) / np.linalg.norm([0.35, 0.45, 1.0])
FILL = np.array([-0.6, 0.1, 0.8]) / np.linalg.norm([-0.6, 0.1, 0.8])


@dataclass(frozen=True)
class Camera:
    """A pinhole camera looking at the face (head frame, mm; image y down).

    Attributes
    ----------
    R : (3, 3) ndarray
        Head frame to camera axes (x right, y down, z along the view).
    eye : (3,) ndarray
        Camera centre in the head frame.
    focal : float
        Focal length, pixels.
    size : (int, int)
        Width and height, pixels.
    """

    R: np.ndarray
    eye: np.ndarray
    focal: float
    size: tuple[int, int]

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels ``(..., 2)`` and depths ``(...)`` of head-frame points ``(..., 3)``."""
        p = (np.asarray(points, dtype=np.float32) - self.eye.astype(np.float32)) @ self.R.T.astype(np.float32)
        z = p[..., 2]
        w, h = self.size
        uv = self.focal * p[..., :2] / z[..., None] + np.array([0.5 * (w - 1), 0.5 * (h - 1)],
                                                             dtype=np.float32)
        return uv, z


def face_camera(vertices: np.ndarray, size: tuple[int, int] = (640, 480), *, yaw_deg: float = 25.0,
                pitch_deg: float = 8.0, fill: float = 0.9, distance: float = 600.0) -> Camera:
    """A camera in front of the face, turned `yaw_deg` towards the speaker's left and
    `pitch_deg` from above, framing the mesh's bounding sphere to `fill` of the height."""
    v = np.asarray(vertices, dtype=float)
    centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
    radius = float(np.max(np.linalg.norm(v - centre, axis=1)))
    yaw, pitch = np.radians(yaw_deg), np.radians(pitch_deg)
    view = -np.array([np.sin(yaw) * np.cos(pitch), np.sin(pitch), np.cos(yaw) * np.cos(pitch)])
    right = np.cross(view, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    down = np.cross(view, right)
    R = np.stack([right, down, view])
    eye = centre - distance * view
    focal = fill * 0.5 * size[1] * distance / radius
    return Camera(R=R, eye=eye, focal=float(focal), size=(int(size[0]), int(size[1])))


def _inside_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Crossing-number test of 2D points ``(n, 2)`` against a closed polygon ``(k, 2)``."""
    x, y = points[:, 0, None], points[:, 1, None]
    x0, y0 = polygon[:, 0], polygon[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    crosses = (y0 > y) != (y1 > y)
    xs = x0 + (y - y0) * (x1 - x0) / np.where(y1 == y0, 1e-12, y1 - y0)
    return (np.sum(crosses & (x < xs), axis=1) % 2) == 1


def albedo(mesh: FaceMesh, *, soft: float = 1.2) -> np.ndarray:
    """Per-vertex colour ``(n, 3)``: the lips (inside the outer lip contour, seen from the
    front at rest) redder than the skin, blended over `soft` mm across the contour."""
    v = mesh.vertices
    outline = mesh.lip_outline
    if len(outline) < 3:
        return np.broadcast_to(SKIN, v.shape).copy()
    poly = v[outline, :2]
    a, b = poly, np.roll(poly, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("nkc,kc->nk", v[:, None, :2] - a[None], ab) / np.sum(ab * ab, axis=1), 0, 1)
    dist = np.linalg.norm(v[:, None, :2] - (a[None] + t[..., None] * ab[None]), axis=-1).min(axis=1)
    inside = _inside_polygon(v[:, :2], poly)
    signed = np.where(inside, dist, -dist)
    front = v[:, 2] > v[outline, 2].min() - 5.0
    share = np.clip(0.5 + signed / (2 * soft), 0, 1) * front
    return SKIN[None] + (LIPS - SKIN)[None] * share[:, None]


def rasterise(pixels: np.ndarray, depth: np.ndarray, faces: np.ndarray, front: np.ndarray,
              back: np.ndarray, size: tuple[int, int], background: np.ndarray = BACKGROUND,
              *, compiled: bool = True) -> np.ndarray:
    """Z-buffered, Gouraud-shaded triangles into an RGB image.

    Parameters
    ----------
    pixels : (n, 2) ndarray
        Vertex positions in the image (x right, y down; pixel centres at integers).
    depth : (n,) ndarray
        Distance along the view (smaller is nearer); vertices behind the camera
        (depth <= 0) drop their triangles.
    faces : (m, 3) int ndarray
    front, back : (n, 3) ndarray
        Vertex colours (0..1) for triangles seen from the front and from behind
        (counter-clockwise seen from outside, so clockwise on the screen with y down).
    size : (int, int)
        Width, height.
    background : (3,) ndarray
    compiled : bool
        Use the compiled rasteriser (numba) when installed, else the vectorised numpy
        one; they differ only where two triangles are at exactly the same depth.

    Returns
    -------
    (h, w, 3) float32 ndarray
    """
    kernel = _compiled_raster() if compiled else None
    if kernel is None:
        return _rasterise_numpy(pixels, depth, faces, front, back, size, background)
    w, h = size
    image = np.empty((h * w, 3), dtype=np.float32)
    image[:] = background
    zbuf = np.full(h * w, np.inf, dtype=np.float32)
    kernel(np.ascontiguousarray(pixels, dtype=np.float32), np.ascontiguousarray(depth, dtype=np.float32),
           np.ascontiguousarray(faces, dtype=np.int64), np.ascontiguousarray(front, dtype=np.float32),
           np.ascontiguousarray(back, dtype=np.float32), image, zbuf, int(w), int(h))
    return image.reshape(h, w, 3)


@lru_cache(maxsize=1)
def _compiled_raster():
    """The compiled triangle loop (numba), or None where numba is not installed."""
    try:
        from numba import njit
    except ImportError:                                   # pragma: no cover
        return None

    @njit(cache=True, fastmath=True, boundscheck=False, nogil=True)
    def kernel(pix, depth, faces, front, back, image, zbuf, w, h):   # pragma: no cover
        for t in range(faces.shape[0]):
            i0, i1, i2 = faces[t, 0], faces[t, 1], faces[t, 2]
            z0, z1, z2 = depth[i0], depth[i1], depth[i2]
            if z0 <= 0 or z1 <= 0 or z2 <= 0:
                continue
            x0, y0 = pix[i0, 0], pix[i0, 1]
            ex1, ey1 = pix[i1, 0] - x0, pix[i1, 1] - y0
            ex2, ey2 = pix[i2, 0] - x0, pix[i2, 1] - y0
            area = ex1 * ey2 - ex2 * ey1
            if abs(area) <= 1e-9:
                continue
            cols = front if area < 0 else back
            inv = 1.0 / area
            xmin = max(int(np.ceil(min(x0, x0 + ex1, x0 + ex2))), 0)
            xmax = min(int(np.floor(max(x0, x0 + ex1, x0 + ex2))), w - 1)
            ymin = max(int(np.ceil(min(y0, y0 + ey1, y0 + ey2))), 0)
            ymax = min(int(np.floor(max(y0, y0 + ey1, y0 + ey2))), h - 1)
            for py in range(ymin, ymax + 1):
                dy = py - y0
                for px in range(xmin, xmax + 1):
                    dx = px - x0
                    l1 = (dx * ey2 - dy * ex2) * inv
                    l2 = (ex1 * dy - ey1 * dx) * inv
                    l0 = 1.0 - l1 - l2
                    if l0 < 0 or l1 < 0 or l2 < 0:
                        continue
                    d = l0 * z0 + l1 * z1 + l2 * z2
                    k = py * w + px
                    if d < zbuf[k]:
                        zbuf[k] = d
                        for c in range(3):
                            image[k, c] = l0 * cols[i0, c] + l1 * cols[i1, c] + l2 * cols[i2, c]

    return kernel


def _rasterise_numpy(pixels: np.ndarray, depth: np.ndarray, faces: np.ndarray, front: np.ndarray,
                     back: np.ndarray, size: tuple[int, int],
                     background: np.ndarray = BACKGROUND) -> np.ndarray:
    """The vectorised numpy rasteriser behind :func:`rasterise` (same arguments)."""
    w, h = size
    p = np.asarray(pixels, dtype=np.float32)[faces]                         # (m, 3, 2)
    z = np.asarray(depth, dtype=np.float32)[faces]
    image = np.empty((h * w, 3), dtype=np.float32)
    image[:] = background
    area = ((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
            - (p[:, 2, 0] - p[:, 0, 0]) * (p[:, 1, 1] - p[:, 0, 1]))
    lo = np.ceil(p.min(axis=1)).astype(np.int64)
    hi = np.floor(p.max(axis=1)).astype(np.int64)
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, [w - 1, h - 1])
    keep = (np.abs(area) > 1e-9) & (z > 0).all(axis=1) & (hi >= lo).all(axis=1)
    tri = np.where(keep)[0]
    bw = (hi[tri, 0] - lo[tri, 0] + 1)
    counts = bw * (hi[tri, 1] - lo[tri, 1] + 1)
    t = np.repeat(tri, counts)                                 # one candidate per bbox pixel
    local = np.arange(len(t)) - np.repeat(np.cumsum(counts) - counts, counts)
    oy, ox = np.divmod(local, np.repeat(bw, counts))
    px, py = lo[t, 0] + ox, lo[t, 1] + oy
    pt = p[t]
    x0, y0 = pt[:, 0, 0], pt[:, 0, 1]
    dx, dy = px.astype(np.float32) - x0, py.astype(np.float32) - y0
    inv = (1.0 / area[t]).astype(np.float32)
    l1 = (dx * (pt[:, 2, 1] - y0) - dy * (pt[:, 2, 0] - x0)) * inv
    l2 = ((pt[:, 1, 0] - x0) * dy - (pt[:, 1, 1] - y0) * dx) * inv
    l0 = 1.0 - l1 - l2
    ok = np.nonzero((l0 >= 0) & (l1 >= 0) & (l2 >= 0))[0]
    t, pid = t[ok], py[ok] * w + px[ok]
    lam = np.stack([l0[ok], l1[ok], l2[ok]], axis=1)
    d = np.einsum("fk,fk->f", lam, z[t]).astype(np.float32)
    zbuf = np.full(h * w, np.inf, dtype=np.float32)
    np.minimum.at(zbuf, pid, d)
    win = d <= zbuf[pid]
    t, pid, lam = t[win], pid[win], lam[win]
    facing = area[t] < 0
    cols = np.where(facing[:, None, None], front[faces[t]], back[faces[t]])
    image[pid] = np.einsum("fk,fkc->fc", lam, cols)
    return image.reshape(h, w, 3)


def key_light(camera: Camera) -> np.ndarray:
    """Unit head-frame direction of :func:`shade`'s key light: `KEY` turned half towards a
    headlight of `camera`."""
    key = KEY * 0.5 + camera.R.T @ np.array([0.0, 0.0, -1.0]) * 0.5
    return key / np.linalg.norm(key)


def shade(vertices: np.ndarray, faces: np.ndarray, base: np.ndarray, camera: Camera
          ) -> tuple[np.ndarray, np.ndarray]:
    """Front and back vertex colours: Lambert key + fill light with ambient for the skin,
    the cavity colour (dimmer with depth into the mouth) for the back faces."""
    n = vertex_normals(vertices, faces)
    key = key_light(camera)
    light = 0.28 + 0.62 * np.clip(n @ key, 0, None) + 0.18 * np.clip(n @ FILL, 0, None)
    front = np.clip(base * light[:, None], 0, 1)
    back = np.broadcast_to(CAVITY, front.shape) * (0.6 + 0.4 * np.clip(-n @ key, 0, 1))[:, None]
    return front, back


def render_frames(mesh: FaceMesh, frames: np.ndarray, *, size: tuple[int, int] = (640, 480),
                  camera: Camera | None = None, supersample: int = 1) -> np.ndarray:
    """RGB images of the face, one per frame of vertices.

    Parameters
    ----------
    mesh : FaceMesh
        Gives the faces and the colours (its vertices are the rest pose).
    frames : (n_frames, n_vertices, 3) ndarray
        Deformed vertices (:func:`analysis.animation.deform.deform`), head frame, mm.
    size : (int, int)
        Width and height.
    camera : Camera, optional
        Defaults to :func:`face_camera` on the rest mesh.
    supersample : int
        Render at this many times the size and average down (anti-aliasing).

    Returns
    -------
    (n_frames, h, w, 3) uint8 ndarray
    """
    return np.stack(list(iter_frames(mesh, frames, size=size, camera=camera,
                                     supersample=supersample)))


def mouth_cavity(mesh: FaceMesh, frames: np.ndarray, *, depth: float = 22.0
                 ) -> tuple[np.ndarray, np.ndarray]:
    """A dark pocket behind the mouth opening, so the open mouth does not show the
    background: a fan of triangles from the inner lip contour to a point `depth` mm
    behind the contour's centre.

    Returns
    -------
    apex : (n_frames, 3) ndarray
        The added vertex per frame (its index is ``mesh.n_vertices``).
    faces : (k, 3) int ndarray
    """
    loop = np.concatenate([mesh.upper_lip, mesh.lower_lip[::-1][1:-1]])
    if len(loop) < 3:
        return np.zeros((len(frames), 3)), np.zeros((0, 3), dtype=np.int64)
    apex = np.asarray(frames)[:, loop].mean(axis=1) - np.array([0.0, 0.0, depth])
    faces = np.stack([loop, np.roll(loop, -1), np.full(len(loop), mesh.n_vertices)], axis=1)
    return apex, faces


def iter_frames(mesh: FaceMesh, frames: np.ndarray, *, size: tuple[int, int] = (640, 480),
                camera: Camera | None = None, supersample: int = 1):
    """Like :func:`render_frames`, one ``(h, w, 3)`` uint8 image at a time."""
    ss = max(1, int(supersample))
    if camera is None:
        camera = face_camera(mesh.vertices, size)
    big = Camera(camera.R, camera.eye, camera.focal * ss, (camera.size[0] * ss, camera.size[1] * ss))
    base = albedo(mesh)
    apex, pocket = mouth_cavity(mesh, frames)
    faces = np.concatenate([np.asarray(mesh.faces), pocket])
    dark = np.array([CAVITY * 0.7], dtype=np.float32)
    rim = np.concatenate([mesh.upper_lip, mesh.lower_lip])
    for verts, tip in zip(frames, apex):
        verts = np.concatenate([np.asarray(verts, dtype=np.float64), tip[None]])
        uv, z = big.project(verts)
        uv = (uv + 0.5) - 0.5 / ss if ss > 1 else uv
        front, back = shade(verts, np.asarray(mesh.faces), np.concatenate([base, [CAVITY]]), big)
        front, back = front.astype(np.float32), back.astype(np.float32)
        front[-1], back[-1] = dark[0], dark[0]
        front[rim] *= 0.8                                   # the pocket's rim: darker lips
        back[rim] = CAVITY
        img = rasterise(uv, z, faces, front, back, big.size)
        if ss > 1:
            img = cv2.resize(img, camera.size, interpolation=cv2.INTER_AREA)
        yield (np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8)


def write_mp4(path: str | Path, images, *, fps: float, size: tuple[int, int],
              audio: tuple[np.ndarray, int] | None = None,
              progress: Callable[[int, int], None] | None = None, total: int = 0) -> Path:
    """Encode RGB images ``(h, w, 3)`` uint8 as H.264 (+ AAC audio) into `path`, atomically.

    The file appears only once complete (written beside it, then renamed).
    """
    from analysis.simulate.video import VideoEncoder

    path = Path(path)
    if not path.parent.is_dir():
        raise WorkbenchError("the folder does not exist", path=path.parent)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.partial{path.suffix}")
    try:
        enc = VideoEncoder(tmp, fps=fps, size=size, audio=audio, gop=int(round(fps)) or 1)
        for k, rgb in enumerate(images):
            enc.write(cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2YUV_I420))
            if progress is not None:
                progress(k + 1, total)
        enc.close()
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def export_mp4(animation, path: str | Path, mesh: FaceMesh | None = None,
               size: tuple[int, int] = (640, 480), *, levels: int = 2, supersample: int = 1,
               camera: Camera | None = None,
               progress: Callable[[int, int], None] | None = None) -> Path:
    """Render the face animated by `animation` to an MP4 with its sound.

    Parameters
    ----------
    animation : Animation
        From the synthesis; its audio (``audio`` samples in memory, else the file
        ``audio_path``) becomes the AAC track, starting with the first frame.
    path : str or Path
        The ``.mp4`` (replaced whole, or not at all on an error).
    mesh : FaceMesh, optional
        An opened face mesh to use instead of the canonical one.
    size : (int, int)
        Width and height, even numbers.
    levels, supersample, camera
        Mesh refinement, anti-aliasing factor, and the view (:func:`face_camera`).
    progress : callable (done, total), optional

    Returns
    -------
    Path
    """
    from analysis.animation.face import animate

    w, h = (int(size[0]), int(size[1]))
    if w < 16 or h < 16 or w % 2 or h % 2:
        raise WorkbenchError(f"the video size must be even and at least 16 x 16, got {w} x {h}")
    fitted, _, frames = animate(animation, mesh=mesh, levels=levels)
    audio = None
    if getattr(animation, "audio", None) is not None and getattr(animation, "sample_rate", 0):
        audio = (np.asarray(animation.audio, dtype=np.float32).ravel(), int(animation.sample_rate))
    elif getattr(animation, "audio_path", None):
        from analysis.session.audio import read_audio
        audio = read_audio(animation.audio_path)
    images = iter_frames(fitted, frames, size=(w, h), camera=camera, supersample=supersample)
    return write_mp4(path, images, fps=float(animation.fps), size=(w, h), audio=audio,
                     progress=progress, total=len(frames))
