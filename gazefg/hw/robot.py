"""RobotWorld: the :class:`~gazefg.world.World` protocol on the robot's cameras, pans and base.

One step (period ``dt``, started at the previous period's end):

1. ``observe(gaze)`` — command the pans if the gaze changed (``apply`` already sent the next goals,
   so they mostly swing during the rest of the previous period), wait until settled (bounded), grab
   the three frames, detect markers with each camera's measured pan angle.
2. The loop updates the belief and decides; ``step_info()`` is read then: the step's latency
   (grab + detect + estimate + decide) and whether it missed the deadline.
3. ``apply(control, gaze)`` — send the base command as a lease that ends at the next step's
   deadline (late next step → the base's watchdog stops it), send the next pan goals, wait out the
   period, and return the odometry measured over the period as the (v, ω) held for ``dt`` that the
   estimator's ``predict`` takes.

Faults: a camera without a frame gives no observations for that step and is flagged; after
``max_camera_failures`` consecutive misses of one camera the run stops. An odometry gap (rosbridge
down) stops the base, waits for reconnection up to ``reconnect_timeout_s``, and then returns the motion
over the whole gap, never zero motion in its place. A gaze beyond the servo range is clamped and
reported. Every fatal fault is a :class:`~gazefg.errors.DeviceError` naming the device; ``close``
stops the base first, whatever happened.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np

from ..errors import DeviceError
from ..models import wrap_angle
from ..rig import Rig
from ..types import Control, Observation
from ..world import Truth
from .devices import Base, Cameras, Frame, OdomSample, PanServos

__all__ = ["RobotWorld", "Detector", "FaultReporter", "odometry_control"]


class Detector(Protocol):
    """Turns one grab into observations (robot frame) and a record of what was detected."""

    def __call__(self, frames: Sequence[Frame | None], pans_rad: np.ndarray) -> tuple[list[Observation], list[dict]]:
        """``frames`` in rig order (``None`` where a camera gave nothing), ``pans_rad`` (C,) the measured
        pan angles, rad. Returns the observations and one JSON-ready dict per detected marker."""


#: ``report(device, message, fatal)``: where reported conditions go (the run log, the terminal).
FaultReporter = Callable[[str, str, bool], None]


def odometry_control(start: Sequence[float], end: Sequence[float], dt: float) -> Control:
    """The (v, ω) held for ``dt`` that moves odometry pose ``start`` to ``end`` (x, y, θ; m, rad).

    The motion model moves forward along the old heading and then turns; a real base drives an arc.
    ``v·dt`` is the chord length (signed by whether it went forwards), ``ω·dt`` the heading change.
    """
    dx, dy = end[0] - start[0], end[1] - start[1]
    c, s = math.cos(start[2]), math.sin(start[2])
    forward = c * dx + s * dy
    distance = math.copysign(math.hypot(dx, dy), forward)
    return Control(distance / dt, float(wrap_angle(end[2] - start[2])) / dt)


class RobotWorld:
    """The robot as a :class:`~gazefg.world.World`.

    Args:
        cameras, pans, base: the devices (see :mod:`gazefg.hw.devices`); the world owns and closes them.
        rig: cameras and modes (names used in reports).
        detector: frames + measured pans → observations.
        dt: period, s; deadline_s: latency bound of a step (≤ dt), s.
        camera_timeout_s: how long a grab waits for each frame, s.
        max_camera_failures: consecutive missing frames of one camera that stop the run.
        odom_timeout_s: odometry older than this at a period's end is a gap, s.
        reconnect_timeout_s: how long a gap may last before the run stops, s.
        report: receives every non-fatal fault and reported condition (a fatal one is raised as a
            :class:`~gazefg.errors.DeviceError` for the caller to record).
        on_frames: sees every grab (the run log records the images).
    """

    def __init__(self, cameras: Cameras, pans: PanServos, base: Base, rig: Rig, detector: Detector, dt: float = 1.0,
                 deadline_s: float | None = None, camera_timeout_s: float = 0.5, max_camera_failures: int = 5,
                 odom_timeout_s: float = 0.5, reconnect_timeout_s: float = 10.0,
                 report: FaultReporter | None = None, on_frames: Callable[[list[Frame | None]], None] | None = None):
        self.cameras, self.pans, self.base, self.rig, self.detector = cameras, pans, base, rig, detector
        self.dt = float(dt)
        self.deadline_s = self.dt if deadline_s is None else float(deadline_s)
        self.camera_timeout_s, self.max_camera_failures = float(camera_timeout_s), int(max_camera_failures)
        self.odom_timeout_s, self.reconnect_timeout_s = float(odom_timeout_s), float(reconnect_timeout_s)
        self._report = report or (lambda device, message, fatal: None)
        self._on_frames = on_frames
        self._names = tuple(c.name for c in rig.cameras)
        self._failures = np.zeros(len(self._names), dtype=int)
        self._goal: np.ndarray | None = None
        self._odom_ref: OdomSample | None = None
        self._step_start = time.monotonic()
        self._t = 0
        self._info: dict = {}

    # --- the World protocol ------------------------------------------------------------------------
    def reset(self, seed: int) -> None:
        """Wait for the first odometry (the base is up), then start the first period now."""
        self._odom_ref = self._fresh_odometry(since=None)
        self._failures[:] = 0
        self._t = 0
        self._step_start = time.monotonic()

    def observe(self, gaze: np.ndarray) -> list[Observation]:
        self._info = {"t": self._t, "faults": []}
        if self._goal is None or not np.allclose(self._goal, np.clip(gaze, self.pans.gaze_min_rad, self.pans.gaze_max_rad)):
            self._command_pans(gaze)
        reading, settled = self.pans.wait_settled()
        if not settled:
            off = np.rad2deg(np.abs(reading.positions_rad - reading.goal_rad))
            self._fault("pans", f"not settled in time (off by {', '.join(f'{v:.1f}°' for v in off)}); "
                                "grabbing with the measured angles")
        tic = time.monotonic()
        frames = self.cameras.grab(self.camera_timeout_s)
        t_grab = time.monotonic() - tic
        self._check_frames(frames)
        if self._on_frames is not None:
            self._on_frames(frames)
        tic = time.monotonic()
        observations, detections = self.detector(frames, reading.positions_rad)
        self._info.update({
            "pans_deg": np.rad2deg(reading.positions_rad).round(2).tolist(), "pans_settled": bool(settled),
            "frames": {self._names[k]: None if f is None else {"frame_id": f.frame_id, "stamp_s": f.stamp_s}
                       for k, f in enumerate(frames)},
            "detections": detections, "t_grab_ms": 1e3 * t_grab, "t_detect_ms": 1e3 * (time.monotonic() - tic),
        })
        return observations

    def apply(self, control: Control, gaze: np.ndarray) -> Control:
        period_end = self._step_start + self.dt
        if self._info.get("deadline_miss"):
            self.base.stop()  # the step is late: do not start a command that is already stale
        else:
            self.base.drive(control, until_s=period_end + self.deadline_s)
        self._command_pans(gaze)
        time.sleep(max(0.0, period_end - time.monotonic()))
        sample = self.base.odometry()
        if sample is None or time.monotonic() - sample.received_s > self.odom_timeout_s:
            self.base.stop()
            self._fault("base", "odometry gap: no odometry for "
                                f"{'ever' if sample is None else f'{time.monotonic() - sample.received_s:.1f} s'}; "
                                "base stopped, waiting for the link")
            sample = self._fresh_odometry(since=self._odom_ref)
            period_end = time.monotonic()  # the gap took time: the next period starts now
        odometry = odometry_control(self._odom_ref.pose, sample.pose, self.dt)
        self._odom_ref = sample
        self._step_start = period_end
        self._t += 1
        return odometry

    def truth(self) -> Truth | None:
        return None

    def step_info(self) -> dict:
        latency = time.monotonic() - self._step_start
        self._info["latency_ms"] = 1e3 * latency
        self._info["deadline_miss"] = latency > self.deadline_s
        if self._info["deadline_miss"]:
            self._fault("loop", f"step took {1e3 * latency:.0f} ms, over the {1e3 * self.deadline_s:.0f} ms deadline; "
                                "base stopped for this step")
        return self._info

    def close(self) -> None:
        """Stop the base first, then release pans and cameras; every device is closed even if one fails."""
        devices = (("base", self.base), ("pans", self.pans), ("cameras", self.cameras))
        errors = []
        for name, device in devices:
            try:
                device.close()
            except Exception as exc:  # keep closing the rest; the first failure is raised at the end
                errors.append(f"{name}: {exc}")
        if errors:
            raise DeviceError("while closing devices: " + "; ".join(errors))

    # --- internals ---------------------------------------------------------------------------------
    def _fault(self, device: str, message: str, fatal: bool = False) -> None:
        self._info.setdefault("faults", []).append(f"{device}: {message}")
        self._report(device, message, fatal)

    def _command_pans(self, gaze: np.ndarray) -> None:
        command = self.pans.command(gaze)
        self._goal = command.goal_rad
        for k in np.flatnonzero(command.clamped):
            self._fault(f"pan {self._names[k]}",
                        f"gaze {np.rad2deg(gaze[k]):.1f}° outside [{np.rad2deg(self.pans.gaze_min_rad):.0f}°, "
                        f"{np.rad2deg(self.pans.gaze_max_rad):.0f}°]: clamped to {np.rad2deg(command.goal_rad[k]):.1f}°")

    def _check_frames(self, frames: list[Frame | None]) -> None:
        for k, frame in enumerate(frames):
            if frame is not None:
                self._failures[k] = 0
                continue
            self._failures[k] += 1
            message = (f"no frame within {self.camera_timeout_s:g} s "
                       f"({self._failures[k]} in a row); no observations from it this step")
            if self._failures[k] >= self.max_camera_failures:
                text = f"camera {self._names[k]}: {self._failures[k]} consecutive frames missing; stopping the robot"
                raise DeviceError(text)
            self._fault(f"camera {self._names[k]}", message)

    def _fresh_odometry(self, since: OdomSample | None) -> OdomSample:
        """Wait (bounded by ``reconnect_timeout_s``) for odometry newer than ``since`` and recent."""
        deadline = time.monotonic() + self.reconnect_timeout_s
        while True:
            sample = self.base.odometry()
            now = time.monotonic()
            if sample is not None and (since is None or sample.received_s > since.received_s) \
                    and now - sample.received_s <= self.odom_timeout_s:
                return sample
            if now >= deadline:
                where = getattr(self.base, "address", "the base")
                text = (f"base at {where}: no odometry for {self.reconnect_timeout_s:g} s "
                        f"({'connected' if self.base.connected else 'rosbridge connection lost'}); stopping")
                raise DeviceError(text)
            time.sleep(0.02)
