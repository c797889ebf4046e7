"""The navigator: follow the believed path start → landmark 1 → landmark 2 → … at constant speed.

Steering is a discrete PID on the cross-track error of a look-ahead point on the robot's x axis
(a plain PD on it is stable: the look-ahead couples heading into the error). The path runs through
the *believed* landmark positions, re-read every step; the start point is carried along with the
odometry like a landmark without noise.

Two rules decide where the robot drives and when a landmark counts as reached. The paper's
(``target = "mean"``, ``reach = "mean"``): drive to the belief's mean, and switch to the next
landmark when the mean is within ``switch_radius``. For a belief that need not be one Gaussian — split
in two by a look that missed ("left or right of where I looked"), or spread along an arc by the
heading drift, whose mean falls near the robot though no particle does — a search-aware pair:

- ``target = "peak"``: drive to the densest point of the belief (a kernel density over its weighted
  points, :meth:`~gazefg.belief.Belief.weighted_points`, maximised over the points and refined by
  mean shift), i.e. to where a detection is most likely;
- ``reach = "mass"``: the landmark is reached when at least ``reach_probability`` of its belief lies
  within ``switch_radius`` of the robot *and* it was detected within the last ``reach_memory``
  steps — a landmark never seen is never reached because its mean is close. With
  ``reach_counts = "looks"`` those steps are only the ones whose look could have detected it (the
  belief gives the look a detection chance of at least :data:`DETECTABLE`): a real detector reads no
  code closer than its near limit, so a landmark the robot stands on is not "unseen for many steps".

``give_up_steps`` (off by default) moves on from a landmark that has been the target that many steps
without one detection: a defined end to a search that fails, so the rest of the course is still driven.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Annotated

import numpy as np

from ._fastpath import shallow_copy
from .belief import Belief
from .models import transition
from .rig import Look
from .schema import Check, Count, Positive, checked, one_of, section_of
from .types import Control, Observation

__all__ = ["Navigator", "NavigationConfig", "MAX_SPEED", "MAX_TURN_RATE", "DETECTABLE"]


#: The fastest forward speed a config may ask for, m/s (a mobile robot among landmarks, not a car).
MAX_SPEED = 10.0
#: The fastest turn rate a config may allow, rad/s.
MAX_TURN_RATE = 100.0
#: With ``reach_counts = "looks"``: a step counts towards ``reach_memory`` when the belief gives its look at
#: least this chance of detecting the landmark.
DETECTABLE = 0.5
_Distance = Annotated[float, Check(gt=0, le=100, unit="m")]
_Gain = Annotated[float, Check(ge=0, le=1000)]


@checked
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
        target: ``"mean"`` (the paper) or ``"peak"``: where on the belief the robot drives to.
        reach: ``"mean"`` (the paper) or ``"mass"``: when a landmark counts as reached (module docstring).
        reach_probability: with ``reach = "mass"``, the share of the belief that must lie within
            ``switch_radius``, in (0, 1].
        reach_memory: with ``reach = "mass"``, the landmark must have been detected within this many
            steps (≥ 1).
        reach_counts: what ``reach_memory`` counts: ``"steps"`` (every step) or ``"looks"`` (only the
            steps whose look could have detected the landmark: module docstring); ``"looks"`` needs
            the step's look passed to :meth:`control`.
        give_up_steps: move on from a landmark after this many steps as the target without a
            detection of it (≥ 1); ``None``: never (the paper).
        steer: ``"path"`` (the paper: follow the segment from the previous landmark to the target)
            or ``"pursuit"`` (steer straight at the target — a robot that has searched away from the
            path does not circle back to it first).

    Attributes:
        current: index of the landmark being driven to (stays at the last once done).
        done: True once the last landmark has been reached; the robot then stands still.
        given_up: indices of the landmarks left by ``give_up_steps``.
    """

    def __init__(self, n_landmarks: int, speed: Annotated[float, Check(gt=0, le=MAX_SPEED, unit="m/s")] = 0.1,
                 switch_radius: _Distance = 0.2, lookahead: _Distance = 0.3, kp: _Gain = 2.0, ki: _Gain = 0.0,
                 kd: _Gain = 0.0, omega_max: Annotated[float, Check(gt=0, le=MAX_TURN_RATE, unit="rad/s")] = 0.6,
                 dt: Positive = 1.0, target: Annotated[str, one_of("mean", "peak")] = "mean",
                 reach: Annotated[str, one_of("mean", "mass")] = "mean",
                 reach_probability: Annotated[float, Check(gt=0, le=1)] = 0.5, reach_memory: Count = 10,
                 give_up_steps: Count | None = None, steer: Annotated[str, one_of("path", "pursuit")] = "path",
                 reach_counts: Annotated[str, one_of("steps", "looks")] = "steps"):
        self.target, self.reach, self.steer, self.reach_counts = target, reach, steer, reach_counts
        self.reach_probability, self.reach_memory = float(reach_probability), int(reach_memory)
        self.give_up_steps = None if give_up_steps is None else int(give_up_steps)
        self.given_up: list[int] = []
        self._since_seen = np.full(int(n_landmarks), np.inf)  # steps since each landmark was last detected
        self._looks_since_seen = np.full(int(n_landmarks), np.inf)  # of those, the ones that could detect it
        self._as_target = 0  # steps the current landmark has been the target
        self.n_landmarks = int(n_landmarks)
        self.speed, self.switch_radius, self.lookahead = float(speed), float(switch_radius), float(lookahead)
        self.kp, self.ki, self.kd = float(kp), float(ki), float(kd)
        self.omega_max, self.dt = float(omega_max), float(dt)
        self.current = 0
        self.done = False
        self._start = np.zeros(2)
        self._integral = 0.0
        self._last_error: float | None = None

    def control(self, belief: Belief, observations: Sequence[Observation] = (), look: Look | None = None) -> Control:
        """The control for this step, from the belief after this step's update, the step's
        ``observations`` (what was detected) and its ``look`` (where the cameras pointed; read only with
        ``reach_counts = "looks"``); advances the target."""
        self._since_seen += 1.0
        if self.reach_counts == "looks":
            if look is None:
                raise ValueError('reach_counts = "looks" needs the step\'s look')
            points, weights = belief.weighted_points(range(self.n_landmarks))
            chance = np.einsum("lp,lp->l", weights, 1.0 - look.miss_probability(points))
            self._looks_since_seen += chance >= DETECTABLE
        seen = [o.landmark for o in observations]
        self._since_seen[seen] = 0.0
        self._looks_since_seen[seen] = 0.0
        means, _ = belief.landmarks()
        if not self.done and self._reached(belief, means):
            self._advance()
        elif not self.done and self.give_up_steps is not None and self._as_target >= self.give_up_steps \
                and self._since_seen[self.current] > self._as_target:
            self.given_up.append(self.current)
            self._advance()
        if self.done:
            return Control(0.0, 0.0)
        self._as_target += 1
        goal = means[self.current] if self.target == "mean" else self.peak(belief, self.current)
        anchor = goal if self.steer == "pursuit" else self._start if self.current == 0 else means[self.current - 1]
        error = self.cross_track_error(anchor, goal)  # a degenerate segment: steer straight at the goal
        self._integral += error * self.dt
        rate = 0.0 if self._last_error is None else (error - self._last_error) / self.dt
        self._last_error = error
        omega = -(self.kp * error + self.ki * self._integral + self.kd * rate)
        return Control(self.speed, float(np.clip(omega, -self.omega_max, self.omega_max)))

    def _reached(self, belief: Belief, means: np.ndarray) -> bool:
        if self.reach == "mean":
            return bool(np.hypot(*means[self.current]) < self.switch_radius)
        memory = self._since_seen if self.reach_counts == "steps" else self._looks_since_seen
        if memory[self.current] >= self.reach_memory:
            return False
        points, weights = belief.weighted_points([self.current])
        near = np.hypot(points[0, :, 0], points[0, :, 1]) < self.switch_radius
        return float(weights[0] @ near) >= self.reach_probability

    def _advance(self) -> None:
        if self.current + 1 >= self.n_landmarks:
            self.done = True
        else:
            self.current += 1
            self._integral, self._last_error = 0.0, None
            self._as_target = 0

    def copy(self) -> Navigator:
        """An independent copy (a planner's what-if: driving the copy never moves this one)."""
        new = shallow_copy(self)
        new._start, new._since_seen, new.given_up = self._start.copy(), self._since_seen.copy(), list(self.given_up)
        new._looks_since_seen = self._looks_since_seen.copy()
        return new

    @staticmethod
    def peak(belief: Belief, landmark: int) -> np.ndarray:
        """The densest point of a landmark's belief, robot frame (2,), m: of (at most) 64 of its
        weighted points spread over the set, the one of highest kernel density (a Gaussian kernel of
        Silverman's bandwidth for the set's spread), then three mean-shift steps from it. For a
        Gaussian belief it is close to the mean."""
        points, weights = belief.weighted_points([landmark])
        x, w = points[0], weights[0]
        mean = w @ x
        spread = float(np.sqrt(max(w @ np.sum((x - mean) ** 2, axis=1) / 2.0, 1e-12)))
        n_eff = 1.0 / float(w @ w)
        h2 = (max(spread * n_eff ** (-1.0 / 6.0), 0.02)) ** 2
        candidates = x[:: max(1, len(x) // 64)]
        d2 = np.sum((candidates[:, None, :] - x[None, :, :]) ** 2, axis=-1)
        best = candidates[int(np.argmax(np.exp(-0.5 * d2 / h2) @ w))]
        for _ in range(3):
            k = w * np.exp(-0.5 * np.sum((x - best) ** 2, axis=1) / h2)
            best = k @ x / k.sum()
        return best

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


#: ``[navigation]`` of a study config, ``[navigator]`` of a robot config: the navigator's keywords
#: (its constructor declares their types, defaults and bounds).
NavigationConfig = section_of(Navigator, "NavigationConfig", context=("n_landmarks", "dt"),
                              doc="``[navigation]``: the path follower's settings (see :class:`Navigator`).")
