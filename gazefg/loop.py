"""One episode: the loop of docs/architecture.md connecting a world, a belief, a navigator and a policy.

:class:`Stepper` is the loop itself, advanced one step at a time by whoever decides the gaze:
:func:`run_episode` asks a :class:`~gazefg.policy.Policy`, the Gymnasium environment
(:mod:`gazefg.envs`) asks its agent. One implementation, so both play the same episode for a seed.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .belief import Belief
from .models import pose_step, to_robot_frame
from .navigation import Navigator
from .policy import Decision, Policy
from .rig import Look, Rig
from .types import Control, Observation
from .world import World

__all__ = ["StepRecord", "Stepper", "run_episode", "policy_rng"]


@dataclass(frozen=True, eq=False)
class StepRecord:
    """What happened at step ``t`` (belief and poses at time t, after the observation, before moving).

    Attributes:
        t: step index (time ``t·dt``).
        observed_mode: the mode the cameras were in when this step's observation was taken (``None``:
            a gaze that is no mode).
        seen: indices of the landmarks observed at this step.
        n_obs: number of observations (stereo pairs count one each).
        means, covs: the belief, robot frame, (N, 2) m and (N, 2, 2) m².
        entropy: differential entropy of the belief, nats.
        current: the landmark being driven to; ``done``: the last one has been reached.
        control: the commanded (v, ω); decision: the policy's choice for the next step.
        odom_pose: dead-reckoned world pose from the odometry the belief was predicted with.
        true_pose, true_landmarks_robot, visited: ground truth where the world has it (else None).
        t_estimate_ms, t_decide_ms: CPU time of the estimator's work (update, reading the belief and
            its entropy, predict), and of the decision (the process's CPU time: on a shared machine
            wall time mostly measures the other users).
        info: the world's per-step diagnostics.
        observed_gaze, gaze: the pan angles (C,), rad, of the observation and of the decision.
    """

    t: int
    observed_mode: str | None
    seen: tuple[int, ...]
    n_obs: int
    means: np.ndarray
    covs: np.ndarray
    entropy: float
    current: int
    done: bool
    control: tuple[float, float]
    decision: Decision
    odom_pose: np.ndarray
    true_pose: np.ndarray | None
    true_landmarks_robot: np.ndarray | None
    visited: np.ndarray | None
    t_estimate_ms: float
    t_decide_ms: float
    info: dict = field(default_factory=dict)
    observed_gaze: np.ndarray | None = None
    gaze: np.ndarray | None = None


def policy_rng(seed: int) -> np.random.Generator:
    """The policy's random generator for a run seed (a stream separate from the world's)."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), 1]))


class Stepper:
    """One episode of the loop, advanced by the caller's decisions.

    Each step is two halves: :meth:`sense` (observe with the gaze chosen last step → update → read
    the belief → the navigator's control), then the caller decides on the belief and :attr:`control`,
    then :meth:`act` (the world drives with the control and pans to the decision → predict with the
    odometry → the step's record). The world is reset to ``seed`` on construction; the belief and the
    navigator must be fresh (at the scenario's prior and start).

    Args:
        world, belief, navigator, rig: the parts of the run.
        seed: the world's seed for this episode.
        dt: step length, s.
        initial_mode: the mode the cameras are in for the first observation.

    Attributes:
        t: index of the step being played (the number of records so far).
        mode: the mode the cameras are in now (``None``: a gaze that is no mode).
        gaze: the cameras' pan angles now, (C,), rad (what the next :meth:`sense` observes with).
        control: the navigator's control for this step, set by :meth:`sense`.
        observations: what this step's :meth:`sense` observed.
    """

    def __init__(self, world: World, belief: Belief, navigator: Navigator, rig: Rig, seed: int,
                 dt: float = 1.0, initial_mode: str = "a"):
        rig.mode_index(initial_mode)
        self.world, self.belief, self.navigator, self.rig = world, belief, navigator, rig
        self.dt = float(dt)
        world.reset(seed)
        truth = world.truth()
        self._odom_pose = np.array(truth.pose if truth is not None else np.zeros(3), dtype=float)
        self.t = 0
        self.mode: str | None = initial_mode
        self.gaze = rig.gaze(initial_mode)
        self.control: Control | None = None
        self.observations: list[Observation] = []
        self._sensed: tuple | None = None  # (means, covs, entropy, t_update) of this step, once sensed

    @property
    def sensed(self) -> bool:
        """Whether this step's :meth:`sense` has run (and :meth:`act` is due)."""
        return self._sensed is not None

    @property
    def odom_pose(self) -> np.ndarray:
        """The dead-reckoned world pose (x, y, θ) now, from the odometry the belief was predicted with."""
        return self._odom_pose.copy()

    @property
    def entropy(self) -> float:
        """The belief's entropy as this step's :meth:`sense` read it, nats."""
        if self._sensed is None:
            raise RuntimeError("entropy before sense()")
        return self._sensed[2]

    def landmarks(self) -> tuple[np.ndarray, np.ndarray]:
        """The belief's means (N, 2), m, and covariances (N, 2, 2), m², robot frame, as this step's
        :meth:`sense` read them (after the update)."""
        if self._sensed is None:
            raise RuntimeError("landmarks() before sense()")
        return self._sensed[0], self._sensed[1]

    def sense(self) -> Control:
        """Observe with :attr:`mode`, update the belief (with the observations and the look they were
        taken with, :class:`~gazefg.rig.Look`), and return the navigator's control for this
        step (also :attr:`control`); the navigator advances its target here."""
        if self._sensed is not None:
            raise RuntimeError("sense() twice in one step: act() first")
        gaze = self.gaze
        observations = self.world.observe(gaze)
        tic = time.process_time()
        look = Look(self.rig, gaze, self.mode)
        self.belief.update(observations, look)
        means, covs = self.belief.landmarks()  # inside the timing: estimators may defer work until read
        entropy = self.belief.entropy()
        t_update = time.process_time() - tic
        self.observations = observations
        self.control = self.navigator.control(self.belief, observations, look)
        self._sensed = (means, covs, entropy, t_update)
        return self.control

    def act(self, decision: Decision, t_decide_ms: float = float("nan")) -> StepRecord:
        """Drive this step with :attr:`control`, pan to ``decision``'s gaze (its mode's, or its
        :attr:`~gazefg.policy.Decision.gaze`, which the rig must accept: :meth:`~gazefg.rig.Rig.check_gaze`),
        predict, and return the step's record (``t_decide_ms``: the CPU time the caller spent
        deciding, for the record)."""
        if self._sensed is None:
            raise RuntimeError("act() before sense(): this step has not observed yet")
        gaze = self.rig.gaze(decision.mode) if decision.gaze is None else self.rig.check_gaze(decision.gaze)
        means, covs, entropy, t_update = self._sensed
        control, navigator, observations = self.control, self.navigator, self.observations
        truth = self.world.truth()
        info = self.world.step_info()
        odometry = self.world.apply(control, gaze)
        tic = time.process_time()
        self.belief.predict(odometry, self.dt)
        t_predict = time.process_time() - tic
        navigator.moved(odometry, self.dt)
        record = StepRecord(
            t=self.t,
            observed_mode=self.mode,
            seen=tuple(sorted({o.landmark for o in observations})),
            n_obs=len(observations),
            means=means,
            covs=covs,
            entropy=entropy,
            current=navigator.current,
            done=navigator.done,
            control=(control.v, control.omega),
            decision=decision,
            odom_pose=self._odom_pose.copy(),
            true_pose=None if truth is None else truth.pose,
            true_landmarks_robot=None if truth is None else to_robot_frame(truth.landmarks, truth.pose),
            visited=None if truth is None else truth.visited,
            t_estimate_ms=1e3 * (t_update + t_predict),
            t_decide_ms=t_decide_ms,
            info=info,
            observed_gaze=self.gaze,
            gaze=gaze,
        )
        self._odom_pose = pose_step(self._odom_pose, odometry.v, odometry.omega, self.dt)
        self.mode, self.gaze = decision.mode, gaze
        self.t += 1
        self._sensed = None
        return record


def run_episode(
    world: World,
    belief: Belief,
    policy: Policy,
    navigator: Navigator,
    rig: Rig,
    steps: int,
    seed: int,
    dt: float = 1.0,
    initial_mode: str = "a",
    on_step: Callable[[StepRecord], None] | None = None,
) -> list[StepRecord]:
    """Run ``steps`` steps of a :class:`Stepper` with ``policy`` deciding; one record per step.

    Each step: observe with the mode chosen last step → update (with the observations and where the
    cameras looked) → navigator control → policy choice
    (on the belief predicted with that control) → the world drives and pans → predict with the
    odometry. ``on_step`` sees each record as soon as it exists (a log, a progress display).
    """
    stepper = Stepper(world, belief, navigator, rig, seed, dt, initial_mode)
    policy.reset(policy_rng(seed))
    records: list[StepRecord] = []
    for _ in range(steps):
        control = stepper.sense()
        tic = time.process_time()
        decision = policy.choose(belief, control, navigator.current, navigator)
        t_decide = time.process_time() - tic
        record = stepper.act(decision, 1e3 * t_decide)
        records.append(record)
        if on_step is not None:
            on_step(record)
    return records
