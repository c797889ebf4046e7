"""Study configuration: TOML in, typed and validated objects out.

Every section is a frozen dataclass whose defaults are the paper's values (docs/model.md), read by
the schema layer (:mod:`gazefg.schema`): a wrong key, a wrong type or a bad value raises
:class:`~gazefg.errors.ConfigError` naming the file, the dotted key and what is allowed. Part
parameters (``[estimators.NAME]``, ``[policies.NAME]``, ``[worlds.NAME]``) are the constructor
keywords of the part, typed and bounded by its signature, and checked by building it once — every
part the study uses and every part that has a table, used or not. The parts of a run are built by
:mod:`gazefg.parts`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import numpy as np

from .errors import ConfigError
from .files import not_a_file, read_toml
from .models import MAX_VARIANCE, MIN_VARIANCE
from .navigation import NavigationConfig
from .parts import Choice, PartSettings, make_belief, make_navigator, make_policy, make_world
from .registry import Registry, did_you_mean
from .rig import (
    MAX_FOV_DEG,
    MAX_PAN_DEG,
    PAN_LIMIT_DEG,
    PAPER_MODES_DEG,
    BearingVariance,
    Camera,
    ContinuousGaze,
    DetectDistanceM,
    DetectionModel,
    RangeM,
    Rig,
)
from .scenario import Scenario, load_scenario
from .schema import (
    Check,
    NonNegativeInt,
    Probability,
    check_keys,
    check_value,
    part_params,
    read_section,
)

__all__ = [
    "RigConfig", "MotionConfig", "NavigationConfig", "StudySection", "StudyConfig", "load_config",
    "config_from_dict", "single_run", "Variances", "StepLength", "GazeDeg", "RangeM", "DetectDistanceM",
    "BearingVariance", "MIN_VARIANCE", "MAX_VARIANCE", "MIN_DT_S", "MAX_DT_S", "MAX_STEPS", "StepCount", "MAX_RUNS",
]


def _names(v) -> str | None:
    if not v:
        return "must not be empty"
    twice = [n for i, n in enumerate(v) if n in v[:i]]
    return f"must name each part once ({twice[0]!r} is repeated)" if twice else None


def _offsets(v) -> str | None:
    if not v:
        return "needs one [x, y] entry per camera"
    return None if all(len(o) == 2 for o in v) else "each camera offset must be [x, y] in m"


#: ``[rig] gaze``: the paper's named modes only, or any pan angle within ``pan_limits_deg``
GAZE_KINDS = ("modes", "continuous")


def _gaze_kind(v) -> str | None:
    return None if v in GAZE_KINDS else f"must be one of {', '.join(GAZE_KINDS)}{did_you_mean(v, GAZE_KINDS)}"


def _pan_limits(v) -> str | None:
    ok = -MAX_PAN_DEG <= v[0] < v[1] <= MAX_PAN_DEG
    return None if ok else f"must be [lowest, highest] degrees within [-{MAX_PAN_DEG:g}, {MAX_PAN_DEG:g}]"


#: two noise variances, e.g. [σx², σy²] or [σv², σω²]
Variances = Annotated[list[float], Check(length=2, ge=MIN_VARIANCE, le=MAX_VARIANCE)]
#: the shortest and the longest step, s: one observation and one decision per step (the paper's is 1 s)
MIN_DT_S, MAX_DT_S = 1e-3, 60.0
#: A step length, s, in [MIN_DT_S, MAX_DT_S].
StepLength = Annotated[float, Check(ge=MIN_DT_S, le=MAX_DT_S, unit="s")]
#: The most steps of one run. A run holds its step records in memory (~1 kB each, more with many
#: landmarks) and writes them as one table, so this bounds a worker's memory to ~100 MB.
MAX_STEPS = 100_000
#: the steps of one run (the study's, the robot's, an environment's episode)
StepCount = Annotated[int, Check(ge=1, le=MAX_STEPS)]
#: The most runs per scenario, policy and estimator: the study plans (and its tables hold) every run.
MAX_RUNS = 10_000
#: a gaze angle, degrees: within one turn
GazeDeg = Annotated[list[float], Check(ge=-180, le=180, unit="degrees")]
_Names = Annotated[list[str], Check(rule=_names)]


@dataclass(frozen=True)
class RigConfig:
    """``[rig]``: the cameras and the noise of what they measure (the paper's rig by default)."""

    fov_deg: Annotated[float, Check(gt=0, le=MAX_FOV_DEG, unit="degrees")] = 50.0
    range_m: RangeM = 2.5
    gaze_deg: dict[str, GazeDeg] = field(default_factory=lambda: {m: list(g) for m, g in PAPER_MODES_DEG.items()})
    offsets_m: Annotated[list[Annotated[list[float], Check(ge=-10, le=10, unit="m")]], Check(rule=_offsets)] = field(
        default_factory=lambda: [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    stereo_var: Variances = field(default_factory=lambda: [0.01, 0.02])
    bearing_var: BearingVariance = 0.05
    p_detect: Probability = 1.0
    p_detect_at_range: Probability | None = None
    p_detect_falloff_m: DetectDistanceM = 0.0
    p_detect_near_m: DetectDistanceM = 0.0
    gaze: Annotated[str, Check(rule=_gaze_kind)] = "modes"
    pan_limits_deg: Annotated[list[float], Check(length=2, rule=_pan_limits)] = field(
        default_factory=lambda: [-PAN_LIMIT_DEG, PAN_LIMIT_DEG])
    gaze_resolution_deg: Annotated[float, Check(gt=0, le=2 * MAX_PAN_DEG, unit="degrees")] = 1.0

    def build(self) -> Rig:
        """The :class:`~gazefg.rig.Rig` this section describes."""
        count = len(self.offsets_m)
        names = ("left", "middle", "right") if count == 3 else tuple(f"cam{i}" for i in range(count))
        cameras = tuple(
            Camera(n, float(np.deg2rad(self.fov_deg)), self.range_m, (float(o[0]), float(o[1])))
            for n, o in zip(names, self.offsets_m)
        )
        modes = {m: tuple(float(a) for a in np.deg2rad(g)) for m, g in self.gaze_deg.items()}
        detection = DetectionModel(self.p_detect, self.p_detect_at_range, self.p_detect_falloff_m, self.p_detect_near_m)
        continuous = None
        if self.gaze == "continuous":
            continuous = ContinuousGaze(tuple(float(v) for v in np.deg2rad(self.pan_limits_deg)),
                                        float(np.deg2rad(self.gaze_resolution_deg)))
        return Rig(cameras, modes, np.diag(self.stereo_var), self.bearing_var, detection, continuous)


@dataclass(frozen=True)
class MotionConfig:
    """``[motion]``: control noise Q = diag(σv², σω²) of the executed control, (m/s)² and (rad/s)²;
    ``odometry_var``, if set, the process noise the estimators predict with instead of Q (for a world
    whose odometry measures the executed motion, as the bullet world's wheel encoders do, the
    odometry's own error; unset: Q, right where the odometry is the command, as in the paper)."""

    control_var: Variances = field(default_factory=lambda: [0.01, 0.01])
    odometry_var: Variances | None = None

    @property
    def control_cov(self) -> np.ndarray:
        return np.diag(self.control_var)

    @property
    def odometry_cov(self) -> np.ndarray:
        """The estimators' process noise, (2, 2): ``odometry_var``, or Q where it is not set."""
        return self.control_cov if self.odometry_var is None else np.diag(self.odometry_var)


@dataclass(frozen=True)
class StudySection:
    """``[study]``: the grid of scenarios × policies × estimators × runs, and the episode length."""

    scenarios: Annotated[list[str], Check(rule=lambda v: None if v else "must not be empty",
                                          what="the scenario files, relative to the config")]
    name: str = "study"
    seed: NonNegativeInt = 2015
    runs: Annotated[int, Check(ge=1, le=MAX_RUNS)] = 10
    steps: StepCount = 150
    dt: StepLength = 1.0
    policies: _Names = field(default_factory=lambda: ["active", "fixed"])
    estimators: _Names = field(default_factory=lambda: ["ekf"])
    world: str = "kinematic"
    initial_mode: str = "a"


#: where the config sets what the caller passes a part (the registries' ``context`` names; see
#: ``StudyConfig.make_belief``, ``make_policy`` and ``make_world``)
CONTEXT_SOURCES = {
    "control_cov": "[motion] control_var (an estimator: odometry_var where set)",
    "dt": "[study] dt",
    "rig": "[rig]",
    "scenario": "[study] scenarios",
    "prior_means": "the scenario files' prior_mean",
    "prior_covs": "the scenario files' prior_var or prior_cov",
    "rng": "the run's seed",
}

_SECTIONS = {"study": StudySection, "rig": RigConfig, "motion": MotionConfig, "navigation": NavigationConfig}
_PART_TABLES = ("estimators", "policies", "worlds")


@dataclass(frozen=True, eq=False)
class StudyConfig:
    """A whole study config: its sections, the part parameters and the scenarios it names."""

    path: str
    study: StudySection
    rig: RigConfig
    motion: MotionConfig
    navigation: NavigationConfig
    estimators: dict[str, dict[str, Any]]
    policies: dict[str, dict[str, Any]]
    worlds: dict[str, dict[str, Any]]
    scenarios: tuple[Scenario, ...]

    def scenario(self, name: str) -> Scenario:
        """The scenario called ``name``."""
        for s in self.scenarios:
            if s.name == name:
                return s
        names = [s.name for s in self.scenarios]
        raise ConfigError(f"no scenario {name!r}{did_you_mean(name, names)}; the config has {', '.join(names)}",
                          file=self.path)

    # --- the parts a run needs, built by gazefg.parts; their errors name file and key ------------
    @property
    def settings(self) -> PartSettings:
        """What every part is built from: step length, control noise, the navigator's settings."""
        return PartSettings(self.path, self.study.dt, self.motion.control_cov, self.navigation, "navigation",
                            self.motion.odometry_cov)

    def choice(self, table: str, name: str) -> Choice:
        """The part ``name`` of ``table`` (``"estimators"``, ``"policies"``, ``"worlds"``) with its parameters."""
        return Choice(name, getattr(self, table).get(name, {}), f"{table}.{name}")

    def build_rig(self) -> Rig:
        """The rig of ``[rig]``."""
        try:
            return self.rig.build()
        except ConfigError as exc:
            raise exc.within(self.path) from None

    def make_belief(self, scenario: Scenario, name: str, seed: int = 0):
        """The estimator ``name`` with ``scenario``'s prior (robot frame at the start); an estimator
        that draws random numbers gets the generator of run seed ``seed``."""
        from .estimators import belief_rng

        return make_belief(self.settings, scenario, self.choice("estimators", name), belief_rng(seed))

    def make_policy(self, name: str, rig: Rig):
        """The policy ``name`` for ``rig``."""
        return make_policy(self.settings, rig, self.choice("policies", name))

    def make_world(self, scenario: Scenario, rig: Rig, name: str | None = None):
        """The configured world (or the world ``name``, with its ``[worlds.NAME]`` table) for ``scenario``."""
        return make_world(self.settings, scenario, rig, self.choice("worlds", name or self.study.world))

    def make_navigator(self, scenario: Scenario):
        """The navigator over ``scenario``'s landmark sequence."""
        return make_navigator(self.settings, scenario)

    def to_dict(self) -> dict[str, Any]:
        """Everything that determines the results (for output metadata and resume checks)."""
        return {
            **{k: dataclasses.asdict(getattr(self, k)) for k in _SECTIONS},
            **{k: getattr(self, k) for k in _PART_TABLES},
            "scenario_data": [s.to_dict() for s in self.scenarios],
        }


def _part_tables(registry: Registry, table: Any, file: str | None, prefix: str) -> dict[str, dict[str, Any]]:
    """``[prefix.NAME]`` tables: each NAME registered, each key a typed constructor keyword."""
    if not isinstance(table, dict):
        raise ConfigError("must be a table of tables", file=file, key=prefix)
    return {name: part_params(registry, name, params, file, f"{prefix}.{name}", CONTEXT_SOURCES)
            for name, params in table.items()}


def config_from_dict(data: dict[str, Any], path: str | None = None) -> StudyConfig:
    """Validate a parsed config; scenario paths are relative to ``path``'s directory."""
    from .estimators import ESTIMATORS
    from .policy import POLICIES
    from .sim import WORLDS

    registries = {"estimators": ESTIMATORS, "policies": POLICIES, "worlds": WORLDS}
    check_keys(data, (*_SECTIONS, *_PART_TABLES), path, "", what="section")
    if "study" not in data:
        raise ConfigError("is missing (it names the scenarios)", file=path, key="study")
    sections = {name: read_section(cls, data.get(name, {}), path, name) for name, cls in _SECTIONS.items()}
    parts = {name: _part_tables(registries[name], data.get(name, {}), path, name) for name in _PART_TABLES}
    study: StudySection = sections["study"]

    for key, registry, names in (("policies", POLICIES, study.policies), ("estimators", ESTIMATORS, study.estimators),
                                 ("world", WORLDS, [study.world])):
        for i, name in enumerate(names):
            try:
                registry.cls(name)
            except ConfigError as exc:
                raise exc.within(path, f"study.{key}" if key == "world" else f"study.{key}[{i}]") from None

    base = Path(path).parent if path else Path(".")
    scenarios = []
    for i, entry in enumerate(study.scenarios):
        file = base / entry
        problem = not_a_file(file)
        if problem is not None:
            raise ConfigError(f"scenario file {str(file)!r} {problem}", file=path, key=f"study.scenarios[{i}]")
        scenarios.append(load_scenario(file))
    names = [s.name for s in scenarios]
    if len(set(names)) != len(names):
        raise ConfigError(f"scenario names must be unique, got {names}", file=path, key="study.scenarios")

    config = StudyConfig(path=path or "<config>", scenarios=tuple(scenarios), **sections, **parts)
    _dry_build(config)
    return config


def _dry_build(config: StudyConfig) -> None:
    """Build every part once so a bad parameter value fails now, naming its key, not mid-study: the
    parts the study uses and every part that has a table in the config, used or not."""
    rig = config.build_rig()
    policies = dict.fromkeys([*config.study.policies, *config.policies])
    estimators = dict.fromkeys([*config.study.estimators, *config.estimators])
    worlds = dict.fromkeys([config.study.world, *config.worlds])
    for name in policies:
        config.make_policy(name, rig)
    for scenario in config.scenarios:
        for name in estimators:
            config.make_belief(scenario, name)
        for name in worlds:
            config.make_world(scenario, rig, name).close()
        config.make_navigator(scenario)
    try:
        rig.mode_index(config.study.initial_mode)
    except ConfigError as exc:
        raise exc.within(config.path, "study.initial_mode") from None


def single_run(config: StudyConfig, scenario: str | None = None, policy: str | None = None,
               estimator: str | None = None, steps: int | None = None) -> StudyConfig:
    """``config`` narrowed to one scenario, policy and estimator (any registered name; ``None``: the
    config's first), for one episode. A bad choice is an error naming its option (``--policy``, …)."""
    from .estimators import ESTIMATORS
    from .policy import POLICIES

    chosen = config.scenarios[0] if scenario is None else config.scenario(scenario)
    for option, name, registry in (("--policy", policy, POLICIES), ("--estimator", estimator, ESTIMATORS)):
        if name is not None:
            try:
                registry.cls(name)
            except ConfigError as exc:
                raise ConfigError(f"{option}: {exc.message}") from None
    study = dataclasses.replace(
        config.study,
        policies=[policy or config.study.policies[0]],
        estimators=[estimator or config.study.estimators[0]],
        steps=config.study.steps if steps is None else check_value(StudySection, "steps", steps, "--steps"),
        runs=1,
    )
    narrowed = dataclasses.replace(config, study=study, scenarios=(chosen,))
    _dry_build(narrowed)
    return narrowed


def load_config(path: str | Path) -> StudyConfig:
    """Read, validate and resolve a study config file (``studies/paper.toml``)."""
    return config_from_dict(read_toml(path, "config file"), str(path))
