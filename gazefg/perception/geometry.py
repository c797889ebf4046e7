"""From pixels to robot-frame measurements: camera intrinsics, pan cameras, and 2-D triangulation.

The cameras are level (no tilt, no roll) on vertical pan axes, so a pixel's column alone gives the
horizontal direction to what it shows, whatever its height: with focal length ``fx`` and principal
point ``cx`` (px), the direction is ``atan2(cx − u, fx)`` left of the optical axis. The optical
centre sits on the pan axis, so a camera's position in the robot frame does not change as it pans.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..models import wrap_angle

__all__ = ["Intrinsics", "PanCamera", "triangulate"]


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of an undistorted image (OpenCV's pixel convention: centres at integers).

    Attributes:
        width, height: image size, px.
        fx, fy: focal lengths, px.
        cx, cy: principal point, px.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        if self.width < 1 or self.height < 1 or not (self.fx > 0 and self.fy > 0):
            raise ConfigError(
                f"intrinsics need a positive image size and focal lengths, got {self.width}×{self.height}, "
                f"fx={self.fx}, fy={self.fy}",
                key="intrinsics",
            )

    @classmethod
    def from_hfov(cls, width: int, height: int, hfov_rad: float, cx: float | None = None,
                  cy: float | None = None) -> Intrinsics:
        """Square pixels and a horizontal angle of view ``hfov_rad``; the principal point defaults to
        the image centre ((W − 1)/2, (H − 1)/2)."""
        if not 0.0 < hfov_rad < np.pi:
            raise ConfigError(f"horizontal angle of view must be in (0°, 180°), got {np.degrees(hfov_rad):g}°",
                              key="hfov_deg")
        f = 0.5 * width / np.tan(0.5 * hfov_rad)
        return cls(int(width), int(height), f, f,
                   (width - 1) / 2.0 if cx is None else float(cx), (height - 1) / 2.0 if cy is None else float(cy))

    def direction(self, u_px: np.ndarray | float) -> np.ndarray:
        """Horizontal direction of image column ``u_px`` relative to the optical axis, rad, CCW
        (positive = left of the axis)."""
        return np.arctan2(self.cx - np.asarray(u_px, dtype=float), self.fx)


@dataclass(frozen=True)
class PanCamera:
    """A level camera on a vertical pan axis.

    Attributes:
        intrinsics: its image model.
        offset_m: robot-frame position of its optical centre (on the pan axis), shape (2,), m.
    """

    intrinsics: Intrinsics
    offset_m: tuple[float, float]

    def bearing(self, u_px: np.ndarray | float, pan_rad: float) -> np.ndarray:
        """Robot-frame bearing (rad, wrapped to [−π, π)) from :attr:`offset_m` to what column
        ``u_px`` shows, with the camera panned to ``pan_rad`` (its *measured* pan angle)."""
        return wrap_angle(pan_rad + self.intrinsics.direction(u_px))


def triangulate(origins: np.ndarray, bearings: np.ndarray, sigma_rad: float,
                min_angle_rad: float = np.radians(0.05)) -> tuple[np.ndarray, np.ndarray] | None:
    """Intersect two bearing rays in the plane, with the covariance the bearing noise gives it.

    Args:
        origins: the rays' start points, shape (2, 2), m.
        bearings: their directions, shape (2,), rad.
        sigma_rad: standard deviation of each bearing, rad (independent).
        min_angle_rad: rays closer to parallel than this do not give a point.
    Returns:
        the point, shape (2,), m, and its covariance, shape (2, 2), m² — or ``None`` when the rays are
        (nearly) parallel or meet behind either origin.

    Each ray ``i`` is the line ``nᵢ·(p − oᵢ) = 0`` with normal ``nᵢ = (−sin βᵢ, cos βᵢ)``. Turning it
    by ``dβᵢ`` moves that line by ``tᵢ·dβᵢ`` at the point, ``tᵢ`` the range from ``oᵢ``, so
    ``N dp = diag(t) dβ`` and the covariance is ``J·σ²·Jᵀ`` with ``J = N⁻¹·diag(t)``.
    """
    o = np.asarray(origins, dtype=float).reshape(2, 2)
    b = np.asarray(bearings, dtype=float).reshape(2)
    d = np.stack((np.cos(b), np.sin(b)), axis=-1)
    cross = d[0, 0] * d[1, 1] - d[0, 1] * d[1, 0]
    if abs(cross) < np.sin(min_angle_rad):
        return None
    # o0 + t0·d0 = o1 + t1·d1, solved by Cramer's rule.
    w = o[1] - o[0]
    t0 = (w[0] * d[1, 1] - w[1] * d[1, 0]) / cross
    t1 = (w[0] * d[0, 1] - w[1] * d[0, 0]) / cross
    if t0 <= 0.0 or t1 <= 0.0:
        return None
    point = o[0] + t0 * d[0]
    normals = np.stack((-d[:, 1], d[:, 0]), axis=-1)
    J = np.linalg.solve(normals, np.diag([t0, t1]))
    return point, sigma_rad**2 * (J @ J.T)
