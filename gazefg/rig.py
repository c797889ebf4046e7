"""The camera rig: cameras on pan mounts, the named gaze modes, cones of observation, and the rule
that turns "which cameras contain a point" into observations.

Worlds use it to decide what is seen and rewards to decide what *would* be seen: one implementation
for both. Angles are radians inside; the config's ``*_deg`` fields are converted on the way in.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from itertools import combinations
from types import MappingProxyType
from typing import Annotated

import numpy as np

from ._fastpath import all_finite, shallow_copy
from .errors import ConfigError
from .models import MIN_VARIANCE, bearing, wrap_angle
from .registry import did_you_mean
from .schema import Check, Probability, checked
from .types import Observation

__all__ = ["Camera", "ContinuousGaze", "DetectionModel", "Look", "Rig", "PAPER_MODES_DEG", "PAN_LIMIT_DEG",
           "MAX_FOV_DEG", "MAX_PAN_DEG", "RangeM", "DetectDistanceM", "BearingVariance"]

#: The paper's six modes: gaze of the (left, middle, right) cameras in degrees (docs/model.md).
PAPER_MODES_DEG: dict[str, tuple[float, float, float]] = {
    "a": (0.0, 0.0, 0.0),
    "b": (0.0, 0.0, -40.0),
    "c": (40.0, 0.0, 0.0),
    "d": (40.0, 40.0, 0.0),
    "e": (0.0, -40.0, -40.0),
    "f": (40.0, 0.0, -40.0),
}


#: The robot's pan mounts turn ±100° (the bullet robot's joints ±1.75 rad).
PAN_LIMIT_DEG = 100.0

# The bounds of the rig's values, declared once: the parts below check them (``@checked``), and
# ``[rig]`` (``gazefg.config.RigConfig``) takes the same types — in degrees where it is written in
# degrees, from the same constants.
#: the widest angle of view of a camera (a full turn), degrees
MAX_FOV_DEG = 360.0
#: the farthest a pan limit may be from straight ahead (half a turn), degrees
MAX_PAN_DEG = 180.0
#: a camera's angle of view α, rad
FovRad = Annotated[float, Check(gt=0, le=math.radians(MAX_FOV_DEG), unit="rad")]
#: a camera's detection range, m
RangeM = Annotated[float, Check(gt=0, le=1000, unit="m")]
#: a distance of the detection model, m
DetectDistanceM = Annotated[float, Check(ge=0, le=1000, unit="m")]
#: one camera's bearing noise variance, rad²
BearingVariance = Annotated[float, Check(ge=MIN_VARIANCE, le=10, unit="rad²")]


def _pan_limits_rad(v) -> str | None:
    limit = math.radians(MAX_PAN_DEG)
    return None if -limit <= v[0] < v[1] <= limit else f"must be [lowest, highest] within [-{MAX_PAN_DEG:g}°, " \
        f"{MAX_PAN_DEG:g}°] (in rad)"


@checked
@dataclass(frozen=True)
class ContinuousGaze:
    """Gaze beyond named modes: any pan angle within the limits, on a lattice of the resolution.

    Attributes:
        limits_rad: (lowest, highest) pan angle of every camera, rad, within ±:data:`MAX_PAN_DEG`.
        resolution_rad: the pans' step, rad (at most the pan range): a gaze the rig accepts is a
            multiple of it, and a policy's search over the angles stops there.
    """

    limits_rad: Annotated[tuple[float, float], Check(rule=_pan_limits_rad)] = (
        -np.radians(PAN_LIMIT_DEG), np.radians(PAN_LIMIT_DEG))
    resolution_rad: Annotated[float, Check(gt=0, unit="rad")] = np.radians(1.0)

    def __post_init__(self) -> None:
        low, high = (float(v) for v in self.limits_rad)
        if self.resolution_rad > high - low:  # a rule across the two (the config's keys name it)
            raise ConfigError(f"must be at most the pan range {np.degrees(high - low):g}°, got "
                              f"{np.degrees(self.resolution_rad):g}°", key="rig.gaze_resolution_deg")
        object.__setattr__(self, "limits_rad", (low, high))
        object.__setattr__(self, "resolution_rad", float(self.resolution_rad))

    def snap(self, gaze: np.ndarray) -> np.ndarray:
        """``gaze`` (..., C) rad on the lattice and within the limits (nearest lattice point inside)."""
        low, high = self.limits_rad
        step = self.resolution_rad
        lattice = np.round(np.asarray(gaze, dtype=float) / step) * step
        return np.clip(lattice, np.ceil(low / step - 1e-9) * step, np.floor(high / step + 1e-9) * step)

    def grid(self, step_rad: float) -> np.ndarray:
        """Pan angles from the lowest to the highest limit every ``step_rad`` (snapped), (A,), rad."""
        low, high = self.limits_rad
        n = int(np.floor((high - low) / step_rad + 1e-9)) + 1
        centre = (low + high) / 2.0 - (n - 1) * step_rad / 2.0  # the grid centred in the limits
        return np.unique(self.snap(centre + step_rad * np.arange(n)))


@checked
@dataclass(frozen=True)
class Camera:
    """One camera on a pan mount.

    Attributes:
        name: a label (``left``, ``middle``, ``right`` on the paper's rig).
        fov_rad: horizontal angle of view α, rad, in (0, 2π].
        range_m: maximum range r_max at which a landmark is detected, m.
        offset_m: position of the pan axis in the robot frame, shape (2,), m (the paper: the origin).
    """

    name: str
    fov_rad: FovRad
    range_m: RangeM
    offset_m: tuple[float, float] = (0.0, 0.0)


@checked
@dataclass(frozen=True)
class DetectionModel:
    """The chance p_d that a camera detects a landmark inside its cone, as a function of range.

    ``p_d(r) = p`` from ``near_m`` up to ``falloff_from_m``, then falling linearly to ``p_at_range``
    at the camera's range r_max; 0 closer than ``near_m`` (a marker that overfills the image) and
    outside the cone. The default, p_d = 1 everywhere in the cone, is the paper's sensor: whatever is
    inside a cone is seen.

    Attributes:
        p: p_d near the camera, in [0, 1].
        p_at_range: p_d at r_max, in [0, 1]; ``None``: ``p`` (no fall-off).
        falloff_from_m: range from which p_d falls towards ``p_at_range``, m.
        near_m: nothing closer than this is detected, m.
    """

    p: Probability = 1.0
    p_at_range: Probability | None = None
    falloff_from_m: DetectDistanceM = 0.0
    near_m: DetectDistanceM = 0.0

    @property
    def perfect(self) -> bool:
        """True when p_d = 1 throughout every cone (the paper's sensor)."""
        return self.p == 1.0 and (self.p_at_range is None or self.p_at_range == 1.0) and self.near_m == 0.0

    def probability(self, range_m: np.ndarray, max_range_m: np.ndarray | float) -> np.ndarray:
        """p_d at ``range_m`` (any shape, m) for cameras of range ``max_range_m`` (broadcasting), in
        [0, 1]; it does not test the cone (the caller multiplies by "inside")."""
        r = np.asarray(range_m, dtype=float)
        far = self.p if self.p_at_range is None else self.p_at_range
        if far == self.p:
            out = np.full(np.shape(r), self.p)
        else:
            span = np.maximum(np.asarray(max_range_m, dtype=float) - self.falloff_from_m, 1e-12)
            out = self.p + (far - self.p) * np.clip((r - self.falloff_from_m) / span, 0.0, 1.0)
        return np.where(r < self.near_m, 0.0, out) if self.near_m > 0.0 else out


@checked
@dataclass(frozen=True, eq=False)
class Rig:
    """Cameras, named modes (one gaze angle per camera) and the sensor noise of what they measure.

    Attributes:
        cameras: the cameras, in a fixed order (gaze vectors index them).
        modes: mode name → gaze angle of each camera, rad, in the order of ``cameras``.
        stereo_cov: noise covariance of a stereo point, shape (2, 2), m² (``diag(σx², σy²)``).
        bearing_var: noise variance of a monocular bearing σβ², rad².
        detection: the chance that a camera detects a landmark inside its cone (the paper: 1).
        continuous: ``None`` (the paper: a gaze is one of the modes) or the :class:`ContinuousGaze`
            the rig accepts beside its modes.
        shared_draws: the reward scores every mode of this rig on the same Monte-Carlo draws (common
            random numbers): a rig of candidate gazes (:meth:`candidates`) compares them so. The paper's
            rig draws independently per mode.
    """

    cameras: tuple[Camera, ...]
    modes: Mapping[str, tuple[float, ...]]
    stereo_cov: np.ndarray = field(default_factory=lambda: np.diag([0.01, 0.02]))
    bearing_var: BearingVariance = 0.05
    detection: DetectionModel = field(default_factory=DetectionModel)
    continuous: ContinuousGaze | None = None
    shared_draws: bool = False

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
        stereo_cov = np.array(self.stereo_cov, dtype=float).reshape(2, 2)
        if not np.allclose(stereo_cov, stereo_cov.T) or np.linalg.eigvalsh(stereo_cov)[0] <= 0:
            raise ConfigError(f"must be symmetric positive definite, got {stereo_cov.tolist()}", key="rig.stereo_var")
        if self.continuous is not None:
            low, high = self.continuous.limits_rad
            for name, gaze in self.modes.items():
                if min(gaze) < low - 1e-9 or max(gaze) > high + 1e-9:
                    raise ConfigError(f"mode {name!r} turns beyond the pan limits [{np.degrees(low):g}°, "
                                      f"{np.degrees(high):g}°]", key=f"rig.gaze_deg.{name}")
        stereo_cov.setflags(write=False)  # derived constants below assume the rig never changes
        object.__setattr__(self, "stereo_cov", stereo_cov)
        modes = {m: tuple(float(a) for a in g) for m, g in self.modes.items()}
        object.__setattr__(self, "modes", MappingProxyType(modes))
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
        object.__setattr__(self, "_stereo_chol", np.linalg.cholesky(stereo_cov))
        object.__setattr__(self, "_bearing_std", float(np.sqrt(self.bearing_var)))
        object.__setattr__(self, "_bearing_noise", np.array([[self.bearing_var]]))
        self._bearing_noise.setflags(write=False)  # shared by every bearing observation
        # "which cameras contain it" as an integer code Σ 2^c, and the observation plan of every code
        object.__setattr__(self, "_powers", 2 ** np.arange(len(self.cameras)))
        object.__setattr__(self, "_plans", tuple(
            self.observation_plan(np.array([code >> c & 1 for c in range(len(self.cameras))], dtype=bool))
            for code in range(2 ** len(self.cameras))))

    @property
    def cone_ranges(self) -> np.ndarray:
        """Range r_max of every camera, shape (C,), m."""
        return self._range

    def __reduce__(self):
        # Rebuilt from its fields (the read-only mode mapping and the derived arrays do not pickle):
        # process pools and Dask send rigs to their workers.
        return type(self), (self.cameras, dict(self.modes), self.stereo_cov, self.bearing_var, self.detection,
                            self.continuous, self.shared_draws)

    @classmethod
    def paper(cls, fov_deg: float = 50.0, range_m: float = 2.5, continuous: ContinuousGaze | None = None) -> Rig:
        """The paper's rig: three cameras at the robot origin, α = 50°, r_max = 2.5 m, modes a–f
        (and, given ``continuous``, any gaze within its pan limits)."""
        cameras = tuple(Camera(n, np.deg2rad(fov_deg), range_m) for n in ("left", "middle", "right"))
        modes = {m: tuple(np.deg2rad(g)) for m, g in PAPER_MODES_DEG.items()}
        return cls(cameras, modes, continuous=continuous)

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

    # --- any gaze ---------------------------------------------------------------------------------
    def check_gaze(self, gaze: np.ndarray) -> np.ndarray:
        """``gaze`` as (C,) rad if the rig can take it — one of its modes' gazes, or with
        :attr:`continuous` any gaze within the pan limits (put on the lattice) — else a
        :class:`ConfigError` naming key ``gaze``."""
        g = np.array(gaze, dtype=float).reshape(-1)
        if g.shape != (len(self.cameras),) or not np.all(np.isfinite(g)):
            raise ConfigError(f"needs {len(self.cameras)} finite pan angles (rad), got {np.asarray(gaze).tolist()}",
                              key="gaze")
        if self.continuous is None:
            if self.mode_of(g) is None:
                raise ConfigError(f"gaze {np.degrees(g).round(2).tolist()}° is none of the modes "
                                  f"({', '.join(self._names)}); [rig] gaze = \"continuous\" takes any", key="gaze")
            return g
        low, high = self.continuous.limits_rad
        if np.any(g < low - 1e-9) or np.any(g > high + 1e-9):
            raise ConfigError(f"gaze {np.degrees(g).round(2).tolist()}° is beyond the pan limits "
                              f"[{np.degrees(low):g}°, {np.degrees(high):g}°]", key="gaze")
        return self.continuous.snap(g)

    def mode_of(self, gaze: np.ndarray) -> str | None:
        """The name of the mode whose gaze ``gaze`` (C,) rad is (to 10⁻⁹ rad), or ``None``."""
        same = np.flatnonzero(np.all(np.abs(self._gazes - np.asarray(gaze, dtype=float)) <= 1e-9, axis=1))
        return self._names[int(same[0])] if len(same) else None

    def candidates(self, gazes: np.ndarray) -> Rig:
        """This rig with the candidate gazes (G, C) rad as its modes (named ``g0``, ``g1``, …) and
        :attr:`shared_draws`: what a policy hands a belief's ``information_gains`` to score them."""
        gazes = np.array(gazes, dtype=float).reshape(-1, len(self.cameras))
        if not np.all(np.isfinite(gazes)):
            raise ConfigError("candidate gazes must be finite", key="gaze")
        # The cameras and the noise are this rig's, checked already: only the gaze-dependent
        # attributes are new (a policy makes one such rig per search round).
        twin = shallow_copy(self)
        names = tuple(f"g{i}" for i in range(len(gazes)))
        twin.__dict__.update(modes=MappingProxyType(dict(zip(names, map(tuple, gazes.tolist())))), shared_draws=True,
                             _names=names, _gazes=gazes, _cos_gaze=np.cos(gazes), _sin_gaze=np.sin(gazes))
        return twin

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

    def detection_probability(self, points: np.ndarray, gaze: np.ndarray) -> np.ndarray:
        """The chance that each camera detects each point under ``gaze``: p_d(range) inside the
        camera's cone, 0 outside.

        Args:
            points: robot-frame points, shape (..., 2), m.
            gaze: pan angle of each camera, shape (C,), rad.
        Returns:
            shape (..., C), in [0, 1].
        """
        points = np.asarray(points, dtype=float)
        rows = points.reshape(1, 2) if points.ndim == 1 else points  # (..., P, 2)
        p = self.detection_probabilities(rows, np.asarray(gaze, dtype=float).reshape(1, -1))[..., 0, :, :]
        return p.reshape(points.shape[:-1] + (len(self.cameras),))

    def detection_probabilities(self, points: np.ndarray, gazes: np.ndarray) -> np.ndarray:
        """:meth:`detection_probability` of points under several gazes at once.

        Args:
            points: robot-frame points, shape (..., P, 2), m.
            gazes: pan angles, shape (G, C), rad.
        Returns:
            shape (..., G, P, C), in [0, 1] (laid out with the points innermost: the same cone test
            as :meth:`visible`, on rows of P points rather than triples of cameras).
        """
        points = np.asarray(points, dtype=float)
        gazes = np.asarray(gazes, dtype=float)
        dx, dy = points[..., None, None, :, 0], points[..., None, None, :, 1]  # (..., 1, 1, P)
        if self._offset:
            dx, dy = dx - self._offsets[:, 0, None], dy - self._offsets[:, 1, None]  # (..., 1, C, P)
        r = np.sqrt(dx * dx + dy * dy)
        along = dx * np.cos(gazes)[..., None]
        along += dy * np.sin(gazes)[..., None]  # (..., G, C, P)
        inside = (along >= r * self._cos_half[:, None]) & (r <= self._range[:, None])
        if self.detection.perfect:
            p = inside.astype(float)
        else:
            p = inside * self.detection.probability(np.hypot(dx, dy), self._range[:, None])
        return p.swapaxes(-1, -2)

    def observe(self, points: np.ndarray, gaze: np.ndarray, rng: np.random.Generator,
                missing: tuple[np.random.Generator, DetectionModel] | None = None) -> list[Observation]:
        """Noisy observations of landmarks at true robot-frame ``points`` (N, 2) under ``gaze``.

        Noise is drawn from this rig's model (independent per stereo pair), in landmark order. With
        ``missing = (generator, model)`` each camera whose cone contains a landmark detects it only
        with the chance ``model`` gives at its range, drawn from ``generator`` (one uniform number per
        landmark and camera, whatever is in view); the observation rule then applies to the
        cameras that detected it. Without it every landmark in a cone is detected (the paper).
        """
        points = np.asarray(points, dtype=float)
        chol, sigma_b = self._stereo_chol, self._bearing_std
        visible = self.visible(points, gaze)
        if missing is not None:
            generator, model = missing
            d = points[:, None, :] - self._offsets
            p = model.probability(np.hypot(d[..., 0], d[..., 1]), self._range)
            visible = visible & (generator.random(visible.shape) < p)
        out: list[Observation] = []
        for j, code in enumerate((visible @ self._powers).tolist()):
            for kind, cams in self._plans[code]:
                if kind == "stereo":
                    value = points[j] + chol @ rng.standard_normal(2)
                    out.append(Observation(j, "stereo", value, self.stereo_cov, cams))
                else:
                    origin = self._offsets[cams[0]]
                    value = np.array([wrap_angle(bearing(points[j], origin) + sigma_b * rng.standard_normal())])
                    out.append(Observation(j, "bearing", value, self._bearing_noise, cams, origin))
        return out


@dataclass(frozen=True, eq=False)
class Look:
    """Where the cameras were pointed when a step's images were taken: what a belief needs to fold
    in that a landmark was *not* detected.

    Attributes:
        rig: the cameras (cones) and their detection model.
        gaze: pan angle of each camera, shape (C,), rad.
        mode: the mode's name, or ``None`` for a gaze that is no named mode.
    """

    rig: Rig
    gaze: np.ndarray
    mode: str | None = None

    def __post_init__(self) -> None:
        gaze = np.array(self.gaze, dtype=float).reshape(-1)
        if gaze.shape != (len(self.rig.cameras),) or not all_finite(gaze.tolist()):  # every step: on floats
            raise ConfigError(f"a look needs one finite gaze angle per camera ({len(self.rig.cameras)}), "
                              f"got {np.asarray(self.gaze).tolist()}")
        gaze.setflags(write=False)
        object.__setattr__(self, "gaze", gaze)

    def detection_probability(self, points: np.ndarray) -> np.ndarray:
        """p_d of each camera for each point, shape (..., C): :meth:`Rig.detection_probability`."""
        return self.rig.detection_probability(points, self.gaze)

    def miss_probability(self, points: np.ndarray) -> np.ndarray:
        """The chance that no camera detects each point, ``∏_c (1 − p_c)``, shape (...,)."""
        return np.prod(1.0 - self.detection_probability(points), axis=-1)
