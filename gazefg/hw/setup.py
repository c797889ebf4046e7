"""From a validated robot config to running parts: the mission (belief, policy, navigator), the
detector, and the devices — opened in order and closed again if a later one fails."""

from __future__ import annotations

import inspect
from contextlib import ExitStack
from dataclasses import dataclass

import numpy as np

from ..belief import Belief
from ..errors import ConfigError
from ..estimators import ESTIMATORS, make_estimator
from ..navigation import Navigator
from ..policy import POLICIES, Policy, make_policy
from ..registry import did_you_mean
from ..rig import Rig
from .config import RobotConfig
from .devices import Base, Cameras, PanServos
from .robot import Detector

__all__ = ["Mission", "build_mission", "make_detector", "open_devices", "no_detection"]


@dataclass
class Mission:
    """What the loop needs besides the world."""

    rig: Rig
    belief: Belief
    policy: Policy
    navigator: Navigator


def build_mission(config: RobotConfig) -> Mission:
    """Belief, policy and navigator from the config; a bad parameter is a ConfigError (nothing moves)."""
    rig = config.rig()
    est = dict(config.estimator)
    est_name = est.pop("name")
    pol = dict(config.policy)
    pol_name = pol.pop("name")
    try:
        ESTIMATORS.check_params(est_name, est)
        POLICIES.check_params(pol_name, pol)
    except ConfigError as exc:
        raise ConfigError(str(exc), file=config.file) from None
    allowed = set(inspect.signature(Navigator).parameters) - {"n_landmarks", "dt"}
    for key in config.navigator:
        if key not in allowed:
            raise ConfigError(f"unknown key{did_you_mean(key, allowed)}; allowed: {', '.join(sorted(allowed))}",
                              file=config.file, key=f"navigator.{key}")
    means, covs = config.scenario.robot_frame_prior()
    belief = make_estimator(est_name, means, covs, control_cov=config.control_cov, **est)
    policy = make_policy(pol_name, rig, dt=config.dt, **pol)
    navigator = Navigator(config.scenario.n_landmarks, dt=config.dt, **config.navigator)
    return Mission(rig, belief, policy, navigator)


def no_detection(frames, pans_rad: np.ndarray):
    """The detector of a dry run (``[perception] detector = "none"``): drive on the priors alone."""
    return [], []


def make_detector(config: RobotConfig, rig: Rig) -> Detector:
    """The marker detector the config asks for."""
    options = dict(config.perception)
    name = options.pop("detector", "markers")
    if name == "none":
        if options:
            raise ConfigError(f"detector 'none' takes no options, got {', '.join(options)}",
                              file=config.file, key="perception")
        return no_detection
    raise ConfigError(f"detector {name!r} needs the perception pipeline (gazefg.perception), which this build "
                      "does not have yet; use detector = \"none\" for a dry run", file=config.file,
                      key="perception.detector")


def open_devices(config: RobotConfig, stack: ExitStack) -> tuple[Cameras, PanServos, Base]:
    """Open pans, cameras and base (in that order), each registered on ``stack`` so that a failure of
    a later one closes the earlier ones. The caller pops the stack once a RobotWorld owns them."""
    from .cameras import GenicamCameras, OpenCVCameras, ReplayCameras, default_cti
    from .dynamixel import DynamixelPans
    from .rosbridge import RosbridgeBase

    cams = config.cameras
    servo = dict(config.servos)
    servo.pop("backend")
    pans = DynamixelPans(ids=[c.servo_id for c in cams], offsets_rad=[c.pan_offset_rad for c in cams], **servo)
    stack.callback(pans.close)
    names = [c.name for c in cams]
    options = dict(config.camera_options)
    if config.camera_backend == "genicam":
        cti = options.pop("cti", None) or default_cti()
        cameras: Cameras = GenicamCameras(cti, [c.device for c in cams], names, **options)
    elif config.camera_backend == "opencv":
        cameras = OpenCVCameras([c.device for c in cams], names, **options)
    else:
        cameras = ReplayCameras(options["log"], names)
    stack.callback(cameras.close)
    base_options = dict(config.base)
    base_options.pop("backend")
    base = RosbridgeBase(**base_options)
    stack.callback(base.close)
    return cameras, pans, base
