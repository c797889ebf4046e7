"""The camera rig: cameras on pan mounts, the named gaze modes, cones of observation, and the rule
that turns "which cameras contain a point" into observations.

Worlds use it to decide what is seen and rewards to decide what *would* be seen: one implementation
for both. Angles are radians inside; the config's ``*_deg`` fields are converted on the way in.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from itertools import combinations

import numpy as np

from .errors import ConfigError
from .models import bearing, wrap_angle
from .registry import did_you_mean
from .types import Observation

__all__ = ["Camera", "Rig", "PAPER_MODES_DEG"]

#: The paper's six modes: gaze of the (left, middle, right) cameras in degrees (SPEC.md table).
PAPER_MODES_DEG: dict[str, tuple[float, float, float]] = {
    "a": (0.0, 0.0, 0.0),
    "b": (0.0, 0.0, -40.0),
    "c": (40.0, 0.0, 0.0),
    "d": (40.0, 40.0, 0.0),
    "e": (0.0, -40.0, -40.0),
    "f": (40.0, 0.0, -40.0),
}


@dataclass(frozen=True)
class Camera:
    """One camera on a pan mount.

    Attributes:
        name: a label (``left``, ``middle``, ``right`` on the paper's rig).
        fov_rad: horizontal angle of view α, rad.
        range_m: maximum range r_max at which a landmark is detected, m.
        offset_m: position of the pan axis in the robot frame, shape (2,), m (the paper: the origin).
    """

    name: str
    fov_rad: float
    range_m: float
    offset_m: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True, eq=False)
class Rig:
    """Cameras, named modes (one gaze angle per camera) and the sensor noise of what they measure.

    Attributes:
        cameras: the cameras, in a fixed order (gaze vectors index them).
        modes: mode name → gaze angle of each camera, rad, in the order of ``cameras``.
        stereo_cov: noise covariance of a stereo point, shape (2, 2), m² (``diag(σx², σy²)``).
        bearing_var: noise variance of a monocular bearing σβ², rad².
    """

    cameras: tuple[Camera, ...]
    modes: Mapping[str, tuple[float, ...]]
    stereo_cov: np.ndarray = field(default_factory=lambda: np.diag([0.01, 0.02]))
    bearing_var: float = 0.05

    def __post_init__(self) -> None:
        if not self.cameras:
            raise ConfigError("a rig needs at least one camera", key="rig")
        if not self.modes:
            raise ConfigError("a rig needs at least one mode", key="rig.gaze_deg")
        for name, gaze in self.modes.items():
            if len(gaze) != len(self.cameras):
                raise ConfigError(
                    f"mode {name!r} gives {len(gaze)} gaze angles for {len(self.cameras)} cameras",
                    key=f"rig.gaze_deg.{name}",
                )
        for c in self.cameras:
            if not (0 < c.fov_rad <= 2 * np.pi and c.range_m > 0):
                raise ConfigError(f"camera {c.name!r}: the angle of view must be in (0, 2π] rad and the range "
                                  f"> 0 m, got {c.fov_rad} rad and {c.range_m} m", key="rig")
        stereo_cov = np.array(self.stereo_cov, dtype=float).reshape(2, 2)
        if not np.allclose(stereo_cov, stereo_cov.T) or np.linalg.eigvalsh(stereo_cov)[0] <= 0:
            raise ConfigError(f"must be symmetric positive definite, got {stereo_cov.tolist()}", key="rig.stereo_var")
        if not self.bearing_var > 0:
            raise ConfigError(f"must be > 0, got {self.bearing_var}", key="rig.bearing_var")
        stereo_cov.setflags(write=False)  # derived constants below assume the rig never changes
        object.__setattr__(self, "stereo_cov", stereo_cov)
        object.__setattr__(self, "modes", MappingProxyType({m: tuple(float(a) for a in g) for m, g in self.modes.items()}))
        object.__setattr__(self, "_names", tuple(self.modes))
        object.__setattr__(self, "_gazes", np.array([self.modes[m] for m in self.modes], dtype=float))
        # Cones are tested as d·u_gaze ≥ ‖d‖·cos(α/2): the same as |wrap(atan2(d) − gaze)| ≤ α/2 for
        # α ≤ 360°, without an arctan2 and a modulo per point, camera and mode.
        object.__setattr__(self, "_offsets", np.array([c.offset_m for c in self.cameras], dtype=float))
        object.__setattr__(self, "_offset", bool(np.any(self._offsets)))
        object.__setattr__(self, "_cos_half", np.cos(np.array([c.fov_rad / 2.0 for c in self.cameras])))
        object.__setattr__(self, "_range", np.array([c.range_m for c in self.cameras]))
        object.__setattr__(self, "_cos_gaze", np.cos(self._gazes))
        object.__setattr__(self, "_sin_gaze", np.sin(self._gazes))

    def __reduce__(self):
        # Rebuilt from its fields (the read-only mode mapping and the derived arrays do not pickle):
        # process pools and Dask send rigs to their workers.
        return type(self), (self.cameras, dict(self.modes), self.stereo_cov, self.bearing_var)

    @classmethod
    def paper(cls, fov_deg: float = 50.0, range_m: float = 2.5) -> Rig:
        """The paper's rig: three cameras at the robot origin, α = 50°, r_max = 2.5 m, modes a–f."""
        cameras = tuple(Camera(n, np.deg2rad(fov_deg), range_m) for n in ("left", "middle", "right"))
        modes = {m: tuple(np.deg2rad(g)) for m, g in PAPER_MODES_DEG.items()}
        return cls(cameras, modes)

    # --- modes -----------------------------------------------------------------------------------
    @property
    def mode_names(self) -> tuple[str, ...]:
        """The mode names in their fixed order (ties between modes go to the earliest)."""
        return self._names

    @property
    def gazes(self) -> np.ndarray:
        """Gaze angles of every mode, shape (M, C), rad."""
        return self._gazes

    def gaze(self, mode: str) -> np.ndarray:
        """Gaze angles of one mode's cameras, shape (C,), rad."""
        return self._gazes[self.mode_index(mode)]

    def mode_index(self, mode: str) -> int:
        """Position of ``mode`` in :attr:`mode_names`; an unknown name is a :class:`ConfigError`."""
        try:
            return self._names.index(mode)
        except ValueError:
            raise ConfigError(
                f"unknown mode {mode!r}{did_you_mean(mode, self._names)}; the rig has {', '.join(self._names)}"
            ) from None

    # --- cones of observation --------------------------------------------------------------------
    def visible(self, points: np.ndarray, gaze: np.ndarray) -> np.ndarray:
        """Which cameras contain each point, for one gaze.

        Args:
            points: robot-frame points, shape (..., 2), m.
            gaze: pan angle of each camera, shape (C,), rad.
        Returns:
            boolean array (..., C).
        """
        gaze = np.asarray(gaze, dtype=float)
        return self._inside(np.asarray(points, dtype=float), np.cos(gaze), np.sin(gaze))

    def visible_per_mode(self, points: np.ndarray) -> np.ndarray:
        """Which cameras contain points in every mode.

        Args:
            points: robot-frame points, shape (..., M, 2) — one point per mode — or (..., 1, 2) to
                test the same point in every mode, m.
        Returns:
            boolean array (..., M, C).
        """
        return self._inside(np.asarray(points, dtype=float), self._cos_gaze, self._sin_gaze)

    def _inside(self, points: np.ndarray, cos_gaze: np.ndarray, sin_gaze: np.ndarray) -> np.ndarray:
        dx = points[..., 0, None] - self._offsets[:, 0] if self._offset else points[..., 0, None]  # (..., C)
        dy = points[..., 1, None] - self._offsets[:, 1] if self._offset else points[..., 1, None]
        r = np.sqrt(dx * dx + dy * dy)
        return (dx * cos_gaze + dy * sin_gaze >= r * self._cos_half) & (r <= self._range)

    # --- the observation rule --------------------------------------------------------------------
    @staticmethod
    def observation_plan(seen: np.ndarray) -> list[tuple[str, tuple[int, ...]]]:
        """The observations a point inside the cones ``seen`` (shape (C,), bool) yields.

        Two or more cameras: one stereo observation per camera pair (three cameras give three pairs).
        Exactly one: one bearing from that camera. None: nothing.
        """
        idx = tuple(int(i) for i in np.flatnonzero(seen))
        if len(idx) >= 2:
            return [("stereo", pair) for pair in combinations(idx, 2)]
        if len(idx) == 1:
            return [("bearing", idx)]
        return []

    @property
    def camera_offsets(self) -> np.ndarray:
        """Pan-axis positions of the cameras in the robot frame, shape (C, 2), m."""
        return self._offsets

    def observe(self, points: np.ndarray, gaze: np.ndarray, rng: np.random.Generator) -> list[Observation]:
        """Noisy observations of landmarks at true robot-frame ``points`` (N, 2) under ``gaze``.

        Noise is drawn from this rig's model (independent per stereo pair), in landmark order.
        """
        points = np.asarray(points, dtype=float)
        chol = np.linalg.cholesky(self.stereo_cov)
        sigma_b = float(np.sqrt(self.bearing_var))
        out: list[Observation] = []
        for j, seen in enumerate(self.visible(points, gaze)):
            for kind, cams in self.observation_plan(seen):
                if kind == "stereo":
                    value = points[j] + chol @ rng.standard_normal(2)
                    out.append(Observation(j, "stereo", value, self.stereo_cov, cams))
                else:
                    origin = self._offsets[cams[0]]
                    value = np.array([wrap_angle(bearing(points[j], origin) + sigma_b * rng.standard_normal())])
                    out.append(Observation(j, "bearing", value, np.array([[self.bearing_var]]), cams, origin))
        return out
