"""The perception pipeline: images from the pan cameras → observations in the robot frame.

The same rule as the rig's (``Rig.observation_plan``), applied to what the detector found rather
than to cones: a landmark decoded by two or more cameras gives one triangulated stereo point per
camera pair; decoded by exactly one camera it gives that camera's bearing.

The pairs of one landmark are not independent: k cameras give k(k − 1)/2 points from the same k
bearings, each bearing in k − 1 of them. Each pair's point carries the information of its two
bearings, so the pairs together carry every bearing's k − 1 times; an estimator that fuses them as
independent (as the paper's EKF does) would be k − 1 times too confident — twice, with three
cameras. Each pair's covariance is therefore the triangulation's times (k − 1): to first order the
pairs of a landmark then fuse to exactly what its k bearings say (the fused mean is unchanged; it is
the best linear estimate either way). A pair whose rays do not meet is dropped without changing the
others' factor, which leaves them slightly cautious.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..rig import Rig
from ..types import Observation
from .detect import DetectionReport, MarkerDetector
from .geometry import PanCamera, triangulate

__all__ = ["Perception", "PerceptionResult"]


@dataclass(frozen=True, eq=False)
class PerceptionResult:
    """What one set of images gave.

    Attributes:
        observations: for the estimator, in landmark order.
        reports: the detector's report of each camera's image.
        seen: which camera decoded which landmark, shape (N, C), bool.
        bearings: robot-frame bearing of each landmark from each camera that decoded it, NaN
            elsewhere, shape (N, C), rad.
        stereo_rejected: camera pairs whose rays did not meet in front of both cameras.
    """

    observations: list[Observation]
    reports: tuple[DetectionReport, ...]
    seen: np.ndarray
    bearings: np.ndarray
    stereo_rejected: int


class Perception:
    """Turns the images of a set of pan cameras into observations of the scenario's landmarks.

    Args:
        cameras: the cameras, in the rig's order.
        detector: finds and decodes markers in one image.
        marker_ids: the id on each landmark's marker, in landmark order (``Scenario.marker_ids``).
        bearing_sigma_rad: standard deviation of one camera's bearing to a marker centre, rad. A
            bearing observation gets variance σ²; a stereo point gets σ² propagated through the
            triangulation (range error grows with the square of the range), times k − 1 when k
            cameras decoded the landmark (see the module's docstring).
    """

    def __init__(self, cameras: Sequence[PanCamera], detector: MarkerDetector, marker_ids: Sequence[int],
                 bearing_sigma_rad: float):
        if not cameras:
            raise ConfigError("perception needs at least one camera", key="cameras")
        if not (np.isfinite(bearing_sigma_rad) and bearing_sigma_rad > 0):
            raise ConfigError(f"must be a finite number > 0, got {bearing_sigma_rad!r}", key="bearing_sigma_deg")
        self.cameras = tuple(cameras)
        self.detector = detector
        self.landmark_of = {int(m): j for j, m in enumerate(marker_ids)}
        if len(self.landmark_of) != len(marker_ids):
            raise ConfigError(f"marker ids must be unique, got {list(marker_ids)}", key="marker_ids")
        self.bearing_sigma_rad = float(bearing_sigma_rad)

    def process(self, images: Sequence[np.ndarray], pan_rad: np.ndarray) -> PerceptionResult:
        """Observations from one image per camera, taken with the cameras at their measured pan
        angles ``pan_rad`` (C,), rad."""
        pan_rad = np.asarray(pan_rad, dtype=float).reshape(-1)
        if len(images) != len(self.cameras) or len(pan_rad) != len(self.cameras):
            raise ConfigError(
                f"{len(self.cameras)} cameras but {len(images)} images and {len(pan_rad)} pan angles",
                key="cameras",
            )
        n = len(self.landmark_of)
        bearings = np.full((n, len(self.cameras)), np.nan)
        reports = tuple(self.detector.detect(image) for image in images)
        for c, (camera, report) in enumerate(zip(self.cameras, reports)):
            for det in report.detections:
                j = self.landmark_of.get(det.marker_id)
                if j is not None:  # the detector's own id set may be wider than the scenario's
                    bearings[j, c] = camera.bearing(det.centre[0], pan_rad[c])
        observations, rejected = self.observations(bearings)
        return PerceptionResult(observations, reports, ~np.isnan(bearings), bearings, rejected)

    def observations(self, bearings: np.ndarray) -> tuple[list[Observation], int]:
        """The rig's rule applied to measured bearings: the observations, in landmark order, and the
        number of camera pairs whose rays did not meet in front of both cameras.

        Args:
            bearings: robot-frame bearing of each landmark from each camera, NaN where the camera
                did not decode it, shape (N, C), rad.
        """
        bearings = np.asarray(bearings, dtype=float)
        if bearings.ndim != 2 or bearings.shape[1] != len(self.cameras):
            raise ConfigError(f"bearings must be (landmarks, {len(self.cameras)} cameras), got shape {bearings.shape}",
                              key="bearings")
        var = self.bearing_sigma_rad**2
        out: list[Observation] = []
        rejected = 0
        for j, seen in enumerate(~np.isnan(bearings)):
            shared = int(seen.sum()) - 1  # pairs each bearing is in (stereo: k − 1 ≥ 1)
            for kind, cams in Rig.observation_plan(seen):
                origins = np.array([self.cameras[c].offset_m for c in cams], dtype=float)
                if kind == "bearing":
                    out.append(Observation(j, "bearing", bearings[j, list(cams)], np.array([[var]]), cams, origins[0]))
                    continue
                point = triangulate(origins, bearings[j, list(cams)], self.bearing_sigma_rad)
                if point is None:
                    rejected += 1
                else:
                    out.append(Observation(j, "stereo", point[0], shared * point[1], cams))
        return out, rejected
