"""``visemes-app [SESSION] [--screenshot PNG [--panel NAME]]``: the workbench window."""

from __future__ import annotations

import argparse
import os
import sys
import traceback
from typing import Sequence

SCREENSHOT_SIZE = (1500, 950)
"""Window size of ``--screenshot`` without ``--size``: the same picture whatever was remembered."""


def build_parser() -> argparse.ArgumentParser:
    """The command-line parser of ``visemes-app``."""
    p = argparse.ArgumentParser(
        prog="visemes-app",
        description="The visual-speech workbench: open a stereo session, calibrate, track the "
                    "dots, and look at the 3D trajectories.")
    p.add_argument("session", nargs="?", help="session folder (holding session.json)")
    p.add_argument("--screenshot", metavar="PNG",
                   help="render the window offscreen to this PNG file and exit")
    p.add_argument("--panel", metavar="NAME",
                   help="with --screenshot: render only this panel (views, timeline, tracking, "
                        "calibration, trajectories, segmentation, visemes, face, workflow, "
                        "messages)")
    p.add_argument("--frame", type=int, default=None,
                   help="session frame to show first (default: the labels' frame, or the first "
                        "frame every camera recorded)")
    p.add_argument("--size", default=None, metavar="WxH",
                   help="window size in pixels (default: the size the window had when last "
                        "closed; with --screenshot: %dx%d); a size smaller than the layout "
                        "allows gives the smallest one, said on stderr" % SCREENSHOT_SIZE)
    p.add_argument("--settings", metavar="INI",
                   help="remember recent sessions and the layout in this file instead of the "
                        "user's settings (with --screenshot: the layout is read from it, and "
                        "it is never written; without --settings: the default layout, and the "
                        "user's settings are left alone)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the window (or render a screenshot and exit); returns the exit code."""
    args = build_parser().parse_args(argv)
    size = SCREENSHOT_SIZE if args.screenshot else None
    if args.size is not None:
        try:
            size = _parse_size(args.size)
        except ValueError:
            print(f"visemes-app: error: --size must be WIDTHxHEIGHT (e.g. 1500x950), "
                  f"got {args.size!r}", file=sys.stderr)
            return 2
    if args.panel and not args.screenshot:
        print("visemes-app: error: --panel needs --screenshot", file=sys.stderr)
        return 2
    if args.screenshot and "QT_QPA_PLATFORM" not in os.environ:
        os.environ["QT_QPA_PLATFORM"] = "offscreen"
    problem = no_display()
    if problem:
        print(f"visemes-app: error: {problem}", file=sys.stderr)
        return 2

    from PySide6.QtCore import QSettings
    from PySide6.QtWidgets import QApplication

    from capture_app.main_window import APP, ORG, MainWindow

    app = QApplication.instance() or QApplication([sys.argv[0]])
    app.setOrganizationName(ORG)
    app.setApplicationName(APP)
    scratch = None
    if args.screenshot:
        # the window writes its layout and recent sessions as it goes and when it closes:
        # a screenshot works on a copy, and the settings it was given stay as they were
        import shutil
        import tempfile
        scratch = tempfile.TemporaryDirectory()
        ini = os.path.join(scratch.name, "settings.ini")
        if args.settings and os.path.isfile(args.settings):
            shutil.copyfile(args.settings, ini)
        settings = QSettings(ini, QSettings.Format.IniFormat)
    elif args.settings:
        settings = QSettings(args.settings, QSettings.Format.IniFormat)
    else:
        settings = None
    window = MainWindow(settings=settings)
    hook = sys.excepthook
    try:
        return _run(app, window, args, size)
    finally:
        sys.excepthook = hook
        _dispose(app, window)
        if scratch is not None:
            scratch.cleanup()


_HEADLESS_PLATFORMS = ("offscreen", "minimal", "vnc", "eglfs", "linuxfb", "vkkhrdisplay")


def no_display(environ=None, platform: str | None = None) -> str | None:
    """Why the window cannot be shown here (no X or Wayland display), or None.

    Checked before Qt starts: without a display Qt aborts the process (exit 134)
    with a message about a platform plugin.
    """
    env = os.environ if environ is None else environ
    platform = sys.platform if platform is None else platform
    if not platform.startswith(("linux", "freebsd", "openbsd", "netbsd")):
        return None
    qpa = env.get("QT_QPA_PLATFORM", "").split(":")[0].strip().lower()
    if qpa in _HEADLESS_PLATFORMS:
        return None
    if qpa in ("xcb", "") and env.get("DISPLAY"):
        return None
    if qpa.startswith("wayland") or qpa == "":
        if env.get("WAYLAND_DISPLAY"):
            return None
    return ("there is no display to show the window on (DISPLAY and WAYLAND_DISPLAY are not "
            "set" + (f", QT_QPA_PLATFORM={qpa}" if qpa else "") + "): use --screenshot PNG "
            "to render it to a file, or run it inside a desktop session (ssh -X, xvfb-run)")


def _parse_size(text: str) -> tuple[int, int]:
    """``"WxH"`` as positive ``(width, height)``; ValueError otherwise."""
    width, height = (int(x) for x in text.lower().split("x"))
    if width <= 0 or height <= 0:
        raise ValueError(text)
    return width, height


def _run(app, window, args: argparse.Namespace, size: tuple[int, int] | None) -> int:
    """Open the session in `window`, then render the screenshot or run the event loop."""
    if not args.screenshot:
        _install_excepthook(window)
    if size is not None:
        # after MainWindow restored the remembered geometry: only an explicit size overrides it
        window.resize(*size)
    window.show()
    if args.session:
        # as File > Open does: in the background, the window drawn and usable meanwhile
        if args.frame is not None:
            window.openFinished.connect(
                lambda ok: ok and window.frames.set_frame(args.frame))
        started = window.open_session(args.session, background=True)
        if args.screenshot:
            ok = started and _wait_opened(app, window)
            if not ok:
                print(f"visemes-app: error: {window.messages.messages[-1].text}",
                      file=sys.stderr)
                return 2
    if not args.screenshot:
        if args.size is not None:
            _report_size(window, size)
        return app.exec()
    app.processEvents()
    if args.size is not None:
        _report_size(window, size)
    try:
        path = window.screenshot(args.screenshot, args.panel)
    except ValueError as exc:
        print(f"visemes-app: error: {exc}", file=sys.stderr)
        return 2
    print(path)
    return 0


def _wait_opened(app, window, timeout_s: float = 600.0) -> bool:
    """Run the event loop until the session opening in the background is shown (True) or
    could not be (False), then until the views show their frame and every panel is filled
    (for a screenshot of the whole of it). Each of the two waits gives up after ``timeout_s``
    (a starved machine may take minutes; a finished opening ends the first wait at once)."""
    import time

    from PySide6.QtCore import QEventLoop, QTimer

    result: list[bool] = []
    loop = QEventLoop()
    window.openFinished.connect(lambda ok: (result.append(ok), loop.quit()))
    QTimer.singleShot(int(1000 * timeout_s), loop.quit)
    if window.opening:
        loop.exec()
    elif window.session.is_open:  # (opened at once)
        result.append(True)
    if not (result and result[0]):
        return False
    window.ctx.gui.flush()
    deadline = time.monotonic() + timeout_s
    view = window.view
    while (view.waiting is not None or view.shown_frame != window.frames.frame
           or any(getattr(p, "drawing_pending", False) for p in window.panels.values())) \
            and time.monotonic() < deadline:
        app.processEvents(QEventLoop.ProcessEventsFlag.AllEvents, 20)
        time.sleep(0.005)
    return True


def _report_size(window, asked: tuple[int, int]) -> None:
    """Say on stderr when the shown window is not the size asked for with ``--size``."""
    got = (window.width(), window.height())
    if got == tuple(asked):
        return
    why = ("the smallest the layout allows" if got[0] >= asked[0] and got[1] >= asked[1]
           else "not the %dx%d asked for" % asked)
    print(f"visemes-app: window is {got[0]}x{got[1]}: {why}", file=sys.stderr)


def _dispose(app, window) -> None:
    """Close `window` and delete it and its children now, while the application still exists.

    Left to the interpreter's exit, PySide deletes the remaining wrapped objects in no
    particular order, and a pyqtgraph item deleted after its scene crashes the process.
    """
    from PySide6.QtCore import QCoreApplication, QEvent

    if window.isVisible():
        window.close()
    window.deleteLater()
    QCoreApplication.sendPostedEvents(None, QEvent.Type.DeferredDelete)
    app.processEvents()


def _install_excepthook(window) -> None:
    """Show an unexpected exception in the window's messages instead of crashing."""
    previous = sys.excepthook

    def hook(kind, value, tb):
        if issubclass(kind, KeyboardInterrupt):
            return previous(kind, value, tb)
        value.gui_traceback = "".join(traceback.format_exception(kind, value, tb))
        try:
            window.messages.exception(value, "unexpected error")
        except Exception:
            previous(kind, value, tb)
        print(value.gui_traceback, file=sys.stderr)

    sys.excepthook = hook


if __name__ == "__main__":
    sys.exit(main())
