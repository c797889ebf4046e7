"""The robot config: one TOML file that names every device, calibration and mission parameter.

Validated completely before anything is opened or moves: a missing device section or field, a
duplicated servo id, an unknown landmark id in the mission, an unknown key, a value of the wrong type
— each is a :class:`~gazefg.errors.ConfigError` naming the file and the key. Every table is a frozen
dataclass below, read by the schema layer (:mod:`gazefg.schema`) as a study config's are;
``[noise]``, ``[navigator]`` and ``[modes_deg]`` hold what a study config's ``[motion]``/``[rig]``,
``[navigation]`` and ``[rig] gaze_deg`` hold, with the same declarations. docs/configuration.md
lists every key; ``gazefg robot --example`` writes a complete config.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import numpy as np

from ..config import (
    MAX_STEPS,
    BearingVariance,
    DetectDistanceM,
    GazeDeg,
    MotionConfig,
    RangeM,
    RigConfig,
    StepLength,
    Variances,
)
from ..errors import ConfigError
from ..files import read_toml
from ..navigation import NavigationConfig
from ..parts import Choice, PartSettings
from ..registry import Registry, did_you_mean
from ..rig import PAPER_MODES_DEG, Camera, DetectionModel, Rig
from ..scenario import Scenario, load_scenario
from ..schema import (
    Check,
    NonNegativeInt,
    Positive,
    Probability,
    coerce,
    one_of,
    part_params,
    read_section,
)

__all__ = ["TopLevelConfig", "CameraConfig", "IntrinsicsConfig", "CamerasConfig", "ServosConfig",
           "BaseConfig", "NoiseConfig", "PerceptionConfig", "LogConfig", "RobotConfig", "CONTEXT_SOURCES",
           "load_robot_config", "robot_config_from_dict", "EXAMPLE", "EXAMPLE_COURSE", "VIKY"]

#: ``[cameras] cti = "viky"``: the simulated GenTL producer the ``genicam`` wheel ships (three fake cameras).
VIKY = "viky"

#: "emulated": frames from an in-process emulator that the caller opens and passes to
#: :func:`gazefg.hw.run.run_robot` (tests, benchmarks); the command line cannot open it.
_CAMERA_BACKENDS = ("genicam", "opencv", "replay", "emulated")
_DISTORTION_TERMS = (0, 4, 5, 8, 12, 14)

#: where a robot config sets what the parts take from their caller (for a key put in the wrong table)
CONTEXT_SOURCES = {"control_cov": "[noise] control_var", "dt": "dt", "rig": "[[camera]] and [modes_deg]",
                   "prior_means": "the scenario file", "prior_covs": "the scenario file", "rng": "seed"}


def _distortion(dist: list[float]) -> str | None:  # OpenCV would refuse another count on every frame
    if len(dist) in _DISTORTION_TERMS:
        return None
    return "must hold 0, 4, 5, 8, 12 or 14 coefficients (OpenCV's distortion models)"


_Seconds = Annotated[float, Check(gt=0, unit="s")]
#: The highest shaft angle a pan servo reaches, degrees. A Dynamixel in position mode turns within
#: one turn: positions 0..4095 around the centre 2048, i.e. [-180°, 180° − 360°/4096] of the shaft.
SHAFT_MAX_DEG = 180.0 - 360.0 / 4096
#: An angle of a pan servo (a gaze limit, a calibration offset), degrees, within its one turn; gaze
#: plus offset must stay within it too (checked across the tables, see _one_turn).
_PanDeg = Annotated[float, Check(ge=-180, le=SHAFT_MAX_DEG, unit="degrees")]
_Pixels = Annotated[int, Check(gt=0, unit="px")]


def _default(section: type, name: str) -> Any:
    """A field of a study-config section with its default, for a robot section holding the same value."""
    f = section.__dataclass_fields__[name]
    return field(default=f.default, default_factory=f.default_factory)


# --- the tables ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class NoiseConfig:
    """``[noise]``: the noise the estimator assumes — the control noise Q = diag(σv², σω²) as a study
    config's ``[motion]``, the sensors' as its ``[rig]`` (the same declarations and defaults)."""

    control_var: Variances = _default(MotionConfig, "control_var")
    stereo_var: Variances = _default(RigConfig, "stereo_var")
    bearing_var: BearingVariance = _default(RigConfig, "bearing_var")
    p_detect: Probability = _default(RigConfig, "p_detect")
    p_detect_at_range: Probability | None = _default(RigConfig, "p_detect_at_range")
    p_detect_falloff_m: DetectDistanceM = _default(RigConfig, "p_detect_falloff_m")
    p_detect_near_m: DetectDistanceM = _default(RigConfig, "p_detect_near_m")

    @property
    def detection(self) -> DetectionModel:
        """The chance that a camera detects a landmark inside its cone (the study config's ``[rig]`` keys)."""
        return DetectionModel(self.p_detect, self.p_detect_at_range, self.p_detect_falloff_m, self.p_detect_near_m)


@dataclass(frozen=True)
class IntrinsicsConfig:
    """``intrinsics`` of a camera (``gazefg calibrate-camera`` writes it): pinhole focal lengths and
    principal point, px, OpenCV distortion coefficients, and the frame size they hold for, px."""

    fx: Positive
    fy: Positive
    cx: Positive
    cy: Positive
    dist: Annotated[list[float], Check(rule=_distortion)] = field(default_factory=list)
    width: _Pixels | None = None
    height: _Pixels | None = None

    def as_dict(self) -> dict[str, Any]:
        """``{fx, fy, cx, cy, dist}`` and, if known, ``width`` and ``height`` (what the imaging takes)."""
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}


@dataclass(frozen=True)
class _CameraTable:
    """One ``[[camera]]`` table as written (degrees); :class:`CameraConfig` is what the robot uses."""

    name: str
    device: Annotated[str | int, Check(what="the camera device (serial, id, index or path)")]
    servo_id: Annotated[int, Check(ge=0, le=252, what="its pan servo's Dynamixel id 0..252")]
    pan_offset_deg: _PanDeg = 0.0
    mount_m: Annotated[tuple[float, float], Check(ge=-10, le=10, unit="m")] = (0.0, 0.0)
    fov_deg: Annotated[float, Check(gt=0, le=360, unit="degrees")] = 50.0
    range_m: RangeM = 4.0
    intrinsics: IntrinsicsConfig | None = None


@dataclass(frozen=True)
class CameraConfig:
    """One camera on its pan mount.

    Attributes:
        name: label (``left``, ``middle``, ``right``).
        device: what the camera backend opens: a GenICam serial/id/name, an OpenCV index/path/pattern.
        servo_id: Dynamixel id of its pan mount.
        pan_offset_rad: the servo's shaft angle at zero gaze (``gazefg calibrate-pan``), rad.
        mount_m: pan axis in the robot frame, (x, y), m.
        fov_rad: horizontal angle of view, rad; range_m: detection range, m.
        intrinsics: the calibration (:class:`IntrinsicsConfig`: ``fx, fy, cx, cy`` in px, ``dist``,
            and the frame ``width`` and ``height`` if known), or ``None`` before calibration
            (``gazefg calibrate-camera``).
    """

    name: str
    device: str
    servo_id: int
    pan_offset_rad: float
    mount_m: tuple[float, float]
    fov_rad: float
    range_m: float
    intrinsics: IntrinsicsConfig | None


@dataclass(frozen=True)
class CamerasConfig:
    """``[cameras]``: how the frames are grabbed — the backend and its options, the frame timeout.

    ``cti`` (genicam: the GenTL producer, ``"viky"`` for the genicam wheel's simulated cameras),
    ``pixel_format``, ``exposure_us``, ``gain_db``, ``frame_rate_hz`` are genicam options;
    ``exposure``, ``gain`` OpenCV's; ``width``, ``height`` both's; ``log`` the MCAP file a replay reads.
    """

    backend: Annotated[str, one_of(*_CAMERA_BACKENDS, what=" or ".join(_CAMERA_BACKENDS))]
    timeout_s: _Seconds = 0.5
    max_consecutive_failures: Annotated[int, Check(ge=1)] = 5
    cti: str | None = None
    width: _Pixels | None = None
    height: _Pixels | None = None
    pixel_format: str | None = None
    exposure_us: Positive | None = None
    gain_db: float | None = None
    frame_rate_hz: Positive | None = None
    exposure: float | None = None
    gain: float | None = None
    log: str | None = None

    def options(self) -> dict[str, Any]:
        """The backend's constructor keywords that are set (``cti`` and ``log`` resolved by the reader)."""
        keys = _BACKEND_OPTIONS[self.backend]
        return {k: getattr(self, k) for k in keys if getattr(self, k) is not None}


_BACKEND_OPTIONS = {
    "genicam": ("cti", "width", "height", "pixel_format", "exposure_us", "gain_db", "frame_rate_hz"),
    "opencv": ("width", "height", "exposure", "gain"),
    "replay": ("log",),
    "emulated": (),
}
_REQUIRED_OPTIONS = {
    "cti": "the GenTL producer (.cti) of the cameras, e.g. FLIR's FLIR_GenTL.cti; "
           f'"{VIKY}" for the genicam wheel\'s simulated cameras',
    "log": "the MCAP log to replay",
}


@dataclass(frozen=True)
class ServosConfig:
    """``[servos]``: the pan servos' bus, the gaze range they may turn to, and when a pan has settled."""

    port: Annotated[str, Check(what="the serial device of the servo bus, e.g. /dev/ttyUSB0")]
    backend: Annotated[str, one_of("dynamixel")] = "dynamixel"
    baudrate: Annotated[int, Check(gt=0)] = 1_000_000
    gaze_min_deg: _PanDeg = -90.0
    gaze_max_deg: _PanDeg = 90.0
    tolerance_deg: Positive = 1.0
    settle_timeout_s: _Seconds = 0.5
    retries: Annotated[int, Check(ge=0, le=10, unit="(repeats of a lost answer)")] = 3
    latency_timer_ms: Annotated[float, Check(ge=1, le=1000, unit="ms")] = 16.0

    def pans_options(self) -> dict[str, Any]:
        """The keywords of :class:`~gazefg.hw.dynamixel.DynamixelPans` (angles in rad)."""
        return {"port": self.port, "baudrate": self.baudrate, "gaze_min_rad": float(np.deg2rad(self.gaze_min_deg)),
                "gaze_max_rad": float(np.deg2rad(self.gaze_max_deg)),
                "tolerance_rad": float(np.deg2rad(self.tolerance_deg)), "settle_timeout_s": self.settle_timeout_s,
                "retries": self.retries, "latency_timer_ms": self.latency_timer_ms}


@dataclass(frozen=True)
class BaseConfig:
    """``[base]``: the mobile base behind rosbridge, and how long the run tolerates its silence."""

    host: Annotated[str, Check(what="the rosbridge host")]
    backend: Annotated[str, one_of("rosbridge")] = "rosbridge"
    port: Annotated[int, Check(gt=0, lt=65536)] = 9090
    cmd_vel_topic: str = "/cmd_vel"
    odom_topic: str = "/odom"
    stamped: bool = True
    connect_timeout_s: _Seconds = 5.0
    command_repeat_s: _Seconds = 0.2
    odom_timeout_s: _Seconds = 0.5
    reconnect_timeout_s: _Seconds = 10.0
    deadline_s: _Seconds | None = None

    def bridge_options(self) -> dict[str, Any]:
        """The keywords of :class:`~gazefg.hw.rosbridge.RosbridgeBase`."""
        return {"host": self.host, "port": self.port, "cmd_vel_topic": self.cmd_vel_topic,
                "odom_topic": self.odom_topic, "stamped": self.stamped, "connect_timeout_s": self.connect_timeout_s,
                "repeat_s": self.command_repeat_s}


@dataclass(frozen=True)
class PerceptionConfig:
    """``[perception]``: the marker detector (or none: a dry run on the priors) and its options."""

    detector: Annotated[str, one_of("markers", "none")] = "markers"
    marker: str = "qr"
    marker_size_m: Positive | None = None
    detect_width_px: Annotated[int, Check(ge=64, unit="px")] | None = None
    refine: bool = True
    max_tilt_deg: Annotated[float, Check(gt=0, le=180, unit="degrees")] = 45.0
    bearing_sigma_deg: Positive = 0.1

    @property
    def bearing_sigma_rad(self) -> float:
        """One camera's bearing noise σ, rad."""
        return float(np.deg2rad(self.bearing_sigma_deg))


@dataclass(frozen=True)
class LogConfig:
    """``[log]``: where runs are logged (relative to the config) and how camera images are stored."""

    dir: str = "runs"
    image_format: Annotated[str, one_of("jpeg", "png")] = "jpeg"
    jpeg_quality: Annotated[int, Check(ge=0, le=100)] = 85


@dataclass(frozen=True)
class TopLevelConfig:
    """The keys and tables at the top of a robot config (the ``[[camera]]`` tables aside)."""

    scenario: Annotated[str, Check(what="a path to a scenario file")]
    cameras: Annotated[CamerasConfig, Check(what="a device section the robot needs")]
    servos: Annotated[ServosConfig, Check(what="a device section the robot needs")]
    base: Annotated[BaseConfig, Check(what="a device section the robot needs")]
    mission: Annotated[list[Any], Check(rule=lambda v: None if v else "must list at least one marker id")] | None = None
    steps: Annotated[int, Check(ge=1, le=MAX_STEPS)] = 600
    dt: StepLength = 1.0
    seed: NonNegativeInt = 0
    initial_mode: str = "a"
    modes_deg: dict[str, GazeDeg] = field(default_factory=lambda: {m: list(g) for m, g in PAPER_MODES_DEG.items()})
    navigator: NavigationConfig = field(default_factory=NavigationConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    log: LogConfig = field(default_factory=LogConfig)


@dataclass(frozen=True, eq=False)
class RobotConfig:
    """A validated robot config; paths are resolved against the config file's folder.

    Attributes:
        file: the config file.
        scenario: the course, its landmarks in the mission's order.
        steps, dt, seed, initial_mode: the step limit, the step length (s), the policy's seed and the
            mode of the first step.
        cameras: the ``[[camera]]`` tables, in rig order; camera_source: ``[cameras]``.
        modes_deg: mode name → gaze of each camera, degrees.
        servos, base, perception, log, noise, navigator: their tables.
        estimator, policy: the parts chosen in ``[estimator]`` and ``[policy]``, with their parameters.
        deadline_s: a step's deadline, s (``[base] deadline_s``, default ``dt``).
    """

    file: str
    scenario: Scenario
    steps: int
    dt: float
    seed: int
    initial_mode: str
    cameras: tuple[CameraConfig, ...]
    camera_source: CamerasConfig
    modes_deg: dict[str, tuple[float, ...]]
    servos: ServosConfig
    base: BaseConfig
    estimator: Choice
    policy: Choice
    navigator: NavigationConfig
    noise: NoiseConfig
    perception: PerceptionConfig
    log: LogConfig
    deadline_s: float

    @property
    def control_cov(self) -> np.ndarray:
        """Q = diag(σv², σω²) the estimator assumes, (2, 2)."""
        return np.diag(self.noise.control_var)

    @property
    def settings(self) -> PartSettings:
        """What the mission's parts are built from (see :mod:`gazefg.parts`)."""
        return PartSettings(self.file, self.dt, self.control_cov, self.navigator, "navigator")

    def rig(self) -> Rig:
        """The rig of these cameras and modes, with the sensor noise the estimator assumes."""
        cameras = tuple(Camera(c.name, c.fov_rad, c.range_m, c.mount_m) for c in self.cameras)
        modes = {m: tuple(np.deg2rad(g)) for m, g in self.modes_deg.items()}
        return Rig(cameras, modes, stereo_cov=np.diag(self.noise.stereo_var), bearing_var=self.noise.bearing_var,
                   detection=self.noise.detection)


# --- reading ------------------------------------------------------------------------------------
def load_robot_config(path: str | Path) -> RobotConfig:
    """Read and validate a robot config file (nothing is opened or moved)."""
    path = Path(path)
    return robot_config_from_dict(read_toml(path, "robot config"), file=str(path), base_dir=path.parent)


def _path(value: str, base_dir: Path) -> Path:
    p = Path(value).expanduser()
    return p if p.is_absolute() else base_dir / p


def _mission(scenario: Scenario, ids: list | None, file: str | None) -> Scenario:
    """The scenario's landmarks reordered (and possibly subset) to the mission's marker ids."""
    if ids is None:
        return scenario
    known = {m: j for j, m in enumerate(scenario.marker_ids)}
    for k, marker in enumerate(ids):
        if not isinstance(marker, int) or isinstance(marker, bool) or marker not in known:
            raise ConfigError(f"unknown landmark id {marker!r}; the scenario {scenario.name!r} has marker ids "
                              f"{', '.join(map(str, scenario.marker_ids))}", file=file, key=f"mission[{k + 1}]")
    if len(set(ids)) != len(ids):
        raise ConfigError(f"lists a landmark id twice: {ids}", file=file, key="mission")
    order = [known[m] for m in ids]
    return Scenario(scenario.name, scenario.start, scenario.landmarks[order], scenario.prior_means[order],
                    scenario.prior_covs[order], tuple(ids))


def _camera_source(cams: CamerasConfig, file: str | None, base_dir: Path) -> CamerasConfig:
    """``[cameras]`` with the backend's required options present, the others refused, paths resolved."""
    given = {f.name for f in dataclasses.fields(cams) if getattr(cams, f.name) is not None} - {
        "backend", "timeout_s", "max_consecutive_failures"}
    allowed = _BACKEND_OPTIONS[cams.backend]
    for key in sorted(given - set(allowed)):
        raise ConfigError(f"is not an option of the {cams.backend!r} camera backend; its options are "
                          f"{', '.join(allowed) or 'none'}", file=file, key=f"cameras.{key}")
    for key, what in _REQUIRED_OPTIONS.items():
        if key in allowed and getattr(cams, key) is None:
            raise ConfigError(f"is missing ({what})", file=file, key=f"cameras.{key}")
    if cams.cti is not None and cams.cti != VIKY:
        cams = dataclasses.replace(cams, cti=str(_path(cams.cti, base_dir)))
    if cams.log is not None:
        cams = dataclasses.replace(cams, log=str(_path(cams.log, base_dir)))
    return cams


def _cameras(tables: Any, file: str | None) -> tuple[CameraConfig, ...]:
    """The ``[[camera]]`` tables: typed, each id, name and device once."""
    if tables is None:
        raise ConfigError("is missing: give one [[camera]] table per camera", file=file, key="camera")
    if not isinstance(tables, list) or not tables:
        raise ConfigError("must be a list of [[camera]] tables", file=file, key="camera")
    cameras = []
    for k, raw in enumerate(tables):
        t: _CameraTable = read_section(_CameraTable, raw, file, f"camera[{k + 1}]")
        intr = t.intrinsics
        if intr is not None and (intr.width is None) != (intr.height is None):
            missing = "width" if intr.width is None else "height"
            raise ConfigError("is missing (give both width and height)", file=file,
                              key=f"camera[{k + 1}].intrinsics.{missing}")
        cameras.append(CameraConfig(
            name=t.name, device=str(t.device), servo_id=t.servo_id, pan_offset_rad=float(np.deg2rad(t.pan_offset_deg)),
            mount_m=(float(t.mount_m[0]), float(t.mount_m[1])), fov_rad=float(np.deg2rad(t.fov_deg)),
            range_m=t.range_m, intrinsics=intr))
    for what in ("name", "servo_id", "device"):
        values = [getattr(c, what) for c in cameras]
        duplicate = next((v for v in values if values.count(v) > 1), None)
        if duplicate is not None:
            label = "servo id" if what == "servo_id" else f"camera {what}"
            where = [f"camera[{k + 1}]" for k, v in enumerate(values) if v == duplicate]
            raise ConfigError(f"duplicated {label} {duplicate!r} ({' and '.join(where)})", file=file,
                              key=f"camera.{what}")
    return tuple(cameras)


def _one_turn(cameras: tuple[CameraConfig, ...], servos: ServosConfig, file: str | None) -> None:
    """Every camera's shaft stays within the servo's one turn over the gaze range: shaft = gaze +
    ``pan_offset_deg`` in [-180°, SHAFT_MAX_DEG] (beyond it the servo's position limits cannot be set)."""
    for k, camera in enumerate(cameras):
        offset = float(np.rad2deg(camera.pan_offset_rad))
        low, high = servos.gaze_min_deg + offset, servos.gaze_max_deg + offset
        if low < -180.0 or high > SHAFT_MAX_DEG:
            raise ConfigError(
                f"{offset:g} degrees turns the shaft to [{low:g}, {high:g}] degrees over the gaze range "
                f"[{servos.gaze_min_deg:g}, {servos.gaze_max_deg:g}] ([servos] gaze_min_deg, gaze_max_deg); "
                f"a servo turns within [-180, {SHAFT_MAX_DEG:g}] degrees",
                file=file, key=f"camera[{k + 1}].pan_offset_deg")


def _part(registry: Registry, data: Any, table: str, default: str, file: str | None) -> Choice:
    """``[estimator]`` / ``[policy]``: ``name`` (the registered part) and its typed, checked parameters."""
    data = {} if data is None else data
    if not isinstance(data, dict):
        raise ConfigError("must be a table", file=file, key=table)
    name = coerce(data.get("name", default), str, f"{table}.name", file)
    params = {k: v for k, v in data.items() if k != "name"}
    return Choice(name, part_params(registry, name, params, file, table, CONTEXT_SOURCES), table)


def robot_config_from_dict(data: dict, file: str | None = None, base_dir: Path | str = ".") -> RobotConfig:
    """Build a :class:`RobotConfig` from parsed TOML (see :data:`EXAMPLE`)."""
    from ..estimators import ESTIMATORS
    from ..perception.markers import check_marker_ids
    from ..policy import POLICIES

    base_dir = Path(base_dir)
    parts = ("camera", "estimator", "policy")
    top: TopLevelConfig = read_section(TopLevelConfig, data, file, "", ignore=parts, also_allowed=parts)
    try:
        scenario = load_scenario(_path(top.scenario, base_dir))
    except ConfigError as exc:  # the scenario file's own error, which names that file
        raise ConfigError(f"{exc}", file=file, key="scenario") from None
    scenario = _mission(scenario, top.mission, file)

    modes = {m: tuple(g) for m, g in top.modes_deg.items()}
    if top.initial_mode not in modes:
        raise ConfigError(f"unknown mode {top.initial_mode!r}{did_you_mean(top.initial_mode, modes)}", file=file,
                          key="initial_mode")
    cameras = _cameras(data.get("camera"), file)
    for name, gaze in modes.items():
        if len(gaze) != len(cameras):
            raise ConfigError(f"gives {len(gaze)} gaze angles for {len(cameras)} cameras", file=file,
                              key=f"modes_deg.{name}")
    if not top.servos.gaze_min_deg < top.servos.gaze_max_deg:
        raise ConfigError("must be below gaze_max_deg", file=file, key="servos.gaze_min_deg")
    _one_turn(cameras, top.servos, file)
    deadline = top.dt if top.base.deadline_s is None else top.base.deadline_s
    if deadline > top.dt:
        raise ConfigError(f"must be at most dt = {top.dt} s (a step must end within its period)", file=file,
                          key="base.deadline_s")
    try:  # the marker kind, and whether the mission's ids exist in it
        check_marker_ids(top.perception.marker, scenario.marker_ids)
    except ConfigError as exc:
        raise ConfigError(exc.message, file=file, key="perception.marker") from None
    log = dataclasses.replace(top.log, dir=str(_path(top.log.dir, base_dir)))
    return RobotConfig(
        file=str(file or ""), scenario=scenario, steps=top.steps, dt=top.dt, seed=top.seed,
        initial_mode=top.initial_mode, cameras=cameras, camera_source=_camera_source(top.cameras, file, base_dir),
        modes_deg=modes, servos=top.servos, base=top.base,
        estimator=_part(ESTIMATORS, data.get("estimator"), "estimator", "ekf", file),
        policy=_part(POLICIES, data.get("policy"), "policy", "active", file),
        navigator=top.navigator, noise=top.noise, perception=top.perception, log=log, deadline_s=deadline,
    )


#: A complete robot config (the paper's three cameras on XL430 pans, a TurtleBot 3 via rosbridge).
EXAMPLE = """\
scenario = "course.toml"        # landmark priors and marker ids (relative to this file)
mission = [1, 2, 3, 4]          # marker ids in the order to visit (default: the scenario's order)
steps = 600                     # upper bound; the run ends when the last landmark is reached
dt = 1.0                        # s, one observation and one decision per step

[policy]
name = "active"                 # or "fixed", "random"

[navigator]
speed = 0.1                     # m/s

[perception]
detector = "markers"            # or "none": a dry run on the priors
marker = "qr"                   # or "aruco" (DICT_4X4_50, ids 0-49)
marker_size_m = 0.30            # side of the printed code without its quiet zone (a range check in the log)
detect_width_px = 1024          # detect on frames downscaled to this width (for 2048 px cameras: docs/benchmarks.md)
bearing_sigma_deg = 0.1         # one camera's bearing noise: pan resolution, calibration, detection

[cameras]
backend = "genicam"             # "genicam" (harvesters), "opencv" (VideoCapture) or "replay"
cti = "/opt/spinnaker/lib/spinnaker-gentl/FLIR_GenTL.cti"
timeout_s = 0.5                 # a frame later than this is reported missing for that step
max_consecutive_failures = 5    # then the robot stops

[[camera]]
name = "left"
device = "18475091"             # serial number (genicam), index or path (opencv)
servo_id = 1
pan_offset_deg = 0.0            # written by `gazefg calibrate-pan`
mount_m = [0.0, 0.075]
fov_deg = 50.0
range_m = 4.0
# written by `gazefg calibrate-camera` (frame size included: a frame of another size is refused)
intrinsics = { fx = 2196.0, fy = 2196.0, cx = 1023.5, cy = 1023.5, dist = [], width = 2048, height = 2048 }

[[camera]]
name = "middle"
device = "18475092"
servo_id = 2
intrinsics = { fx = 2196.0, fy = 2196.0, cx = 1023.5, cy = 1023.5, dist = [], width = 2048, height = 2048 }

[[camera]]
name = "right"
device = "18475093"
servo_id = 3
mount_m = [0.0, -0.075]
intrinsics = { fx = 2196.0, fy = 2196.0, cx = 1023.5, cy = 1023.5, dist = [], width = 2048, height = 2048 }

[servos]
port = "/dev/ttyUSB0"
baudrate = 1000000
gaze_min_deg = -90.0
gaze_max_deg = 90.0
settle_timeout_s = 0.5
retries = 3                     # a lost status packet is asked for again this often before it is a fault

[base]
host = "localhost"              # the robot's rosbridge_server
port = 9090
stamped = true                  # TwistStamped cmd_vel (TurtleBot 3 with enable_stamped_cmd_vel)
command_repeat_s = 0.2          # cmd_vel re-sent this often, below the base's own command timeout
reconnect_timeout_s = 10.0      # link down longer than this: the run stops

[log]
dir = "runs"
"""

#: The course :data:`EXAMPLE` names: the paper's "prior off" landmarks carrying QR codes 1–4.
EXAMPLE_COURSE = """\
# The course: where the landmark markers stand and what the robot believes about them, world frame
# = the robot at its start (x forward, y left), m. `true` is where each marker really is (the
# emulators of `gazefg robot --emulate` put it there; the robot itself uses only the priors);
# prior_mean and prior_var (m², or prior_cov) are what the robot sets out with.
name = "prior-off"
start = { x = 0.0, y = 0.0, heading_deg = 0.0 }

[[landmark]]
marker_id = 1
true = [2.0, 0.0]
prior_mean = [2.0, 0.2]
prior_var = 0.25

[[landmark]]
marker_id = 2
true = [3.5, 1.5]
prior_mean = [3.3, 1.6]
prior_var = 0.36

[[landmark]]
marker_id = 3
true = [3.0, 3.5]
prior_mean = [5.0, 3.0]
prior_var = 1.0

[[landmark]]
marker_id = 4
true = [1.5, 4.5]
prior_mean = [3.5, 5.0]
prior_var = 0.8
"""
