"""A robot config's devices emulated at the protocol level, wired together: what ``gazefg robot
--emulate`` runs the whole robot stack against.

- the pan servos: a :class:`DynamixelEmulator` bus of the config's servo ids on a pseudo-terminal
  (the SDK opens it as a serial port), each servo's true zero offset the config's
  ``pan_offset_deg`` (so the config's calibration is right), answers waited for at least as long as
  :data:`~gazefg.hw.emulators.dynamixel.LATENCY_TIMER_MS` says (``[servos] latency_timer_ms``);
- the base: a :class:`FakeRosbridge` on 127.0.0.1 (an OS-chosen port) whose simulated base starts at
  the scenario's start pose, integrates ``cmd_vel``, publishes ``odom`` on the config's topics and
  stops on its own command timeout;
- the cameras: :class:`BulletCameras` rendering the course — the landmark plates at the scenario's
  ``true`` positions with the config's markers — from the other two emulators' true state, through
  the config's cameras: their ``mount_m``, and frames of each camera's calibrated size and
  intrinsics.

The emulators run in threads of the calling process, as the tests run them: a child process
would isolate them better, but on a loaded machine the scheduler then leaves the servo bus
unanswered longer than the Dynamixel SDK waits for a status packet, while in one process the
interpreter hands the bus thread its turn within milliseconds. The drivers, the loop, detection and
the log are the ones a real run uses; only the devices at the other end of the wire are emulated.
"""

from __future__ import annotations

import dataclasses
from contextlib import ExitStack

import numpy as np

from ...errors import ConfigError
from ...rig import Camera, Rig
from ..config import CamerasConfig, RobotConfig
from .cameras import BulletCameras, bullet_intrinsics
from .dynamixel import LATENCY_TIMER_MS, DynamixelEmulator
from .rosbridge import FakeRosbridge

__all__ = ["EmulatedRobot", "DEFAULT_FRAME"]

#: The frame size (W, H) of a camera without calibrated intrinsics, px: the pybullet world's.
DEFAULT_FRAME = (640, 480)

# The pybullet robot's cameras turn on pan joints limited to ±100°.
_PAN_LIMIT_RAD = np.deg2rad(100.0)


class EmulatedRobot:
    """The emulated devices of ``config``, started on entering and stopped on leaving.

    Inside, :attr:`config` is ``config`` pointed at the emulators (``[servos] port``, ``[base]
    host``/``port``, ``[cameras] backend = "emulated"``) and :attr:`cameras` the rendered cameras to
    pass to :func:`gazefg.hw.run.run_robot`, which owns and closes them::

        with EmulatedRobot(config) as robot:
            run_robot(robot.config, "dry-run.mcap", cameras=robot.cameras)

    Args:
        config: a validated robot config; its cameras need distinct ``mount_m`` (the rendered robot
            has real stereo baselines) and gaze limits within the rendered pan joints' ±100°.
        render_width_px: the widest camera render, px; larger frames are sampled from it.
        servo_speed_rad_s: how fast the emulated pans turn, rad/s (an XL430 without load: ~6).
        distractors: plain boxes and cylinders placed off the path, as in the pybullet world.

    Attributes:
        bus, base, cameras: the emulators (the cameras' ``poses`` and ``gazes_rad`` are the truth
            each frame was rendered at), ``None`` outside the ``with``.
        config: the config pointed at them.

    Raises:
        ConfigError: a config the emulators cannot stand in for, naming the key.
    """

    def __init__(self, config: RobotConfig, render_width_px: int = 640, servo_speed_rad_s: float = 6.0,
                 distractors: int = 4):
        _check_emulable(config)
        self.source = config
        self.render_width_px = int(render_width_px)
        self.servo_speed_rad_s = float(servo_speed_rad_s)
        self.distractors = int(distractors)
        self._stack: ExitStack | None = None
        self.bus: DynamixelEmulator | None = None
        self.base: FakeRosbridge | None = None
        self.cameras: BulletCameras | None = None
        self.config: RobotConfig | None = None

    def __enter__(self) -> EmulatedRobot:
        config = self.source
        with ExitStack() as stack:
            self.bus = stack.enter_context(DynamixelEmulator(
                ids=tuple(c.servo_id for c in config.cameras), speed_rad_s=self.servo_speed_rad_s))
            self.base = stack.enter_context(FakeRosbridge(
                start_pose=tuple(float(x) for x in config.scenario.start),
                cmd_vel_topic=config.base.cmd_vel_topic, odom_topic=config.base.odom_topic))
            perception = config.perception
            self.cameras = BulletCameras(
                config.scenario, self.bus, self.base, servo_ids=[c.servo_id for c in config.cameras],
                true_offsets_rad=[c.pan_offset_rad for c in config.cameras], names=[c.name for c in config.cameras],
                rig=Rig(tuple(Camera(c.name, c.fov_rad, c.range_m, c.mount_m) for c in config.cameras),
                        {"a": tuple(0.0 for _ in config.cameras)}),
                intrinsics=[_frame_intrinsics(c) for c in config.cameras], render_width_px=self.render_width_px,
                marker=perception.marker, marker_size_m=perception.marker_size_m or 0.30,
                distractors=self.distractors)
            self.config = dataclasses.replace(
                config, camera_source=CamerasConfig("emulated", timeout_s=config.camera_source.timeout_s,
                                                    max_consecutive_failures=config.camera_source.max_consecutive_failures),
                servos=dataclasses.replace(config.servos, port=self.bus.port,
                                           latency_timer_ms=max(config.servos.latency_timer_ms, LATENCY_TIMER_MS)),
                base=dataclasses.replace(config.base, host="127.0.0.1", port=self.base.port))
            self._stack = stack.pop_all()
        return self

    def __exit__(self, *exc) -> None:
        if self._stack is not None:
            self._stack.close()  # the bus and the base; the cameras belong to the run they were passed to
            self._stack = None


def _frame_intrinsics(camera) -> dict:
    """The calibration ``camera``'s emulated frames have: its own, or the pybullet world's pinhole
    of its angle of view at :data:`DEFAULT_FRAME` when it has none (a dry run without detection)."""
    if camera.intrinsics is None:
        return bullet_intrinsics(*DEFAULT_FRAME, camera.fov_rad)
    intr = camera.intrinsics.as_dict()
    if camera.intrinsics.width is None:  # the size centred on the principal point, as the robot's imaging assumes
        return {**intr, "width": int(np.ceil(2 * intr["cx"] + 1)), "height": int(np.ceil(2 * intr["cy"] + 1))}
    return intr


def _check_emulable(config: RobotConfig) -> None:
    mounts = [c.mount_m for c in config.cameras]
    for k, mount in enumerate(mounts):
        if mount in mounts[:k]:
            other = mounts.index(mount)
            raise ConfigError(f"cameras {config.cameras[other].name!r} and {config.cameras[k].name!r} are both at "
                              f"{list(mount)} m; the emulated robot's cameras need distinct positions",
                              file=config.file, key=f"camera[{k + 1}].mount_m")
    limit = np.rad2deg(_PAN_LIMIT_RAD)
    for key in ("gaze_min_deg", "gaze_max_deg"):
        value = getattr(config.servos, key)
        if abs(np.deg2rad(value)) > _PAN_LIMIT_RAD + 1e-9:
            raise ConfigError(f"must be within ±{limit:g}° for the emulated pans, got {value:g}",
                              file=config.file, key=f"servos.{key}")
