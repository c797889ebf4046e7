"""Small value types that flow between the parts: controls and observations.

Frames and units follow docs/model.md: robot frame x forward, y left, angles counter-clockwise, SI units,
radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np

from ._fastpath import all_finite, positive_definite
from .errors import EstimatorError

__all__ = ["Control", "Observation", "ObservationKind"]

ObservationKind = Literal["stereo", "bearing"]


class Control(NamedTuple):
    """A unicycle control held for one step: forward speed `v` (m/s) and turn rate `omega` (rad/s)."""

    v: float
    omega: float


@dataclass(frozen=True, eq=False)
class Observation:
    """One measurement of one landmark, in the robot frame at the time it was taken.

    Attributes:
        landmark: index of the landmark in the scenario's sequence (0-based).
        kind: ``"stereo"`` (a point, ``value`` shape (2,), m) or ``"bearing"`` (``value`` shape (1,),
            rad, the direction from ``origin`` to the landmark).
        value: the measured value, shape (2,) or (1,).
        noise: measurement noise covariance, shape (2, 2) (m²) or (1, 1) (rad²).
        cameras: indices of the cameras that produced it (two for stereo, one for a bearing).
        origin: robot-frame position of the sensor a bearing is measured from, shape (2,), m.
    """

    landmark: int
    kind: ObservationKind
    value: np.ndarray
    noise: np.ndarray
    cameras: tuple[int, ...]
    origin: np.ndarray = field(default_factory=lambda: np.zeros(2))

    def __post_init__(self) -> None:
        # The world makes a few of these every step: checked on floats (numpy's isfinite and
        # eigvalsh cost more in call overhead than the checks).
        dim = {"stereo": 2, "bearing": 1}.get(self.kind)
        if dim is None:
            raise EstimatorError(f"observation of landmark {self.landmark}: unknown kind {self.kind!r}")
        value = np.asarray(self.value, dtype=float).reshape(-1)
        noise = np.asarray(self.noise, dtype=float)
        noise = noise.reshape(dim, dim) if noise.size == dim * dim else None
        origin = np.asarray(self.origin, dtype=float).reshape(-1)
        if value.shape != (dim,) or noise is None or origin.shape != (2,):
            raise EstimatorError(
                f"{self.kind} observation of landmark {self.landmark}: value must have shape ({dim},), "
                f"noise ({dim}, {dim}) and origin (2,); got {np.shape(self.value)}, "
                f"{np.shape(self.noise)}, {np.shape(self.origin)}"
            )
        n = noise.tolist()
        if not all_finite([*value.tolist(), *n[0], *n[-1], *origin.tolist()]):
            raise EstimatorError(
                f"{self.kind} observation of landmark {self.landmark} from cameras {self.cameras} "
                f"holds a non-finite number: value={value.tolist()}, noise={n}"
            )
        if not positive_definite(n):
            raise EstimatorError(
                f"{self.kind} observation of landmark {self.landmark}: noise covariance must be "
                f"positive definite, got {n}"
            )
        object.__setattr__(self, "value", value)
        object.__setattr__(self, "noise", noise)
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "cameras", tuple(int(c) for c in self.cameras))
