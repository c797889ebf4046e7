"""Perception shared by the pybullet world and the robot: markers in images → robot-frame observations.

Nothing here depends on a simulator: :mod:`.markers` generates the patterns, :mod:`.detect` finds and
decodes them (OpenCV) with sub-pixel corners, :mod:`.geometry` turns pixels into bearings and
triangulates, :mod:`.pipeline` applies the rig's stereo/bearing rule to what was detected.
"""

from .detect import Detection, DetectionReport, MarkerDetector
from .geometry import Intrinsics, PanCamera, triangulate
from .markers import MARKER_KINDS, MarkerPattern, marker_pattern
from .pipeline import Perception, PerceptionResult

__all__ = [
    "Detection",
    "DetectionReport",
    "MarkerDetector",
    "Intrinsics",
    "PanCamera",
    "triangulate",
    "MARKER_KINDS",
    "MarkerPattern",
    "marker_pattern",
    "Perception",
    "PerceptionResult",
]
