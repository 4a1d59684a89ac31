"""The views' composites: pixel placement, overlays, and composites made ahead vs drawn directly."""

from __future__ import annotations

import time

import numpy as np
import pytest
from PySide6.QtCore import Qt
from PySide6.QtGui import QImage, QPainter, QTransform
from PySide6.QtTest import QTest

from capture_app.widgets.compositor import STYLES, Compositor, Geometry, Layer, outer_pixels

from _gui_helpers import make_window


def qimage_array(image: QImage) -> np.ndarray:
    """(h, w, 4) uint8 BGRA copy of an RGB32 / ARGB32 QImage."""
    image = image.convertToFormat(QImage.Format.Format_RGB32)
    h, w = image.height(), image.width()
    return np.frombuffer(image.constBits(), np.uint8).reshape(h, image.bytesPerLine())[:, :4 * w] \
        .reshape(h, w, 4).copy()


def checker(h: int = 6, w: int = 8) -> np.ndarray:
    """A BGRA picture whose every pixel has its own colour (row in red, column in green)."""
    bgra = np.zeros((h, w, 4), np.uint8)
    bgra[..., 2] = 20 + 30 * np.arange(h)[:, None]
    bgra[..., 1] = 10 + 25 * np.arange(w)[None, :]
    bgra[..., 0] = 77
    bgra[..., 3] = 255
    return bgra


def geometry(scale: float, dx: float, dy: float, rect) -> Geometry:
    return Geometry.from_transform(QTransform(scale, 0, 0, scale, dx, dy), rect)


@pytest.mark.parametrize("scale, dx, dy", [(10.0, 20.0, 15.0), (7.3, 11.4, 9.7), (1.0, 3.5, 2.5)])
def test_each_image_pixel_covers_its_own_screen_square(qapp, scale, dx, dy):
    """Integer image coordinates are pixel centres: device point ``scale * u + dx`` is
    inside image pixel u, at any scale and sub-pixel offset."""
    bgra = checker()
    g = geometry(scale, dx, dy, (0, 0, int(8 * scale + 2 * dx) + 2, int(6 * scale + 2 * dy) + 2))
    out = Compositor(background="#000000").compose(bgra, {}, g).pixels
    h, w = bgra.shape[:2]
    jj, ii = np.meshgrid(np.arange(w), np.arange(h))
    # device pixels whose centres are well inside each image pixel (a quarter pixel in)
    for di in (-0.25, 0.0, 0.25):
        x = np.floor(scale * (jj + di) + dx).astype(int)
        y = np.floor(scale * (ii + di) + dy).astype(int)
        assert np.array_equal(out[y, x], bgra[ii, jj])
    # outside the picture: the background
    assert (out[0, 0, :3] == 0).all()
    assert (out[-1, -1, :3] == 0).all()


def test_overlay_symbol_is_centred_on_its_point(qapp):
    """A '+' marker at image point (3, 2) is drawn in device pixels around
    ``scale * (3, 2) + (dx, dy)``, the same size at any zoom."""
    bgra = np.zeros((6, 8, 4), np.uint8)
    bgra[..., 3] = 255
    style = STYLES["tracks"]
    layer = Layer(style, np.array([[3.0, 2.0]]), ("P1",), None)
    for scale in (4.0, 16.0):
        dx = dy = 10.0
        g = geometry(scale, dx, dy, (0, 0, int(8 * scale + 40), int(6 * scale + 40)))
        out = Compositor().compose(bgra, {"tracks": layer}, g).pixels
        green = (out[..., 1] > 150) & (out[..., 0] < 100) & (out[..., 2] < 100)
        cx, cy = 3 * scale + dx, 2 * scale + dy
        ys, xs = np.nonzero(green)
        # the cross: a horizontal and a vertical arm through (cx, cy), `size` px long
        row = xs[np.abs(ys - cy) < 1]
        col = ys[np.abs(xs - cx) < 1]
        assert abs(row.mean() - cx) < 1.0 and abs(col.mean() - cy) < 1.0
        assert style.size - 2 <= row.max() - row.min() + 1 <= style.size + 2
        assert style.size - 2 <= col.max() - col.min() + 1 <= style.size + 2


def test_composite_equals_direct_paint(qapp):
    """What is made ahead (compose) is pixel for pixel what is painted straight away."""
    bgra = (np.random.default_rng(1).integers(0, 255, (48, 64, 4))).astype(np.uint8)
    bgra[..., 3] = 255
    layers = {
        "tracks": Layer(STYLES["tracks"], np.array([[10.0, 20.0], [40.5, 30.25]]), ("P1", "P2"), None),
        "reproj": Layer(STYLES["reproj"], np.array([[11.0, 21.0]]), ("2.3px",),
                        np.array([[10.0, 20.0]])),
        "helmet": Layer(STYLES["helmet"], np.array([[50.0, 5.0]]), (), None),
    }
    rect = (7, 5, 300, 240)
    g = geometry(4.3, 9.2, 12.6, rect)
    c = Compositor()
    made = c.compose(bgra, layers, g).pixels
    screen = QImage(rect[0] + rect[2] + 10, rect[1] + rect[3] + 10, QImage.Format.Format_RGB32)
    screen.fill(0)
    p = QPainter(screen)
    c.paint(p, bgra, layers, g)
    p.end()
    direct = qimage_array(screen)[rect[1]:rect[1] + rect[3], rect[0]:rect[0] + rect[2]]
    assert np.array_equal(direct[..., :3], made[..., :3])


def test_outer_pixels_cover_the_rectangle():
    from PySide6.QtCore import QRectF

    assert outer_pixels(QRectF(9.0, 9.0, 788.5, 841.5)) == (9, 9, 789, 842)
    assert outer_pixels(QRectF(-0.4, 2.0000000001, 10.0, 5.0)) == (-1, 2, 11, 5)


def run_until(condition, timeout_s: float = 60.0) -> None:
    """Run the event loop until `condition()` holds (AssertionError after `timeout_s`)."""
    from PySide6.QtWidgets import QApplication

    deadline = time.perf_counter() + timeout_s
    while not condition():
        assert time.perf_counter() < deadline, f"not true after {timeout_s} s: {condition}"
        QApplication.processEvents()
        time.sleep(0.002)


def step(win, key=Qt.Key.Key_Right, pause: float = 0.05):
    """A key press at a person's pace: the new frame drawn (a frame not decoded yet is drawn
    when it is, off the GUI thread), then a pause in which the next frame is decoded and
    composed ahead (started once the frame is painted: waited for to its end)."""
    from PySide6.QtWidgets import QApplication

    QTest.keyClick(win, key)
    view = win.view
    run_until(lambda: view.waiting is None and view.shown_frame == win.frames.frame)
    deadline = time.perf_counter() + pause
    while time.perf_counter() < deadline:
        QApplication.processEvents()
        time.sleep(0.002)
    win.session.wait_prefetch()
    QApplication.processEvents()


def views_picture(win) -> np.ndarray:
    return qimage_array(win.view.graphics.grab().toImage())


def test_steps_at_a_persons_pace_blit_the_composites_made_ahead(qtbot, tmp_path, minimal_session):
    """Stepping at a person's pace paints the composites made ahead (no direct paints);
    the picture on the screen is the one a direct paint of the same frame gives."""
    from analysis.session.manifest import load_session
    from analysis.session.store import open_store

    # tracks in both views so that the composites carry overlays
    session = load_session(minimal_session)
    with open_store(session) as store:
        for view in ("left", "right"):
            uv = np.full((7, 2, 2), np.nan)
            uv[:, 0] = np.c_[10 + 3 * np.arange(7), np.full(7, 24.0)]
            uv[:, 1] = (50.0, 10.0)
            store.put_tracks(view, uv, np.zeros((7, 2), np.uint8), {"markers": ["P1", "P2"]})
    # both cameras recorded session frames 2..4 (left starts at 0, right at 2, 5 frames each)
    win = make_window(qtbot, tmp_path, minimal_session, frame=1)
    panes = win.view.panes
    step(win)
    step(win)
    direct = {v: p.image.painted_direct for v, p in panes.items()}
    step(win)  # frame 4: composed ahead during the pause, blitted on the press
    assert win.frames.frame == 4
    assert {v: p.image.painted_direct for v, p in panes.items()} == direct
    ahead = views_picture(win)
    win.view.refresh()  # the same frame drawn again, straight onto the screen
    qtbot.waitUntil(lambda: all(p.image.painted_direct > direct[v] for v, p in panes.items()))
    assert np.array_equal(views_picture(win)[..., :3], ahead[..., :3])
    pts, names = panes["left"].layer_points("tracks")
    assert names == ("P1", "P2") and np.allclose(pts[0], (10 + 3 * 4, 24.0))


def test_a_frame_a_camera_did_not_record_leaves_nothing_stale(qtbot, tmp_path, minimal_session):
    """Stepping past the end of the left video: its pane shows the background and the
    note, not the last picture or its overlays."""
    win = make_window(qtbot, tmp_path, minimal_session, frame=3)
    step(win)  # frame 4: the last frame of the left video (start 0, 5 frames)
    assert win.view.panes["left"].image.image is not None
    step(win)  # frame 5: left did not record it
    assert win.view.panes["left"].image.image is None
    picture = views_picture(win)
    pane = win.view.panes["left"]
    box = pane.box.sceneBoundingRect()
    inside = picture[int(box.top()) + 5:int(box.bottom()) - 5, int(box.left()) + 5:int(box.right()) - 5]
    grey = np.abs(inside[..., :3].astype(int) - 0x20).max(axis=-1) <= 2
    # the video was a flat grey 60 with a white dot: nothing of it is left on the screen
    # (but for the edges of the note's antialiased letters)
    assert (np.abs(inside[..., :3].astype(int) - 60).max(axis=-1) <= 8).mean() < 0.02
    assert grey.mean() > 0.9
    assert "not recorded" in pane.title.text()


def test_composites_made_in_threads_at_once_are_the_same(qapp):
    """The decode-ahead threads compose the two views at the same time (texts included,
    each thread with its own font): the results are those of one thread alone."""
    from concurrent.futures import ThreadPoolExecutor

    rng = np.random.default_rng(2)
    bgra = rng.integers(0, 255, (48, 64, 4)).astype(np.uint8)
    names = tuple(f"R{i}" for i in range(1, 16))
    layers = {"tracks": Layer(STYLES["tracks"], rng.uniform(0, 60, (15, 2)), names, None),
              "reproj": Layer(STYLES["reproj"], rng.uniform(0, 60, (15, 2)),
                              tuple(f"{r:.1f}px" for r in rng.uniform(1, 9, 15)),
                              rng.uniform(0, 60, (15, 2)))}
    g = geometry(5.0, 3.0, 4.0, (0, 0, 340, 260))
    want = Compositor().compose(bgra, layers, g).pixels
    c = Compositor()
    with ThreadPoolExecutor(max_workers=3) as pool:
        got = list(pool.map(lambda _: c.compose(bgra, layers, g).pixels, range(24)))
    assert all(np.array_equal(x, want) for x in got)


HIDPI_SCRIPT = r"""
import sys, time
import numpy as np
from pathlib import Path
from PySide6.QtCore import QSettings, Qt
from PySide6.QtTest import QTest
from PySide6.QtWidgets import QApplication
app = QApplication([])
sys.path.insert(0, sys.argv[3])
from test_gui_compositor import qimage_array, run_until, step
from capture_app.main_window import MainWindow
win = MainWindow(settings=QSettings(sys.argv[2], QSettings.Format.IniFormat))
win.resize(1400, 600)  # (the pictures reach past the views' edges, on half device pixels)
win.show()
win.activateWindow()
run_until(win.isActiveWindow)  # (a key press before that is lost)
assert win.open_session(sys.argv[1])
panes = win.view.panes
win.frames.set_frame(1)
run_until(lambda: win.view.waiting is None and win.view.shown_frame == 1)
win.view.setFocus()
for _ in range(2):
    step(win)
assert win.view.graphics.viewport().devicePixelRatioF() == 2.0
direct = [p.image.painted_direct for p in panes.values()]
step(win)  # frame 4: both cameras recorded it, composed ahead during the pause
assert win.frames.frame == 4, win.frames.frame
assert [p.image.painted_direct for p in panes.values()] == direct, "composites not used"
ahead = qimage_array(win.view.graphics.grab().toImage())
win.view.refresh()
run_until(lambda: all(p.image.painted_direct > d for p, d in zip(panes.values(), direct)))
again = qimage_array(win.view.graphics.grab().toImage())
assert ahead.shape == again.shape
assert ahead.shape[1] == 2 * win.view.graphics.width(), (ahead.shape, win.view.graphics.width())
same = (np.abs(ahead[..., :3].astype(int) - again[..., :3]).max(axis=-1) == 0).mean()
print("same", same)
# every pixel: the last physical row of a ViewBox whose edge is on half a device pixel too
# (the composite drew the picture there, the direct paint is clipped by the box)
assert same == 1.0, same
edges = [r for p in panes.values() for r in p.box.sceneBoundingRect().getRect()]
assert any(r % 1 for r in edges), f"no view edge on half a device pixel: {edges} (another size)"
"""


def test_hidpi_composites_have_the_screens_resolution(tmp_path, minimal_session):
    """On a screen of 2 physical pixels to a device pixel, the composites made ahead are
    drawn at the screen's resolution: the same picture as a direct paint, to the last
    physical row and column (the window's views' edges fall on half device pixels)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    from analysis.session.manifest import load_session
    from analysis.session.store import open_store

    with open_store(load_session(minimal_session)) as store:
        for view in ("left", "right"):
            uv = np.full((7, 1, 2), np.nan)
            uv[:, 0] = np.c_[10 + 3 * np.arange(7), np.full(7, 24.0)]
            store.put_tracks(view, uv, np.zeros((7, 1), np.uint8), {"markers": ["P1"]})
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen", QT_SCALE_FACTOR="2")
    done = subprocess.run([sys.executable, "-c", HIDPI_SCRIPT, str(minimal_session),
                           str(tmp_path / "s.ini"), str(Path(__file__).parent)],
                          env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]


def test_residuals_are_not_written_over_marker_names(qapp):
    """Residual labels were written over the names of the markers beside them (crowded lips,
    issue 15): they give way to the names, and to each other."""
    from PySide6.QtCore import QRectF

    comp = Compositor()
    g = geometry(1.0, 0.0, 0.0, (0, 0, 400, 300))
    # P1 and P3 close together, as on the lips; each one's reprojection 3-4 px off
    names = ("P1", "P3", "P2", "P4")
    uv = np.array([[100.0, 100.0], [70.0, 118.0], [132.0, 104.0], [96.0, 126.0]])
    proj = uv + np.array([[-3.0, 3.0], [2.5, 3.0], [-3.0, 2.0], [3.0, -2.5]])
    layers = {
        "tracks": Layer(STYLES["tracks"], uv, names, None),
        "reproj": Layer(STYLES["reproj"], proj, ("3.2px", "3.9px", "3.6px", "3.9px"), uv),
    }
    placed = comp.place_texts(layers, g)

    def rects(layer):
        return [QRectF(x, y, s.deviceIndependentSize().width(), s.deviceIndependentSize().height())
                for x, y, s in placed[layer]]

    name_rects, residual_rects = rects("tracks"), rects("reproj")
    assert len(name_rects) == 4 and len(residual_rects) == 4
    # where they were written before: the first residual covers P3's name
    sprite = comp.sprite("3.2px", STYLES["reproj"].text_color)
    ax, ay = STYLES["reproj"].anchor
    old = QRectF(round(proj[0, 0] - ax * sprite.deviceIndependentSize().width()),
                 round(proj[0, 1] - ay * sprite.deviceIndependentSize().height()),
                 sprite.deviceIndependentSize().width(), sprite.deviceIndependentSize().height())
    assert any(old.intersects(r) for r in name_rects)
    for i, r in enumerate(residual_rects):
        assert not any(r.intersects(n) for n in name_rects), (i, r)
        assert not any(r.intersects(o) for j, o in enumerate(residual_rects) if j != i), (i, r)
        # still beside its own point: within two text heights of it
        centre = r.center()
        assert abs(centre.x() - proj[i, 0]) < 1.5 * r.width() and \
            abs(centre.y() - proj[i, 1]) < 2.5 * r.height()
    # and the composite draws them there: a residual's pixels at its placed rectangle
    image = qimage_array(comp.compose(None, layers, g).qimage)
    x, y, s = placed["reproj"][0]
    w, h = int(s.deviceIndependentSize().width()), int(s.deviceIndependentSize().height())
    patch = image[y:y + h, x:x + w, :3].astype(int)
    assert (np.abs(patch - np.array([0x80, 0x80, 0xff])).sum(axis=-1) < 120).any()
