"""The navigator: follow the believed path start → landmark 1 → landmark 2 → … at constant speed.

Steering is a discrete PID on the cross-track error of a look-ahead point on the robot's x axis
(a plain PD on it is stable: the look-ahead couples heading into the error). The path runs through
the *believed* landmark positions, re-read every step; the start point is carried along with the
odometry like a landmark without noise.
"""

from __future__ import annotations

import numpy as np

from .belief import Belief
from .errors import ConfigError
from .models import transition
from .types import Control

__all__ = ["Navigator"]


class Navigator:
    """Path follower over a landmark sequence.

    Args:
        n_landmarks: number of landmarks in the sequence.
        speed: constant forward speed v, m/s.
        switch_radius: switch to the next landmark when the believed distance to the current one is
            below this, m (the paper: 0.2).
        lookahead: distance of the look-ahead point ahead of the robot, m.
        kp, ki, kd: PID gains on the look-ahead cross-track error, rad/s per m (ki: per m·s, kd: per m/s).
        omega_max: turn-rate saturation, rad/s.
        dt: step length, s.

    Attributes:
        current: index of the landmark being driven to (stays at the last once done).
        done: True once the last landmark has been reached; the robot then stands still.
    """

    def __init__(self, n_landmarks: int, speed: float = 0.1, switch_radius: float = 0.2, lookahead: float = 0.3,
                 kp: float = 2.0, ki: float = 0.0, kd: float = 0.0, omega_max: float = 0.6, dt: float = 1.0):
        for key, value in (("speed", speed), ("switch_radius", switch_radius), ("lookahead", lookahead),
                           ("omega_max", omega_max), ("dt", dt)):
            if not np.isfinite(value) or value <= 0:
                raise ConfigError(f"must be a finite number > 0, got {value!r}", key=key)
        for key, value in (("kp", kp), ("ki", ki), ("kd", kd)):
            if not np.isfinite(value) or value < 0:
                raise ConfigError(f"must be a finite number >= 0, got {value!r}", key=key)
        self.n_landmarks = int(n_landmarks)
        self.speed, self.switch_radius, self.lookahead = float(speed), float(switch_radius), float(lookahead)
        self.kp, self.ki, self.kd, self.omega_max, self.dt = float(kp), float(ki), float(kd), float(omega_max), float(dt)
        self.current = 0
        self.done = False
        self._start = np.zeros(2)
        self._integral = 0.0
        self._last_error: float | None = None

    def control(self, belief: Belief) -> Control:
        """The control for this step, from the belief after this step's update; advances the target."""
        means, _ = belief.landmarks()
        if not self.done and np.hypot(*means[self.current]) < self.switch_radius:
            if self.current + 1 >= self.n_landmarks:
                self.done = True
            else:
                self.current += 1
                self._integral, self._last_error = 0.0, None
        if self.done:
            return Control(0.0, 0.0)
        anchor = self._start if self.current == 0 else means[self.current - 1]
        error = self.cross_track_error(anchor, means[self.current])
        self._integral += error * self.dt
        rate = 0.0 if self._last_error is None else (error - self._last_error) / self.dt
        self._last_error = error
        omega = -(self.kp * error + self.ki * self._integral + self.kd * rate)
        return Control(self.speed, float(np.clip(omega, -self.omega_max, self.omega_max)))

    def moved(self, odometry: Control, dt: float) -> None:
        """Carry the start point along with the robot's motion (robot frame)."""
        self._start = transition(self._start, odometry.v, odometry.omega, dt)

    def cross_track_error(self, anchor: np.ndarray, target: np.ndarray) -> float:
        """Signed offset (m, positive = left) of the look-ahead point from the path anchor → target.

        Once the robot is past the segment's end (or the segment is degenerate), the path is the
        line from the robot to the target instead: the same law then steers straight at it, and
        with full deflection if the target is behind.
        """
        look = np.array([self.lookahead, 0.0])
        segment = target - anchor
        length2 = float(segment @ segment)
        if length2 > 1e-12 and float(-anchor @ segment) / length2 < 1.0:
            u = segment / np.sqrt(length2)
            return float(u[0] * (look[1] - anchor[1]) - u[1] * (look[0] - anchor[0]))
        bearing = float(np.arctan2(target[1], target[0]))
        if abs(bearing) <= np.pi / 2:
            return -self.lookahead * np.sin(bearing)
        return -self.lookahead * (1.0 if bearing >= 0 else -1.0)
