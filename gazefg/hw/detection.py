"""Marker detection on the robot: one grab and the measured pans → observations and a log record.

The perception pipeline of the pybullet world (:mod:`gazefg.perception`) runs unchanged. What the
robot adds in front of it is what real cameras need:

- each camera's calibrated intrinsics (``gazefg calibrate-camera``); a frame with lens distortion is
  undistorted first (one remap, maps computed once per frame size), so the pipeline's pinhole model
  holds;
- large frames (the paper's 2048×2048) are downscaled for detection (``detect_width_px``): the
  detector's cost grows with the pixels, while the corner refinement (every edge pixel of the code
  aligned to its pattern) is already good to a few hundredths of a pixel at the smaller scale —
  ``bench/robot_loop.py`` measures both time and bearing error;
- a camera without a frame this step (a timeout) is left out: the stereo/bearing rule runs on the
  cameras that delivered.

Pixel coordinates follow OpenCV (pixel centres at integers); a downscale by ``s`` maps the frame's
pixel ``u`` to ``(u + 0.5)·s − 0.5``, which is how ``cv2.resize`` samples.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np

from ..errors import DeviceError
from ..perception import Intrinsics, MarkerDetector, PanCamera, Perception
from ..perception.detect import quad_centre
from .devices import Frame
from .robot import Detected

__all__ = ["CameraImaging", "MarkerPerception", "marker_direction"]


@dataclass(frozen=True)
class _Prepared:
    """A frame made ready for the detector: ``image`` grey (h, w) uint8, its ``intrinsics``, and the
    ``scale`` (sx, sy) from frame pixels to detection pixels."""

    image: np.ndarray
    intrinsics: Intrinsics
    scale: tuple[float, float]

    def to_frame(self, points_px: np.ndarray) -> np.ndarray:
        """Detection-image points (..., 2) back in frame pixels."""
        s = np.asarray(self.scale)
        return (np.asarray(points_px, dtype=float) + 0.5) / s - 0.5


class CameraImaging:
    """How one camera's frames become detection images, with the intrinsics of what comes out.

    Args:
        name: the camera's name (for messages).
        intrinsics: the calibration: ``fx, fy, cx, cy`` (px, of the full frame), ``dist`` (OpenCV
            distortion coefficients, may be empty), and optionally ``width, height`` (px), the frame
            size it was made at — a frame of another size is then a :class:`DeviceError`.
        detect_width_px: frames wider than this are downscaled to this width for detection;
            ``None`` detects at full resolution.
    """

    def __init__(self, name: str, intrinsics: dict, detect_width_px: int | None = None):
        self.name = name
        self.fx, self.fy = float(intrinsics["fx"]), float(intrinsics["fy"])
        self.cx, self.cy = float(intrinsics["cx"]), float(intrinsics["cy"])
        self.dist = np.asarray(intrinsics.get("dist") or [], dtype=float)
        self.calibrated_size = (intrinsics["width"], intrinsics["height"]) if "width" in intrinsics else None
        self.detect_width_px = detect_width_px
        self._maps: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}

    def prepare(self, image: np.ndarray) -> _Prepared:
        """The detection image of a frame (grey (H, W) or BGR (H, W, 3) uint8)."""
        height, width = image.shape[:2]
        if self.calibrated_size is not None and (width, height) != tuple(self.calibrated_size):
            raise DeviceError(f"camera {self.name}: frame is {width}×{height} px but its intrinsics were calibrated "
                              f"at {self.calibrated_size[0]}×{self.calibrated_size[1]}; recalibrate "
                              "(gazefg calibrate-camera) or set the camera's size")
        grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        if np.any(self.dist):
            grey = cv2.remap(grey, *self._undistort_maps(width, height), cv2.INTER_LINEAR)
        sx = sy = 1.0
        if self.detect_width_px is not None and width > self.detect_width_px:
            size = (self.detect_width_px, max(1, round(height * self.detect_width_px / width)))
            grey = cv2.resize(grey, size, interpolation=cv2.INTER_AREA)  # area: no aliasing of the modules
            sx, sy = size[0] / width, size[1] / height
        intrinsics = Intrinsics(grey.shape[1], grey.shape[0], self.fx * sx, self.fy * sy,
                                (self.cx + 0.5) * sx - 0.5, (self.cy + 0.5) * sy - 0.5)
        return _Prepared(grey, intrinsics, (sx, sy))

    def _undistort_maps(self, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
        if (width, height) not in self._maps:
            K = np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])
            # The undistorted image keeps the camera matrix, so fx…cy describe it as they are.
            self._maps[(width, height)] = cv2.initUndistortRectifyMap(K, self.dist, None, K, (width, height),
                                                                      cv2.CV_16SC2)
        return self._maps[(width, height)]


class MarkerPerception:
    """The robot's :class:`~gazefg.hw.robot.Detector`: :class:`~gazefg.perception.Perception` on the
    frames of the cameras that delivered, with their calibrated intrinsics and measured pans.

    Args:
        cameras: each camera's imaging, in rig order.
        mounts_m: each camera's pan axis in the robot frame, (C, 2), m.
        detector: the marker detector (its ``known_ids`` the mission's marker ids).
        marker_ids: the marker id of each landmark, in landmark order.
        bearing_sigma_rad: one camera's bearing noise, rad, as the observations declare it.
        marker_size_m: side of the printed code (without quiet zone), m; when given, each logged
            detection carries the range its apparent size implies (a check on the triangulation).
    """

    def __init__(self, cameras: Sequence[CameraImaging], mounts_m: Sequence[Sequence[float]],
                 detector: MarkerDetector, marker_ids: Sequence[int], bearing_sigma_rad: float,
                 marker_size_m: float | None = None):
        self.cameras = tuple(cameras)
        self.mounts_m = [tuple(float(v) for v in m) for m in mounts_m]
        self.detector, self.marker_ids = detector, tuple(marker_ids)
        self.bearing_sigma_rad, self.marker_size_m = float(bearing_sigma_rad), marker_size_m

    def __call__(self, frames: Sequence[Frame | None], pans_rad: np.ndarray) -> Detected:
        # An empty image (a broken transfer) is no frame either, but one worth reporting.
        errors = {self.cameras[k].name: "the frame is empty" for k, f in enumerate(frames)
                  if f is not None and not f.image.size}
        present = [k for k, frame in enumerate(frames) if frame is not None and frame.image.size]
        if not present:
            return Detected([], errors=errors)
        prepared = [self.cameras[k].prepare(frames[k].image) for k in present]
        perception = Perception([PanCamera(p.intrinsics, self.mounts_m[k]) for k, p in zip(present, prepared)],
                                self.detector, self.marker_ids, self.bearing_sigma_rad)
        result = perception.process([p.image for p in prepared], np.asarray(pans_rad, dtype=float)[present])
        # Observations name cameras by their index among those that delivered: back to rig indices.
        observations = [replace(o, cameras=tuple(present[c] for c in o.cameras)) for o in result.observations]
        markers, counts = [], {}
        for i, (k, p, report) in enumerate(zip(present, prepared, result.reports)):
            name = self.cameras[k].name
            for det in report.detections:
                j = perception.landmark_of[det.marker_id]
                markers.append(self._record(self.cameras[k], det, p, j, float(result.bearings[j, i])))
            noted = {"decode_failures": report.decode_failures, "unknown": list(report.unknown),
                     "rejected": report.rejected}
            if any(noted.values()):
                counts[name] = noted
            if report.errors:
                errors[name] = "; ".join(report.errors)
        if result.stereo_rejected:
            counts["stereo_rejected"] = result.stereo_rejected
        return Detected(observations, markers, counts, errors)

    def _record(self, imaging: CameraImaging, det, prepared: _Prepared, landmark: int, bearing_rad: float) -> dict:
        """One decoded marker, JSON-ready, in frame pixels; ``bearing_rad`` robot frame, from the mount."""
        corners = prepared.to_frame(det.corners)
        side_px = float(np.mean(np.linalg.norm(corners - np.roll(corners, 1, axis=0), axis=1)))
        record = {"camera": imaging.name, "marker_id": det.marker_id, "landmark": landmark,
                  "centre_px": [round(float(v), 3) for v in quad_centre(corners)], "side_px": round(side_px, 2),
                  "bearing_deg": round(math.degrees(bearing_rad), 4), "refined": det.refined}
        if self.marker_size_m is not None:
            # Frontal pinhole approximation: a plausibility check on the triangulation, not a measurement.
            record["range_from_size_m"] = round(imaging.fx * self.marker_size_m / side_px, 3)
        return record


def marker_direction(imaging: CameraImaging, detector: MarkerDetector, image: np.ndarray) -> float | None:
    """Direction of the one decoded marker in ``image`` off the camera's optical axis, rad,
    counter-clockwise (left of the axis is positive); ``None`` when no marker is decoded.

    Raises:
        DeviceError: several markers are decoded (the detector's ``known_ids`` should single one out).
    """
    prepared = imaging.prepare(image)
    detections = detector.detect(prepared.image).detections
    if len(detections) > 1:
        ids = ", ".join(str(d.marker_id) for d in detections)
        raise DeviceError(f"camera {imaging.name}: several markers in view (ids {ids}); name the calibration "
                          "marker's id")
    if not detections:
        return None
    return float(prepared.intrinsics.direction(detections[0].centre[0]))
