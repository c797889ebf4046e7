"""The world interface (kinematic simulator, pybullet world, the robot) and what it reports as truth."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Protocol, runtime_checkable

import numpy as np

from ._fastpath import visits_along
from .schema import Check
from .types import Control, Observation

__all__ = ["World", "Truth", "VisitTracker", "VisitRadius", "segment_distance"]

#: A simulated world's ``visit_radius``: how close the true robot must come to a landmark to visit
#: it, m (> 0: a radius of 0 is never met, and the run would report every landmark unvisited).
VisitRadius = Annotated[float, Check(gt=0, le=100, unit="m")]


def segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from each point to the segment from ``a`` to ``b`` (its closest point), m.

    ``points``, ``a`` and ``b`` are (..., 2) and broadcast against each other: many points against one
    segment, or one point against the segments of a polyline (``a = path[:-1]``, ``b = path[1:]``).
    A segment of zero length is its one point.
    """
    points, a = np.asarray(points, dtype=float), np.asarray(a, dtype=float)
    ab = np.asarray(b, dtype=float) - a
    length2 = np.einsum("...i,...i->...", ab, ab)
    along = np.einsum("...i,...i->...", points - a, ab)  # 0 where the segment has no length
    s = np.minimum(np.maximum(along / np.where(length2 > 0.0, length2, 1.0), 0.0), 1.0)  # clip to [0, 1]
    gap = points - (a + s[..., None] * ab)
    return np.hypot(gap[..., 0], gap[..., 1])


@dataclass(frozen=True, eq=False)
class Truth:
    """Ground truth of a simulated world.

    Attributes:
        pose: true robot pose ``(x, y, θ)`` in the world frame, m and rad.
        landmarks: true landmark positions in the world frame, shape (N, 2), m.
        visited: whether the true robot has come within the visit radius of each landmark, (N,).
    """

    pose: np.ndarray
    landmarks: np.ndarray
    visited: np.ndarray


@runtime_checkable
class World(Protocol):
    """Where the robot lives: it is observed through the cameras and moved by controls."""

    def reset(self, seed: int) -> None:
        """Start an episode; all randomness of the world comes from ``seed``."""

    def observe(self, gaze: np.ndarray) -> list[Observation]:
        """What the cameras, panned to ``gaze`` (C,) rad, see now (robot frame)."""

    def apply(self, control: Control, gaze: np.ndarray) -> Control:
        """Drive one step with ``control``, point the cameras to ``gaze``, and return the odometry
        (the control the estimator should predict with)."""

    def truth(self) -> Truth | None:
        """Ground truth, or ``None`` where there is none (a real robot)."""

    def step_info(self) -> dict[str, float | int | str]:
        """Extra per-step diagnostics for the recorder (detector statistics, faults); may be empty."""

    def close(self) -> None:
        """Release what the world holds (simulator connections, devices)."""


class VisitTracker:
    """Marks a landmark visited once the true robot comes within ``radius_m`` of it.

    The robot moves continuously between the poses it is sampled at (straight segments under the
    motion model), so the distance is taken to the segment since the last recorded position — a
    pass between two samples counts.
    """

    def __init__(self, landmarks_world: np.ndarray, radius_m: float):
        self._landmarks = np.asarray(landmarks_world, dtype=float)
        self._points = self._landmarks.tolist()
        self._radius = float(radius_m)
        self._last: np.ndarray | None = None
        self.visited = np.zeros(len(self._landmarks), dtype=bool)

    def update(self, pose: np.ndarray) -> None:
        """Record the true robot position ``pose[:2]`` (world frame, m)."""
        b = np.asarray(pose[:2], dtype=float)
        a = b if self._last is None else self._last
        visits_along(self._points, self.visited, a.tolist(), b.tolist(), self._radius)  # segment_distance ≤ r
        self._last = b

    def jump(self, pose: np.ndarray) -> None:
        """Continue from ``pose[:2]`` without counting the way there (the robot was put, not driven)."""
        self._last = np.asarray(pose[:2], dtype=float)
