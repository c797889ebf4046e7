"""RobotWorld: the :class:`~gazefg.world.World` protocol on the robot's cameras, pans and base.

One step (period ``dt``, started when the previous period ended — on time, or late if its step overran
it or its odometry was waited for):

1. ``observe(gaze)`` — command the pans if the gaze changed (``apply`` already sent the next goals,
   so they mostly swing during the rest of the previous period), wait until they are settled and at
   rest (bounded), grab the three frames, read the pans again (a pan that moved during the grab is
   reported), detect markers with each camera's pan angle read at rest.
2. The loop updates the belief and decides; ``step_info()`` reports the step so far (a pure read:
   calling it or not changes nothing), its latency up to the decision included.
3. ``apply(control, gaze)`` — if the step is over its deadline, stop the base (a late command is
   stale) and report it; else send the base command as a lease that ends at the next step's deadline
   (late next step → the base's watchdog stops it). Send the next pan goals, wait out the period,
   and return the odometry measured over the period as the (v, ω) held for ``dt`` that the
   estimator's ``predict`` takes — the motion model's inverse, :func:`gazefg.models.control_between`,
   as the pybullet world's encoder odometry uses it.

Faults: a camera without a frame gives no observations for that step and is flagged; after
``max_camera_failures`` consecutive misses of one camera the run stops. An odometry gap (rosbridge
down) stops the base — or reports that the zero command could not be delivered, when the link is
down (then only the base's own command timeout stops it) — waits for reconnection up to
``reconnect_timeout_s``, and then returns the motion over the whole gap, never zero motion in its
place. Odometry that is merely late (a delayed message) is waited for up to ``odom_timeout_s`` more
before it counts as a gap, and counted (``odom_late``): a transient delay makes that period end late,
not a stop. A period that ends late does not make the next one late too: one slow step (a busy
machine) is one missed deadline, not a run of them while the loop catches up. A gaze beyond the servo
range is clamped and reported (once per camera and gaze). Every fatal fault is a
:class:`~gazefg.errors.DeviceError` naming the device; ``close`` stops the base first and closes every
device, whatever happened.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ..errors import DeviceError
from ..models import control_between
from ..rig import Rig
from ..types import Control, Observation
from ..world import Truth
from .devices import UNDELIVERED, Base, Cameras, Frame, OdomSample, PanServos, not_settled

__all__ = ["RobotWorld", "Detected", "Detector", "FaultReporter"]


@dataclass(frozen=True, eq=False)
class Detected:
    """What a detector made of one grab.

    Attributes:
        observations: for the estimator, robot frame.
        markers: one JSON-ready dict per decoded marker (camera, id, landmark, pixel centre, bearing, …).
        counts: JSON-ready notes on what else the images held, per camera name (codes located but
            not decoded, unknown payloads, rejected markers) and ``stereo_rejected`` pairs; empty
            when there is nothing to note.
        errors: camera name → the message of a detector call that failed (that image gave nothing).
    """

    observations: list[Observation]
    markers: list[dict] = field(default_factory=list)
    counts: dict = field(default_factory=dict)
    errors: dict[str, str] = field(default_factory=dict)


class Detector(Protocol):
    """Turns one grab into observations (robot frame) and a record of what was detected."""

    def __call__(self, frames: Sequence[Frame | None], pans_rad: np.ndarray) -> Detected:
        """``frames`` in rig order (``None`` where a camera gave nothing), ``pans_rad`` (C,) the measured
        pan angles, rad."""


#: ``report(device, message)``: where non-fatal faults and reported conditions go (the run log, the
#: terminal); a fatal fault is raised instead, as a :class:`~gazefg.errors.DeviceError`.
FaultReporter = Callable[[str, str], None]

#: A pan whose reading after the grab differs by more than this from the one before it moved during
#: the exposure, rad (about one servo unit).
_MOVED_RAD = float(np.deg2rad(0.1))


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

    Attributes:
        t: the current step.
        detected: what the detector made of the latest grab (its markers and counts go to the run log).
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
        self._report = report or (lambda device, message: None)
        self._on_frames = on_frames
        self._names = tuple(c.name for c in rig.cameras)
        self._failures = np.zeros(len(self._names), dtype=int)
        self._goal: np.ndarray | None = None
        self._clamps_reported: set[tuple[int, float]] = set()
        self._odom_ref: OdomSample | None = None
        self.odom_late = 0  # periods whose odometry came late but within the grace (a delayed message)
        self._step_start = time.monotonic()
        self.t = 0
        self._info: dict[str, float | int | str] = {}
        self.detected = Detected([])

    # --- the World protocol ------------------------------------------------------------------------
    def reset(self, seed: int) -> None:
        """Wait for the first odometry (the base is up), then start the first period now."""
        self._odom_ref = self._fresh_odometry(since=None)
        self._failures[:] = 0
        self.t = 0
        self._step_start = time.monotonic()

    def observe(self, gaze: np.ndarray) -> list[Observation]:
        goal = np.clip(gaze, self.pans.gaze_min_rad, self.pans.gaze_max_rad)
        if self._goal is None or not np.allclose(self._goal, goal):
            self._command_pans(gaze)
        tic = time.monotonic()
        reading, settled = self.pans.wait_settled()
        t_settle = time.monotonic() - tic
        if not settled:
            self._report("pans", f"{not_settled(reading)}; grabbing with the measured angles")
        tic = time.monotonic()
        frames = self.cameras.grab(self.camera_timeout_s)
        t_grab = time.monotonic() - tic
        moved = np.abs(self.pans.read().positions_rad - reading.positions_rad)
        for k in np.flatnonzero(moved > _MOVED_RAD):
            self._report(f"pan {self._names[k]}", f"moved {np.rad2deg(moved[k]):.2f}° during the grab; its "
                                                 "bearings use the angle read before it")
        self._check_frames(frames)
        tic = time.monotonic()
        if self._on_frames is not None:
            self._on_frames(frames)
        t_log = time.monotonic() - tic
        tic = time.monotonic()
        detected = self.detector(frames, reading.positions_rad)
        t_detect = time.monotonic() - tic
        for name, message in detected.errors.items():
            self._report(f"camera {name}", f"detector failed: {message}; no markers from it this step")
        info: dict[str, float | int | str] = {"t": self.t, "pans_settled": bool(settled),
                                              "pans_moved_deg": float(np.rad2deg(moved.max(initial=0.0)))}
        for k, name in enumerate(self._names):
            info[f"pan_{name}_deg"] = round(float(np.rad2deg(reading.positions_rad[k])), 3)
            info[f"frame_{name}_id"] = -1 if frames[k] is None else int(frames[k].frame_id)
            info[f"frame_{name}_stamp_s"] = float("nan") if frames[k] is None else float(frames[k].stamp_s)
        x, y, theta = self._odom_ref.pose
        # transient losses so far, retried or waited for (cumulative): the soak's and a post-mortem's counts
        info.update({"bus_retries": int(getattr(self.pans, "retried", 0)), "odom_late": self.odom_late,
                     "cmd_dropped": int(getattr(self.base, "dropped_commands", 0))})
        info.update({"n_markers": len(detected.markers), "odom_x_m": x, "odom_y_m": y, "odom_theta_rad": theta,
                     "t_settle_ms": 1e3 * t_settle, "t_grab_ms": 1e3 * t_grab, "t_log_ms": 1e3 * t_log,
                     "t_detect_ms": 1e3 * t_detect})
        self._info, self.detected = info, detected
        return detected.observations

    def apply(self, control: Control, gaze: np.ndarray) -> Control:
        period_end = self._step_start + self.dt
        latency = time.monotonic() - self._step_start
        if latency > self.deadline_s:  # do not start a command that is already stale
            stopped = self.base.stop()
            self._report("loop", f"step took {1e3 * latency:.0f} ms, over the {1e3 * self.deadline_s:.0f} ms deadline; "
                                + ("base stopped for this step" if stopped else UNDELIVERED))
        else:
            self.base.drive(control, until_s=period_end + self.deadline_s)
        self._command_pans(gaze)
        time.sleep(max(0.0, period_end - time.monotonic()))
        sample = self.base.odometry()
        if not self._fresh(sample):  # late, or a gap: wait a little before calling it a gap
            sample = self._wait_odometry(since=self._odom_ref, timeout_s=self.odom_timeout_s) or sample
            self.odom_late += self._fresh(sample)
        if not self._fresh(sample):
            stopped = self.base.stop()
            self._report("base", "odometry gap: no odometry for "
                                f"{'ever' if sample is None else f'{time.monotonic() - sample.received_s:.1f} s'}; "
                                + ("base stopped" if stopped else f"{UNDELIVERED}: only its own cmd_vel timeout "
                                   "stops it") + "; waiting for the link")
            sample = self._fresh_odometry(since=self._odom_ref)
            period_end = time.monotonic()  # the gap took time: the next period starts now
        odometry = control_between(self._odom_ref.pose, sample.pose, self.dt)
        self._odom_ref = sample
        # the next period starts when this one really ended: a late one is not carried into the next step
        self._step_start = max(period_end, time.monotonic())
        self.t += 1
        return odometry

    def truth(self) -> Truth | None:
        return None

    def step_info(self) -> dict[str, float | int | str]:
        """This step so far (a pure read), flat: ``t``; ``pan_<camera>_deg`` the pans read at rest,
        ``pans_settled``, ``pans_moved_deg`` (the largest change of a pan over the grab);
        ``frame_<camera>_id`` / ``frame_<camera>_stamp_s`` the frame used (−1 / NaN: none);
        ``n_markers`` decoded; ``odom_x_m, odom_y_m, odom_theta_rad`` the base's own odometry at
        the step's start; the transient losses so far (cumulative): ``bus_retries`` servo answers
        lost and asked for again, ``odom_late`` periods whose odometry came late, ``cmd_dropped``
        base commands not sent because the link was down at that instant; wall times
        ``t_settle_ms, t_grab_ms, t_log_ms, t_detect_ms``, and ``latency_ms`` from the period's
        start to now (the decision, when the loop asks) with ``deadline_miss`` whether that is over
        the deadline (``apply`` acts on its own reading)."""
        latency = time.monotonic() - self._step_start
        return {**self._info, "latency_ms": 1e3 * latency, "deadline_miss": latency > self.deadline_s}

    def close(self) -> None:
        """Stop the base first, then release pans and cameras; every device is closed even if one fails
        or an interrupt arrives meanwhile (re-raised once all are closed)."""
        devices = (("base", self.base), ("pans", self.pans), ("cameras", self.cameras))
        errors, interrupt = [], None
        for name, device in devices:
            try:
                device.close()
            except Exception as exc:  # keep closing the rest; the failures are raised at the end
                errors.append(f"{name}: {exc}")
            except BaseException as exc:  # Ctrl-C, SIGTERM, exit: still close the others first
                interrupt = interrupt or exc
        if interrupt is not None:
            raise interrupt
        if errors:
            raise DeviceError("while closing devices: " + "; ".join(errors))

    # --- internals ---------------------------------------------------------------------------------
    def _command_pans(self, gaze: np.ndarray) -> None:
        command = self.pans.command(gaze)
        self._goal = command.goal_rad
        for k in np.flatnonzero(command.clamped):
            key = (int(k), round(float(gaze[k]), 6))
            if key in self._clamps_reported:
                continue
            self._clamps_reported.add(key)
            low, high = np.rad2deg(self.pans.gaze_min_rad), np.rad2deg(self.pans.gaze_max_rad)
            self._report(f"pan {self._names[k]}", f"gaze {np.rad2deg(gaze[k]):.1f}° outside [{low:.0f}°, "
                                                 f"{high:.0f}°]: clamped to {np.rad2deg(command.goal_rad[k]):.1f}° "
                                                 "(reported once)")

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
            self._report(f"camera {self._names[k]}", message)

    def _fresh(self, sample: OdomSample | None) -> bool:
        """Whether ``sample`` arrived within ``odom_timeout_s`` of now."""
        return sample is not None and time.monotonic() - sample.received_s <= self.odom_timeout_s

    def _wait_odometry(self, since: OdomSample | None, timeout_s: float) -> OdomSample | None:
        """Odometry newer than ``since`` and fresh, waited for up to ``timeout_s``; ``None`` if none came."""
        deadline = time.monotonic() + timeout_s
        while True:
            sample = self.base.odometry()
            if sample is not None and (since is None or sample.received_s > since.received_s) and self._fresh(sample):
                return sample
            if time.monotonic() >= deadline:
                return None
            time.sleep(0.005)

    def _fresh_odometry(self, since: OdomSample | None) -> OdomSample:
        """Wait (bounded by ``reconnect_timeout_s``) for odometry newer than ``since`` and recent."""
        sample = self._wait_odometry(since, self.reconnect_timeout_s)
        if sample is None:
            where = getattr(self.base, "address", "the base")
            text = (f"base at {where}: no odometry for {self.reconnect_timeout_s:g} s "
                    f"({'connected' if self.base.connected else 'rosbridge connection lost'}); stopping")
            raise DeviceError(text)
        return sample
