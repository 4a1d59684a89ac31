"""Capture (Sections 3.1-3.3): calibration, marker detection, tracking, triangulation, head frame.

The camera-group API sits at this level, as in aniposelib::

    from analysis.capture import CameraGroup, triangulate, project, reprojection_error
"""

from analysis.capture.cameras import Camera, CameraGroup
from analysis.capture.triangulation import project, reprojection_error, triangulate

__all__ = ["Camera", "CameraGroup", "project", "reprojection_error", "triangulate"]
