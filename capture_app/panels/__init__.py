"""Dockable panels of the main window, one per pipeline step.

``PANELS`` lists (name, title, factory(ctx, parent) -> QWidget, dock area);
the name is what ``visemes-app --panel NAME`` takes.
"""

from __future__ import annotations

from PySide6.QtCore import Qt


def _calibration(ctx, parent):
    from capture_app.panels.calibration import CalibrationPanel
    return CalibrationPanel(ctx, parent)


def _tracking(ctx, parent):
    from capture_app.panels.tracking import TrackingPanel
    return TrackingPanel(ctx, parent)


def _visemes(ctx, parent):
    from capture_app.panels.visemes import VisemePanel
    return VisemePanel(ctx, parent)


def _face(ctx, parent):
    from capture_app.panels.face import FacePanel
    return FacePanel(ctx, parent)


def _workflow(ctx, parent):
    from capture_app.panels.workflow import WorkflowPanel
    return WorkflowPanel(ctx, parent)


def _trajectories(ctx, parent):
    from capture_app.panels.trajectories import TrajectoryPanel
    return TrajectoryPanel(ctx, parent)


def _segmentation(ctx, parent):
    from capture_app.panels.segmentation import SegmentationPanel
    return SegmentationPanel(ctx, parent)


_RIGHT = Qt.DockWidgetArea.RightDockWidgetArea
_BOTTOM = Qt.DockWidgetArea.BottomDockWidgetArea

PANELS = (
    ("tracking", "Detection and tracking", _tracking, _RIGHT),
    ("calibration", "Calibration", _calibration, _RIGHT),
    ("trajectories", "Trajectories", _trajectories, _BOTTOM),
    ("visemes", "Visemes", _visemes, _BOTTOM),
    ("face", "Face preview", _face, _BOTTOM),
    ("workflow", "Workflow", _workflow, _RIGHT),
    ("segmentation", "Segmentation", _segmentation, _BOTTOM),
)
