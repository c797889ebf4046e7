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
from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import DeviceError
from ..perception import Intrinsics, MarkerDetector, PanCamera, Perception
from ..perception.detect import opencv_message, quad_centre, quad_side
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

    Attributes:
        intrinsics: the calibration as an :class:`~gazefg.perception.Intrinsics` of the full frame
            (frame pixels); each detection image has its own, scaled (see :meth:`prepare`).
    """

    def __init__(self, name: str, intrinsics: dict, detect_width_px: int | None = None):
        self.name = name
        self.fx, self.fy = float(intrinsics["fx"]), float(intrinsics["fy"])
        self.cx, self.cy = float(intrinsics["cx"]), float(intrinsics["cy"])
        self.dist = np.asarray(intrinsics.get("dist") or [], dtype=float)
        self.calibrated_size = (intrinsics["width"], intrinsics["height"]) if "width" in intrinsics else None
        self.detect_width_px = detect_width_px
        # The calibration as the pipeline's camera model, in frame pixels. Directions need only fx and cx;
        # without a calibrated size, the size is the one centred on the principal point.
        size = self.calibrated_size or (max(1, math.ceil(2 * self.cx + 1)), max(1, math.ceil(2 * self.cy + 1)))
        self.intrinsics = Intrinsics(int(size[0]), int(size[1]), self.fx, self.fy, self.cx, self.cy)
        # Per frame size (W, H): the undistortion maps, and the detection image's size, scale and intrinsics.
        self._maps: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        self._scaled: dict[tuple[int, int], tuple[tuple[int, int], tuple[float, float], Intrinsics]] = {}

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
        size, scale, intrinsics = self._detection_geometry(width, height)
        if size != (width, height):
            grey = cv2.resize(grey, size, interpolation=cv2.INTER_AREA)  # area: no aliasing of the modules
        return _Prepared(grey, intrinsics, scale)

    def _detection_geometry(self, width: int, height: int) -> tuple[tuple[int, int], tuple[float, float], Intrinsics]:
        """The detection image of a ``width``×``height`` frame: its size, the scale (sx, sy) from frame
        pixels to it, and its intrinsics (computed once per frame size)."""
        if (width, height) not in self._scaled:
            size, sx, sy = (width, height), 1.0, 1.0
            if self.detect_width_px is not None and width > self.detect_width_px:
                size = (self.detect_width_px, max(1, round(height * self.detect_width_px / width)))
                sx, sy = size[0] / width, size[1] / height
            intrinsics = Intrinsics(size[0], size[1], self.fx * sx, self.fy * sy,
                                    (self.cx + 0.5) * sx - 0.5, (self.cy + 0.5) * sy - 0.5)
            self._scaled[(width, height)] = (size, (sx, sy), intrinsics)
        return self._scaled[(width, height)]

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

    Attributes:
        perception: the pipeline, built once: its cameras are the calibrated ones at their mounts, in
            rig order; it turns each step's bearings (NaN for a camera without a frame) into observations.
    """

    def __init__(self, cameras: Sequence[CameraImaging], mounts_m: Sequence[Sequence[float]],
                 detector: MarkerDetector, marker_ids: Sequence[int], bearing_sigma_rad: float,
                 marker_size_m: float | None = None):
        self.cameras = tuple(cameras)
        self.mounts_m = [tuple(float(v) for v in m) for m in mounts_m]
        self.detector, self.marker_ids = detector, tuple(marker_ids)
        self.bearing_sigma_rad, self.marker_size_m = float(bearing_sigma_rad), marker_size_m
        self.perception = Perception([PanCamera(c.intrinsics, m) for c, m in zip(self.cameras, self.mounts_m)],
                                     detector, self.marker_ids, self.bearing_sigma_rad)

    def __call__(self, frames: Sequence[Frame | None], pans_rad: np.ndarray) -> Detected:
        pans_rad = np.asarray(pans_rad, dtype=float)
        perception = self.perception
        # A camera without a frame has no bearings (NaN): the pipeline's rule runs on those that delivered,
        # and the observations keep rig indices.
        bearings = np.full((len(perception.landmark_of), len(self.cameras)), np.nan)
        markers, counts, errors = [], {}, {}
        for k, frame in enumerate(frames):
            imaging = self.cameras[k]
            if frame is None:
                continue
            if not frame.image.size:  # a broken transfer: no frame either, but one worth reporting
                errors[imaging.name] = "the frame is empty"
                continue
            try:
                prepared = imaging.prepare(frame.image)
            except cv2.error as exc:  # e.g. a frame of 2 or 4 channels: a fault of that frame, not of the run
                errors[imaging.name] = (f"the frame ({'×'.join(map(str, frame.image.shape))}, {frame.image.dtype}) "
                                        f"could not be prepared for detection: {opencv_message(exc)}")
                continue
            report = self.detector.detect(prepared.image)
            for det in report.detections:
                j = perception.landmark_of.get(det.marker_id)
                if j is None:  # the detector's own id set may be wider than the mission's
                    continue
                # In frame pixels, with the calibrated camera: the same direction as in the detection image
                # with its scaled intrinsics (the downscale is affine in u, and so is the camera's model).
                corners = prepared.to_frame(det.corners)
                centre = quad_centre(corners)
                bearings[j, k] = perception.cameras[k].bearing(centre[0], pans_rad[k])
                markers.append(self._record(imaging, det, corners, centre, j, float(bearings[j, k])))
            noted = {"decode_failures": report.decode_failures, "unknown": list(report.unknown),
                     "rejected": report.rejected}
            if any(noted.values()):
                counts[imaging.name] = noted
            if report.errors:
                errors[imaging.name] = "; ".join(report.errors)
        observations, rejected = perception.observations(bearings)
        if rejected:
            counts["stereo_rejected"] = rejected
        return Detected(observations, markers, counts, errors)

    def _record(self, imaging: CameraImaging, det, corners: np.ndarray, centre: np.ndarray, landmark: int,
                bearing_rad: float) -> dict:
        """One decoded marker, JSON-ready; ``corners``, ``centre`` in frame pixels; ``bearing_rad`` robot
        frame, from the mount."""
        side_px = quad_side(corners)
        record = {"camera": imaging.name, "marker_id": det.marker_id, "landmark": landmark,
                  "centre_px": [round(float(v), 3) for v in centre], "side_px": round(side_px, 2),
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
