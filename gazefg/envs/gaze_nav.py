"""``gazefg/GazeNav-v0``: choosing the gaze of the robot's cameras as a Gymnasium environment.

The environment is a study's run played one decision at a time: it builds the rig, world, belief and
navigator from a study config exactly as a study does (:class:`~gazefg.config.StudyConfig`), and
advances the one loop implementation, :class:`~gazefg.loop.Stepper`. The agent replaces the gaze
policy; the navigator still drives. So ``reset(seed=s)`` followed by the ``active`` policy's choices
(:class:`~gazefg.envs.PolicyAgent`) plays the same episode as ``gazefg run CONFIG --seed s``.

Spaces, rewards and info are documented on :class:`GazeNavEnv` (and in ``docs/gym.md``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import gymnasium
import numpy as np
from gymnasium import spaces

from .._fastpath import entropies
from ..config import StepCount, StudyConfig, load_config
from ..errors import ConfigError
from ..loop import Stepper, StepRecord
from ..policy import ActivePolicy, Decision, Samples, Weight
from ..registry import did_you_mean
from ..schema import Check, checked

__all__ = ["GazeNavEnv", "REWARDS"]

#: The reward options (see :class:`GazeNavEnv`).
REWARDS = ("information", "visits", "expected")

#: the ``reward`` option: one of :data:`REWARDS`
Reward = Annotated[str, Check(rule=lambda v: None if v in REWARDS else
                              f"unknown reward {v!r}{did_you_mean(v, REWARDS)}; allowed: {', '.join(REWARDS)}")]
#: the pan travel that costs one ζ with continuous gaze, degrees
TravelDeg = Annotated[float, Check(gt=0, le=360, unit="degrees")]
#: ``render_mode``: None or "rgb_array"
RenderMode = Annotated[str | None, Check(rule=lambda v: None if v == "rgb_array" else "must be None or 'rgb_array'")]

_F32 = np.float32
#: bound of the observation's boxes (m, m², m/s, rad/s): finite, far beyond any belief or control
BOUND = 1e3


def _entropies(covs: np.ndarray, landmarks: list[int]) -> list[float]:
    """Entropy of the 2-D Gaussians ``covs[landmarks]`` (covs (N, 2, 2), m²), nats."""
    blocks = covs.reshape(-1, 4).tolist()
    return entropies(blocks[j] for j in landmarks)


@checked
class GazeNavEnv(gymnasium.Env):
    """The gaze of the robot's cameras, chosen once per step while the navigator drives.

    Each ``step(action)``: the robot drives one step with the navigator's control and the cameras pan
    to ``action``; the belief is predicted with the odometry; then the cameras observe in their new
    gaze, the belief is updated, and the navigator computes the next control — the observation
    returned describes that state, on which the next action is chosen (the loop of
    :class:`~gazefg.loop.Stepper`).

    Action space: ``Discrete(M)``, the index of a gaze mode in the rig's order (the paper's rig: a–f);
    with a rig of continuous gaze (``[rig] gaze = "continuous"``) ``Box(-1, 1, (C,))``, the pan angle
    of every camera scaled linearly from the pan limits to [−1, 1] (:meth:`gaze_of`,
    :meth:`action_of`; an action outside is clipped, and every angle is put on the rig's resolution).

    Observation space (``Dict``; ``float32``; robot frame, m and m²; boxes bounded by
    ±:data:`BOUND`, a covariance's diagonal by [0, BOUND]):

    - ``current_mean`` (2,), ``current_cov`` (2, 2): the belief about the landmark being driven to;
    - ``next_mean`` (2,), ``next_cov`` (2, 2): about the one after it (after the last landmark: a
      copy of the current one's);
    - ``landmark``: ``Discrete(N)``, the index (0-based) of the landmark being driven to;
    - ``gaze``: ``Discrete(M)``, the mode the cameras are in (the previous action; at reset the
      config's ``initial_mode``) — with continuous gaze ``Box(C)``, their pan angles, rad;
    - ``control`` (2,): the control (v m/s, ω rad/s) the next step will be driven with.

    Rewards (``reward=``), each minus ``zeta`` per mode switch (with continuous gaze: per
    ``travel_deg`` of pan travel summed over the cameras) and ``wear_per_deg`` per degree of pan
    travel (the ``expected`` reward has its switching cost inside):

    - ``"information"``: the realised information of the step's observation, ``γ·ΔH_cur + ξ·ΔH_next``
      — the entropy (nats) of the current and next landmark's belief before the update minus after
      it (the landmarks as of the decision);
    - ``"visits"``: +1 for every landmark the true robot comes within the world's visit radius of for
      the first time (needs a world with ground truth);
    - ``"expected"``: the paper's expected reward of the action, ``γ·I_cur + ξ·I_next − ζ·[switch]``,
      the Monte-Carlo MI the ``active`` policy maximises (``samples`` draws, from a stream of its own).

    ``terminated`` once the navigator has reached the last landmark (``terminate_at_goal=False``:
    never, the episode then lasts the step limit, as a study's runs do); ``truncated`` at the step
    limit. ``info``: ``t`` (steps played), ``seed`` (the world's seed of the episode), ``mode`` (the
    cameras' mode name), ``entropy`` (of the whole belief, nats) and, in a world with ground truth,
    ``true_pose`` (3,), ``true_landmarks`` (N, 2) world frame and ``visited`` (N,) bool — for
    evaluation, not for the agent. :attr:`records` holds the episode's
    :class:`~gazefg.loop.StepRecord` s (the rows a study writes).

    Args:
        config: a study config (file path or :class:`~gazefg.config.StudyConfig`).
        scenario, estimator, world: which of the config's scenarios (default: its first), which
            registered estimator (default: the config's first), which registered world (default: the
            config's ``[study] world``); parameters from the config's tables.
        steps: the step limit (default: the config's ``[study] steps``).
        reward: one of :data:`REWARDS`.
        gamma, xi: weights of the current and next landmark's information (``information`` and
            ``expected`` rewards); ``zeta``: cost of a mode switch, nats; ``wear_per_deg``: cost per
            degree of pan travel.
        samples: K, Monte-Carlo draws per landmark and mode of the ``expected`` reward.
        travel_deg: with continuous gaze, the pan travel that costs one ``zeta``, degrees.
        terminate_at_goal: end the episode once the last landmark is reached.
        render_mode: ``None`` or ``"rgb_array"`` (a top-down view, :mod:`gazefg.envs.render`).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, config: str | Path | StudyConfig, scenario: str | None = None, estimator: str | None = None,
                 world: str | None = None, steps: StepCount | None = None, reward: Reward = "information",
                 gamma: Weight = 0.7, xi: Weight = 0.3, zeta: Weight = 0.01, wear_per_deg: Weight = 0.0,
                 samples: Samples = 10, travel_deg: TravelDeg = 40.0, terminate_at_goal: bool = True,
                 render_mode: RenderMode = None):
        self.config = config if isinstance(config, StudyConfig) else load_config(config)
        self.scenario = self.config.scenarios[0] if scenario is None else self.config.scenario(scenario)
        self.estimator = estimator or self.config.study.estimators[0]
        from ..estimators import ESTIMATORS

        try:
            ESTIMATORS.cls(self.estimator)
        except ConfigError as exc:
            raise ConfigError(f"estimator: {exc.message}") from None
        self.travel_rad = math.radians(travel_deg)
        self.steps = self.config.study.steps if steps is None else steps
        self.reward_kind = reward
        self.gamma, self.xi, self.zeta, self.wear_per_deg = float(gamma), float(xi), float(zeta), float(wear_per_deg)
        self.terminate_at_goal = bool(terminate_at_goal)
        self.render_mode = render_mode
        self.dt = self.config.study.dt
        self.rig = self.config.build_rig()
        self.world = self.config.make_world(self.scenario, self.rig, world)
        if reward == "visits" and self.world.truth() is None:
            raise ConfigError("reward: 'visits' needs a world with ground truth")
        self.continuous = self.rig.continuous is not None
        self._scorer = None
        if reward == "expected":
            zeta = 0.0 if self.continuous else self.zeta
            self._scorer = ActivePolicy(self.rig, self.dt, samples, self.gamma, self.xi, zeta)

        n, m = self.scenario.n_landmarks, len(self.rig.mode_names)
        vector = spaces.Box(-BOUND, BOUND, (2,), _F32)
        matrix = spaces.Box(np.array([[0.0, -BOUND], [-BOUND, 0.0]], _F32), np.full((2, 2), BOUND, _F32))
        if self.continuous:
            low, high = self.rig.continuous.limits_rad
            cameras = len(self.rig.cameras)
            gaze_space = spaces.Box(_F32(low), _F32(high), (cameras,), _F32)
            self.action_space = spaces.Box(-1.0, 1.0, (cameras,), _F32)
        else:
            gaze_space = self.action_space = spaces.Discrete(m)
        self.observation_space = spaces.Dict({
            "current_mean": vector, "current_cov": matrix, "next_mean": vector, "next_cov": matrix,
            "landmark": spaces.Discrete(n), "gaze": gaze_space, "control": vector,
        })
        self.stepper: Stepper | None = None
        self.episode_seed: int | None = None
        self.episode_id = 0  # counts resets: lets an agent notice a new episode
        self.records: list[StepRecord] = []
        self._previous_visited: np.ndarray | None = None

    # --- the Gymnasium API ------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode. ``seed``: the world's seed (as ``gazefg run --seed``); without one, the
        next seed is drawn from the env's generator (seeded by the last ``seed`` given)."""
        super().reset(seed=seed)
        self.episode_seed = int(seed) if seed is not None else int(self.np_random.integers(2**32))
        self.episode_id += 1
        self.records = []
        self.stepper = Stepper(self.world, self.config.make_belief(self.scenario, self.estimator, self.episode_seed),
                               self.config.make_navigator(self.scenario), self.rig, self.episode_seed, self.dt,
                               self.config.study.initial_mode)
        if self._scorer is not None:
            self._scorer.reset(np.random.default_rng(np.random.SeedSequence([self.episode_seed, 2])))
        self.stepper.sense()
        truth = self.world.truth()
        self._previous_visited = None if truth is None else truth.visited.copy()
        return self._observation(), self._info()

    def step(self, action):
        stepper = self.stepper
        if stepper is None:
            raise RuntimeError("step() before reset()")
        if stepper.t >= self.steps or (self.terminate_at_goal and stepper.navigator.done):
            raise RuntimeError("step() after the episode ended: reset() first")
        decision = self._decision(action)
        previous = stepper.gaze
        gaze = self.rig.gaze(decision.mode) if decision.gaze is None else decision.gaze
        reward = -self._switch_cost(stepper.mode, decision.mode, previous, gaze)
        if self._scorer is not None:
            if self.continuous:
                reward += self._expected(gaze)
            else:
                self._scorer.previous = stepper.mode if stepper.t > 0 else None  # the first decision pays no switch
                scores = self._scorer.choose(stepper.belief, stepper.control, stepper.navigator.current,
                                             stepper.navigator).scores
                reward += float(scores[self.rig.mode_index(decision.mode)])
        scored = self._scored()
        record = stepper.act(decision)
        self.records.append(record)
        if self.reward_kind == "information":
            # predicted, not updated (reading changes nothing)
            before = _entropies(stepper.belief.landmarks()[1], scored)
        stepper.sense()
        if self.reward_kind == "information":
            after = _entropies(stepper.landmarks()[1], scored)
            reward += (self.gamma * (before[0] - after[0])
                       + (self.xi * (before[1] - after[1]) if len(scored) > 1 else 0.0))
        elif self.reward_kind == "visits":
            visited = self.world.truth().visited
            reward += float(np.count_nonzero(visited & ~self._previous_visited))
            self._previous_visited = visited.copy()
        terminated = self.terminate_at_goal and stepper.navigator.done
        truncated = not terminated and stepper.t >= self.steps
        return self._observation(), float(reward), terminated, truncated, self._info()

    def render(self):
        if self.render_mode != "rgb_array" or self.stepper is None:
            return None
        from .render import top_down

        return top_down(self)

    def close(self) -> None:
        self.world.close()

    # --- pieces -----------------------------------------------------------------------------------
    def _decision(self, action) -> Decision:
        """The action as the loop's decision, or a ValueError."""
        if not self.continuous:
            index = int(action)
            if not 0 <= index < self.action_space.n:
                raise ValueError(f"action {action!r} is not a mode index in [0, {self.action_space.n})")
            return Decision(self.rig.mode_names[index])
        scaled = np.asarray(action, dtype=float).reshape(-1)
        if scaled.shape != self.action_space.shape or not np.all(np.isfinite(scaled)):
            raise ValueError(f"action {action!r} is not {self.action_space.shape[0]} finite numbers")
        gaze = self.gaze_of(scaled)
        return Decision(self.rig.mode_of(gaze), gaze=gaze)

    def gaze_of(self, action: np.ndarray) -> np.ndarray:
        """The pan angles (C,) rad of a continuous action (C,) in [−1, 1] (clipped), on the lattice."""
        low, high = self.rig.continuous.limits_rad
        scaled = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        return self.rig.continuous.snap(low + (scaled + 1.0) * (high - low) / 2.0)

    def action_of(self, gaze: np.ndarray) -> np.ndarray:
        """The continuous action (C,) float32 in [−1, 1] of pan angles (C,) rad."""
        low, high = self.rig.continuous.limits_rad
        return (2.0 * (np.asarray(gaze, dtype=float) - low) / (high - low) - 1.0).astype(_F32)

    def _switch_cost(self, previous_mode: str | None, mode: str | None, previous: np.ndarray,
                     gaze: np.ndarray) -> float:
        """ζ·[switched] — with continuous gaze ζ per ``travel_deg`` of pan travel — plus the wear
        (the first decision of an episode pays no switch, as the paper's g)."""
        travel = float(np.abs(gaze - previous).sum()) if self.continuous or self.wear_per_deg else 0.0
        cost = self.wear_per_deg * math.degrees(travel)
        if self.stepper.t == 0 or (self._scorer is not None and not self.continuous):
            return cost  # the expected reward of the modes has its switching cost inside
        if self.continuous:
            return cost + self.zeta * travel / self.travel_rad
        return cost + (self.zeta if mode != previous_mode else 0.0)

    def _expected(self, gaze: np.ndarray) -> float:
        """γ·I_cur + ξ·I_next of ``gaze``: the MI of a one-candidate rig, the scorer's draws."""
        stepper = self.stepper
        predicted = stepper.belief.copy()
        predicted.predict(stepper.control, self.dt)
        scored = self._scored()
        gains = predicted.information_gains(scored, self.rig.candidates(gaze[None]), self._scorer.samples,
                                            self._scorer.rng)[:, 0]
        return float(self.gamma * gains[0] + (self.xi * gains[1] if len(gains) > 1 else 0.0))

    def _scored(self) -> list[int]:
        current = self.stepper.navigator.current
        return [current] if current + 1 >= self.scenario.n_landmarks else [current, current + 1]

    def _observation(self) -> dict[str, Any]:
        stepper = self.stepper
        means, covs = stepper.landmarks()
        current = stepper.navigator.current
        following = min(current + 1, self.scenario.n_landmarks - 1)
        # one float32 buffer per observation, filled from floats and handed out as views
        m, c = means.tolist(), covs.tolist()
        flat = np.array([*m[current], *c[current][0], *c[current][1], *m[following], *c[following][0],
                         *c[following][1], *stepper.control], dtype=_F32)
        return {
            "current_mean": flat[0:2], "current_cov": flat[2:6].reshape(2, 2),
            "next_mean": flat[6:8], "next_cov": flat[8:12].reshape(2, 2),
            "landmark": current, "control": flat[12:14],
            "gaze": stepper.gaze.astype(_F32) if self.continuous else self.rig.mode_index(stepper.mode),
        }

    def _info(self) -> dict[str, Any]:
        info: dict[str, Any] = {"t": self.stepper.t, "seed": self.episode_seed, "mode": self.stepper.mode,
                                "entropy": self.stepper.entropy}
        truth = self.world.truth()
        if truth is not None:
            info.update(true_pose=truth.pose, true_landmarks=truth.landmarks, visited=truth.visited)
        return info
