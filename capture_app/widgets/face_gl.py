"""The face preview drawn by OpenGL (``pyqtgraph.opengl``), where the machine has a context.

The mesh's triangles, colours and the mouth's dark pocket are uploaded once; each frame only
the deformed vertices and their normals are (``FaceMeshItem.set_vertices``), and the light
of the software rasteriser (``analysis.animation.render.shade``: a key light half towards the
viewer, a fill, ambient; the cavity colour on back faces) is computed by the fragment shader.
The view turns with the mouse (drag) and zooms with the wheel, as ``GLViewWidget`` does.

Without an OpenGL context (Qt's offscreen platform, a machine without Mesa) the face panel
uses the software picture instead: :func:`gl_available` says which, and why.
"""

from __future__ import annotations

import functools

import numpy as np
from PySide6.QtWidgets import QWidget

GL_FOV_DEG = 30.0
"""Horizontal field of view of the GL camera."""
FILL_SHARE = 0.9
"""Share of the view's height the face's bounding sphere fills (as ``face_camera``)."""
MARKER_COLOURS = ((0.84, 0.15, 0.16, 1.0), (0.12, 0.47, 0.71, 1.0), (0.17, 0.63, 0.17, 1.0),
                  (0.58, 0.40, 0.74, 1.0))
TMJ_COLOUR = (1.0, 0.8, 0.0, 1.0)

_VERTEX = """
uniform mat4 u_mvp;
attribute vec4 a_position;
attribute vec3 a_normal;
attribute vec4 a_color;
varying vec4 v_color;
varying vec3 v_normal;
void main() {
    v_normal = a_normal;
    v_color = a_color;
    gl_Position = u_mvp * a_position;
}
"""
# head-frame lights as render.shade: front faces Lambert key + fill + ambient, back faces the
# cavity colour dimmer away from the key light
_FRAGMENT = """
#ifdef GL_ES
precision mediump float;
#endif
uniform float u_light[9];
varying vec4 v_color;
varying vec3 v_normal;
void main() {
    vec3 key = vec3(u_light[0], u_light[1], u_light[2]);
    vec3 fill = vec3(u_light[3], u_light[4], u_light[5]);
    vec3 cavity = vec3(u_light[6], u_light[7], u_light[8]);
    vec3 n = normalize(v_normal);
    vec3 rgb;
    if (gl_FrontFacing) {
        float light = 0.28 + 0.62 * max(dot(n, key), 0.0) + 0.18 * max(dot(n, fill), 0.0);
        rgb = clamp(v_color.rgb * light, 0.0, 1.0);
    } else {
        rgb = cavity * (0.6 + 0.4 * clamp(-dot(n, key), 0.0, 1.0));
    }
    gl_FragColor = vec4(rgb, 1.0);
}
"""


@functools.lru_cache(maxsize=1)
def gl_available() -> tuple[bool, str]:
    """Whether the OpenGL view can be used here: ``(True, renderer)`` or ``(False, why)``.

    Needs PyOpenGL and ``pyqtgraph.opengl``, a Qt platform with OpenGL (not ``offscreen``)
    and a context that can be made current. Asked once per process (a QApplication must
    exist).
    """
    try:
        import OpenGL.GL as GL
        import pyqtgraph.opengl  # noqa: F401
    except Exception as exc:   # PyOpenGL missing or broken: the software picture
        return False, f"no PyOpenGL ({exc.__class__.__name__}: {exc})"
    from PySide6.QtGui import QGuiApplication, QOffscreenSurface, QOpenGLContext
    if QGuiApplication.instance() is None:
        return False, "no QApplication yet"
    platform = QGuiApplication.platformName()
    context = QOpenGLContext()
    if not context.create():
        return False, f"no OpenGL context on Qt's '{platform}' platform"
    surface = QOffscreenSurface()
    surface.setFormat(context.format())
    surface.create()
    if not surface.isValid() or not context.makeCurrent(surface):
        return False, f"an OpenGL context cannot be made current on '{platform}'"
    try:
        renderer = GL.glGetString(GL.GL_RENDERER)
        version = GL.glGetString(GL.GL_VERSION)
    except Exception as exc:   # a context PyOpenGL cannot talk to
        return False, f"OpenGL calls fail ({exc.__class__.__name__})"
    finally:
        context.doneCurrent()
    fmt = context.format()
    if (fmt.majorVersion(), fmt.minorVersion()) < (2, 0):
        return False, f"OpenGL {fmt.majorVersion()}.{fmt.minorVersion()} (2.0 needed)"
    text = lambda b: b.decode(errors="replace") if isinstance(b, bytes) else str(b)  # noqa: E731
    return True, f"{text(renderer)}, OpenGL {text(version)}"


def incidence(faces: np.ndarray, n_vertices: int):
    """``(n_vertices, n_faces)`` sparse matrix with a 1 where a vertex is a corner of a face:
    its product with face normals sums them into vertex normals."""
    from scipy.sparse import csr_matrix
    faces = np.asarray(faces)
    cols = np.repeat(np.arange(len(faces)), 3)
    return csr_matrix((np.ones(faces.size, np.float32), (faces.ravel(), cols)),
                      shape=(n_vertices, len(faces)))


def vertex_normals(vertices: np.ndarray, faces: np.ndarray, corners) -> np.ndarray:
    """Area-weighted unit normals ``(n, 3)`` of `vertices` ``(n, 3)``, `corners` being
    :func:`incidence` of `faces` (as ``face_mesh.vertex_normals``, one sparse product)."""
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    n = corners @ np.cross(b - a, c - a)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def _mesh_item_class():
    """``FaceMeshItem`` (made on first use: importing pyqtgraph.opengl needs PyOpenGL)."""
    import pyqtgraph.opengl as gl
    from pyqtgraph.opengl import shaders
    from pyqtgraph.opengl.items import GLMeshItem as mesh_module

    dirty = getattr(mesh_module, "DirtyFlag", None)

    class FaceMeshItem(gl.GLMeshItem):
        """A mesh whose triangles and colours stay and whose vertices change each frame."""

        def __init__(self, faces: np.ndarray, colours: np.ndarray, light: np.ndarray):
            self._faces = np.ascontiguousarray(faces, np.uint32)
            self._colours = np.ascontiguousarray(colours, np.float32)
            self._fresh: tuple[np.ndarray, np.ndarray] | None = None
            self._recolour = True
            program = shaders.ShaderProgram(None, [shaders.VertexShader(_VERTEX),
                                                   shaders.FragmentShader(_FRAGMENT)],
                                            uniforms={"u_light": [float(x) for x in light]})
            n = int(self._faces.max()) + 1
            super().__init__(vertexes=np.zeros((n, 3), np.float32), faces=self._faces,
                             smooth=True, shader=program, glOptions="opaque")

        def set_colours(self, colours: np.ndarray) -> None:
            self._colours = np.ascontiguousarray(colours, np.float32)
            self._recolour = True
            self.update()

        def set_vertices(self, vertices: np.ndarray, normals: np.ndarray) -> None:
            """The vertices ``(n, 3)`` and normals ``(n, 3)`` drawn next."""
            self._fresh = (np.ascontiguousarray(vertices, np.float32),
                           np.ascontiguousarray(normals, np.float32))
            self.update()

        def parseMeshData(self):
            # pyqtgraph uploads what the returned flags name: here only what changed
            bits = dirty(0) if dirty is not None else None
            if self.faces is None:
                self.faces = self._faces
                bits = bits | dirty.FACES if dirty is not None else None
            if self._recolour:
                self.colors, self._recolour = self._colours, False
                bits = bits | dirty.COLOR if dirty is not None else None
            if self._fresh is not None:
                (self.vertexes, self.normals), self._fresh = self._fresh, None
                bits = bits | dirty.POSITION | dirty.NORMAL if dirty is not None else None
            return bits

        def meshDataChanged(self):
            super().meshDataChanged()
            self._recolour = True
            fresh = getattr(self, "_fresh", None)
            if fresh is None and getattr(self, "_faces", None) is not None:
                n = int(self._faces.max()) + 1
                z = np.zeros((n, 3), np.float32)
                self._fresh = (z, z + [0, 0, 1])

    return FaceMeshItem


def face_gl_view(parent: QWidget | None = None):
    """A :class:`FaceGLView` (its class made on first use, as it needs PyOpenGL)."""
    return _view_class()(parent)


@functools.lru_cache(maxsize=1)
def _view_class():
    import OpenGL.GL as GL
    import pyqtgraph.opengl as gl
    from PySide6.QtCore import QSize

    mesh_item = _mesh_item_class()

    class FaceGLView(gl.GLViewWidget):
        """The deformed face of a ``backend.FacePicture`` in 3D, with markers and TMJ axis.

        The head frame (y up, the face towards +z) is turned into pyqtgraph's (z up); the
        camera starts where the software picture's is (``face_camera``: 25 degrees towards
        the speaker's left, 8 from above).
        """

        def __init__(self, parent=None):
            super().__init__(parent)
            self.setBackgroundColor("#3a4047")      # the software view's, until a picture
            self.opts["fov"] = GL_FOV_DEG
            self.picture = None
            self.mesh_item = None
            self.marker_item = None
            self.axis_item = None
            self._radius = 100.0
            self.frame = -1
            self.setMinimumSize(320, 240)

        def sizeHint(self):
            return QSize(480, 400)

        def set_picture(self, picture) -> None:
            """Show `picture`'s face (its mesh, colours and camera); no frame drawn yet."""
            self.clear_picture()
            self.picture = picture
            self._regions_shown = False
            mesh, shading = picture.mesh, picture.shading
            self.setBackgroundColor(tuple(float(c) * 255 for c in shading["background"]))
            self._faces = np.asarray(picture.cavity_faces, np.int64)
            self._corners = incidence(self._faces, mesh.n_vertices + 1)
            cam = picture.camera
            light = np.concatenate([shading["key"], shading["fill"], shading["cavity"]])
            self.mesh_item = mesh_item(self._faces, self._colours(False), light)
            self.marker_item = gl.GLScatterPlotItem(pos=np.zeros((4, 3)), size=9.0,
                                                    color=np.array(MARKER_COLOURS), pxMode=True)
            self.axis_item = gl.GLLinePlotItem(pos=np.zeros((2, 3)), color=TMJ_COLOUR, width=2.0,
                                               antialias=True)
            for item, depth in ((self.mesh_item, 0), (self.marker_item, 10),
                                (self.axis_item, 11)):
                item.rotate(90, 1, 0, 0)          # head y up -> pyqtgraph z up
                item.setDepthValue(depth)
                self.addItem(item)
            for item in (self.marker_item, self.axis_item):   # drawn over the skin
                item.setGLOptions({GL.GL_DEPTH_TEST: False, GL.GL_BLEND: True,
                                   "glBlendFunc": (GL.GL_SRC_ALPHA, GL.GL_ONE_MINUS_SRC_ALPHA)})
                item.hide()
            v = np.asarray(mesh.vertices, float)
            centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
            self._radius = float(np.max(np.linalg.norm(v - centre, axis=1)))
            from PySide6.QtGui import QVector3D
            # the software camera's direction (face_camera), head frame -> pyqtgraph's frame
            d = (cam.eye - centre) / np.linalg.norm(cam.eye - centre)
            elevation = float(np.degrees(np.arcsin(d[1])))
            azimuth = float(np.degrees(np.arctan2(-d[2], d[0])))
            self.opts["center"] = QVector3D(float(centre[0]), float(-centre[2]), float(centre[1]))
            self.setCameraPosition(elevation=elevation, azimuth=azimuth)
            self._frame_camera()
            self.frame = -1

        def clear_picture(self) -> None:
            """Show nothing (the session closed)."""
            for item in (self.mesh_item, self.marker_item, self.axis_item):
                if item is not None:
                    self.removeItem(item)
            self.picture = self.mesh_item = self.marker_item = self.axis_item = None
            self.frame = -1

        def _colours(self, regions: bool) -> np.ndarray:
            p = self.picture
            base = np.concatenate([p.regions if regions else p.skin,
                                   [p.shading["cavity"] * 0.7]])
            return np.column_stack([base, np.ones(len(base))]).astype(np.float32)

        def _frame_camera(self) -> None:
            w, h = max(self.width(), 1), max(self.height(), 1)
            half = np.tan(np.radians(GL_FOV_DEG) / 2) * min(1.0, h / w)
            self.setCameraPosition(distance=self._radius / (FILL_SHARE * half))

        def resizeGL(self, w, h):
            super().resizeGL(w, h)
            if self.picture is not None:
                self._frame_camera()

        def show_frame(self, frame: int, *, regions: bool = False, markers: bool = False,
                       tmj: bool = False) -> None:
            """Deform the mesh to `frame` and upload it (drawn at the next paint)."""
            p = self.picture
            if p is None:
                return
            self.frame = k = int(np.clip(frame, 0, p.n_frames - 1))
            allv = p.cavity_vertices(k).astype(np.float32)
            self.mesh_item.set_vertices(allv, vertex_normals(allv, self._faces, self._corners))
            if regions != getattr(self, "_regions_shown", False):
                self._regions_shown = regions
                self.mesh_item.set_colours(self._colours(regions))
            self.marker_item.setVisible(markers)
            if markers:
                self.marker_item.setData(pos=np.asarray(p.animation.positions[k], float))
            self.axis_item.setVisible(tmj)
            if tmj:
                self.axis_item.setData(pos=p.tmj_ends(k))

        def project(self, points: np.ndarray) -> np.ndarray:
            """Widget pixels ``(n, 2)`` (y down) of head-frame points ``(n, 3)``."""
            w, h = self.width(), self.height()
            m = (self.projectionMatrix((0, 0, w, h), (0, 0, w, h)) * self.viewMatrix()
                 * self.mesh_item.transform())
            mat = np.array(m.data(), float).reshape(4, 4).T
            p = np.column_stack([np.asarray(points, float), np.ones(len(points))]) @ mat.T
            ndc = p[:, :2] / p[:, 3:4]
            return np.column_stack([(ndc[:, 0] + 1) / 2 * w, (1 - ndc[:, 1]) / 2 * h])

        def rgb(self) -> np.ndarray:
            """``(h, w, 3)`` uint8: the view rendered now (``grabFramebuffer``)."""
            from PySide6.QtGui import QImage
            img = self.grabFramebuffer().convertToFormat(QImage.Format.Format_RGB888)
            a = np.frombuffer(img.constBits(), np.uint8, img.sizeInBytes())
            return a.reshape(img.height(), img.bytesPerLine())[:, :3 * img.width()].reshape(
                img.height(), img.width(), 3).copy()

    return FaceGLView
