"""Scenarios: the start pose and, per landmark, its true position and the robot's prior about it.

A scenario file is TOML (docs/configuration.md, "Scenario files"), read by :mod:`gazefg.schema`::

    name = "prior-off"
    start = { x = 0.0, y = 0.0, heading_deg = 0.0 }
    [[landmark]]
    true = [2.0, 0.0]          # world frame, m
    prior_mean = [2.0, 0.2]    # world frame, m
    prior_var = 0.25           # isotropic, m²  — or prior_cov = [[sxx, sxy], [sxy, syy]]
    marker_id = 1              # optional: the id printed on its marker (default: its 1-based position)
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np

from .errors import ConfigError
from .files import read_toml
from .models import to_robot_frame
from .schema import Check, NonNegativeInt, read_section

__all__ = ["Scenario", "load_scenario", "scenario_from_dict", "COURSE_EXTENT_M", "MAX_NAME_LENGTH"]


@dataclass(frozen=True, eq=False)
class Scenario:
    """A landmark course.

    Attributes:
        name: identifier used in configs and outputs.
        start: robot start pose ``(x, y, θ)`` in the world frame, m and rad.
        landmarks: true positions, world frame, shape (N, 2), m.
        prior_means: prior means, world frame, shape (N, 2), m.
        prior_covs: prior covariances, world frame, shape (N, 2, 2), m².
        marker_ids: the id each landmark's marker carries, (N,).
    """

    name: str
    start: np.ndarray
    landmarks: np.ndarray
    prior_means: np.ndarray
    prior_covs: np.ndarray
    marker_ids: tuple[int, ...]

    @property
    def n_landmarks(self) -> int:
        return len(self.landmarks)

    def robot_frame_prior(self) -> tuple[np.ndarray, np.ndarray]:
        """The prior in the robot frame at the start: means (N, 2) and covariances (N, 2, 2).

        The rotated covariances are made exactly symmetric: R Σ Rᵀ rounds the two off-diagonal
        entries differently, which for a wide prior (σ of km) is more than the estimators' symmetry
        check tolerates."""
        c, s = np.cos(self.start[2]), np.sin(self.start[2])
        R_t = np.array([[c, s], [-s, c]])  # world → robot rotation
        covs = R_t @ self.prior_covs @ R_t.T
        return to_robot_frame(self.prior_means, self.start), 0.5 * (covs + covs.swapaxes(-1, -2))

    def to_dict(self) -> dict:
        """A TOML/JSON-ready dict that :func:`scenario_from_dict` reads back."""
        return {
            "name": self.name,
            "start": {"x": float(self.start[0]), "y": float(self.start[1]),
                      "heading_deg": float(np.rad2deg(self.start[2]))},
            "landmark": [
                {"true": t.tolist(), "prior_mean": m.tolist(), "prior_cov": c.tolist(), "marker_id": i}
                for t, m, c, i in zip(self.landmarks, self.prior_means, self.prior_covs, self.marker_ids)
            ],
        }


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; every problem is a :class:`ConfigError` naming file and key."""
    return scenario_from_dict(read_toml(path, "scenario file"), file=str(path))


#: How far from the world origin a position may be, m: a course, not a map (every coordinate,
#: and a prior's standard deviation, within ±10 km — squares of such numbers are still far from
#: overflowing in the reward's Gaussian algebra, and float64 keeps them to ~1e-12 m).
COURSE_EXTENT_M = 1e4
#: The longest scenario name: it is part of every output file's name (``NAME__POLICY__ESTIMATOR__RUN
#: .steps.parquet``, figures), which with the rest must stay within a file system's 255 bytes.
MAX_NAME_LENGTH = 64


def _name(value: str) -> str | None:
    if len(value) > MAX_NAME_LENGTH:
        return f"must be at most {MAX_NAME_LENGTH} characters (it names output files; this one has {len(value)})"
    if re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", value):
        return None
    return "must be a name of letters, digits, '-', '_' and '.' (it names output files)"


def _symmetric_positive_definite(rows: list[list[float]]) -> str | None:
    cov = np.array(rows)
    if np.allclose(cov, cov.T) and np.linalg.eigvalsh(cov)[0] > 0:
        return None
    return "must be symmetric positive definite"


#: a world-frame coordinate, m
_Coordinate = Annotated[float, Check(ge=-COURSE_EXTENT_M, le=COURSE_EXTENT_M, unit="m")]


@dataclass(frozen=True)
class _Start:
    """``start``: the robot's start pose in the world frame."""

    x: _Coordinate = 0.0
    y: _Coordinate = 0.0
    heading_deg: Annotated[float, Check(ge=-360, le=360, unit="degrees")] = 0.0


_Point = tuple[float, float]
_EXTENT = {"ge": -COURSE_EXTENT_M, "le": COURSE_EXTENT_M, "unit": "m"}  # of every coordinate of a position
#: a row of a prior covariance, m² (a standard deviation of at most COURSE_EXTENT_M)
_CovRow = Annotated[tuple[float, float], Check(ge=-COURSE_EXTENT_M**2, le=COURSE_EXTENT_M**2, unit="m²")]


@dataclass(frozen=True)
class _Landmark:
    """One ``[[landmark]]`` table (positions in the world frame, m)."""

    true: Annotated[_Point, Check(**_EXTENT, what="its true position [x, y], world frame, m")]
    prior_mean: Annotated[_Point, Check(**_EXTENT, what="the robot's prior mean [x, y], world frame, m")]
    prior_var: Annotated[float, Check(gt=0, le=COURSE_EXTENT_M**2, unit="m² (a variance)")] | None = None
    prior_cov: Annotated[tuple[_CovRow, _CovRow], Check(rule=_symmetric_positive_definite)] | None = None
    marker_id: NonNegativeInt | None = None


@dataclass(frozen=True)
class _ScenarioFile:
    """A scenario file's top level."""

    name: Annotated[str, Check(rule=_name, what="the scenario's name, used in configs and outputs")]
    landmark: Annotated[list[_Landmark], Check(rule=lambda v: None if v else "needs at least one [[landmark]] table",
                                               what="at least one [[landmark]] table")]
    start: _Start = _Start()


def scenario_from_dict(data: dict, file: str | None = None) -> Scenario:
    """Build a :class:`Scenario` from parsed TOML (see the module docstring for the format)."""
    top: _ScenarioFile = read_section(_ScenarioFile, data, file, "")
    start = np.array([top.start.x, top.start.y, np.deg2rad(top.start.heading_deg)])
    covs, ids = [], []
    for j, mark in enumerate(top.landmark):
        at = f"landmark[{j + 1}]"
        if (mark.prior_var is None) == (mark.prior_cov is None):
            raise ConfigError("give exactly one of prior_var and prior_cov", file=file, key=f"{at}.prior_var")
        covs.append(np.eye(2) * mark.prior_var if mark.prior_cov is None else np.array(mark.prior_cov, dtype=float))
        ids.append(j + 1 if mark.marker_id is None else mark.marker_id)
    if len(set(ids)) != len(ids):
        raise ConfigError(f"marker ids must be unique, got {ids}", file=file, key="landmark.marker_id")
    return Scenario(top.name, start, np.array([m.true for m in top.landmark], dtype=float),
                    np.array([m.prior_mean for m in top.landmark], dtype=float), np.array(covs), tuple(ids))
