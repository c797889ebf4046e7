"""``lookahead``: a gaze planner over a horizon of H steps, by sampled belief rollouts.

The paper's planner is myopic: it scores the next look alone. A look whose value comes later — the
next landmark coming into range, a region ruled out now so that the next look finds the landmark —
never wins. This planner scores a first mode a₁ by its own reward plus the value of the best
continuation:

    Q(a₁) = R(b₁, a₁) + E_{z₁}[ V_{H−1}(b₂(z₁), a₁) ],   V_h(b, a) = max_a' R(b, a' | a) + E[V_{h−1}],

where R is the reward of the active policy (γ·I_current + ξ·I_next − ζ·[switch]) with an optional
wear cost per degree of pan travel, b₁ is the belief predicted with the coming control, and b₂(z₁) is
b₁ after a *sampled* outcome z₁ of the look a₁ — the scored landmarks' positions drawn from the
belief's weighted points, observed through the rig with its sensor noise and detection model —
predicted with the control the navigator would then give (a copy of the live navigator drives the
rollout). ``outcomes`` samples estimate the expectation; only the ``branch`` best modes by their
immediate reward are expanded at each level (pruning). Every belief works: the rollout uses only the
belief interface (copy, predict, update with a look, weighted_points, information_gains).
"""

from __future__ import annotations

from typing import Annotated

import numpy as np

from .belief import Belief
from .navigation import Navigator
from .policy import ActivePolicy, Decision, Samples, Weight
from .rig import Look, Rig
from .schema import Check, Probability, checked
from .types import Control

__all__ = ["LookaheadPolicy"]

#: H, the steps planned: the rollouts grow as (outcomes · branch)^H, so H stays small
Steps = Annotated[int, Check(ge=1, le=10)]
#: sampled outcomes, or modes expanded, per level
Branches = Annotated[int, Check(ge=1, le=100)]


@checked
class LookaheadPolicy(ActivePolicy):
    """Gaze planning over ``horizon`` steps by sampled rollouts (see the module docstring).

    Args:
        rig: cameras and modes.
        dt: step length, s.
        samples: K, Monte-Carlo draws per landmark and mode of each reward evaluation.
        gamma, xi, zeta: reward weights γ, ξ and switching cost ζ (nats), as for ``active``.
        horizon: H, the steps planned (≥ 1; 1 is the myopic ``active`` decision).
        outcomes: sampled outcomes of a look per expanded mode (≥ 1).
        branch: modes expanded at each level, the best by immediate reward (≥ 1).
        discount: weight of each later step's reward, in [0, 1].
        wear: cost per degree of pan travel between consecutive modes, nats/° (≥ 0; 0 = none).
    """

    def __init__(self, rig: Rig, dt: float = 1.0, samples: Samples = 10, gamma: Weight = 0.7,
                 xi: Weight = 0.3, zeta: Weight = 0.01, horizon: Steps = 2, outcomes: Branches = 3,
                 branch: Branches = 3, discount: Probability = 1.0, wear: Weight = 0.0):
        super().__init__(rig, dt, samples, gamma, xi, zeta)
        self.horizon, self.outcomes, self.branch = int(horizon), int(outcomes), int(branch)
        self.discount, self.wear = float(discount), float(wear)
        gazes = np.degrees(rig.gazes)
        self._travel = np.abs(gazes[:, None, :] - gazes[None, :, :]).sum(axis=-1)  # (M, M), degrees

    def _costs(self, previous: int | None) -> np.ndarray:
        """ζ·[switch] + wear·travel of every mode after ``previous`` (None: the first decision, free)."""
        if previous is None:
            return np.zeros(len(self.rig.mode_names))
        return self.weights.zeta * self._changed[previous] + self.wear * self._travel[previous]

    def _rewards(self, belief: Belief, current: int, previous: int | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reward of every mode on a predicted belief, with its two gain terms."""
        n = belief.n_landmarks
        targets = [current] if current + 1 >= n else [current, current + 1]
        gains = belief.information_gains(targets, self.rig, self.samples, self.rng)
        gain_next = gains[1] if len(targets) == 2 else np.zeros(len(self.rig.mode_names))
        w = self.weights
        return w.gamma * gains[0] + w.xi * gain_next - self._costs(previous), gains[0], gain_next

    def choose(self, belief: Belief, control: Control, current: int, navigator: Navigator | None = None) -> Decision:
        names = self.rig.mode_names
        previous = None if self.previous is None else names.index(self.previous)
        predicted = belief.copy()
        predicted.predict(control, self.dt)
        rewards, gain_current, gain_next = self._rewards(predicted, current, previous)
        scores = rewards.copy()
        if self.horizon > 1:
            for a in self._expanded(rewards):
                scores[a] += self.discount * self._future(predicted, a, current, navigator, control, self.horizon - 1)
            scores[np.setdiff1d(np.arange(len(names)), self._expanded(rewards))] = -np.inf
        best = int(np.argmax(scores))  # ties: the earliest mode
        cost = float(self._costs(previous)[best])
        return self._decided(Decision(names[best], scores, gain_current, gain_next, cost))

    def _expanded(self, rewards: np.ndarray) -> np.ndarray:
        order = np.argsort(-rewards, kind="stable")
        return np.sort(order[: self.branch])

    def _future(self, predicted: Belief, mode: int, current: int, navigator: Navigator | None,
                control: Control, depth: int) -> float:
        """E over sampled outcomes of ``mode`` of the best reward over ``depth`` more steps."""
        total = 0.0
        for _ in range(self.outcomes):
            after = predicted.copy()
            observations = self._sample_outcome(after, mode, current)
            look = Look(self.rig, self.rig.gazes[mode], self.rig.mode_names[mode])
            after.update(observations, look)
            if navigator is not None:
                nav = navigator.copy()
                nav.current = current
                step = nav.control(after, observations, look)
                nxt = nav.current
            else:
                step, nxt = control, current
            after.predict(step, self.dt)
            rewards, _, _ = self._rewards(after, nxt, mode)
            if depth > 1:
                rewards = rewards.copy()
                for a in self._expanded(rewards):
                    rewards[a] += self.discount * self._future(after, a, nxt, nav if navigator is not None else None,
                                                               step, depth - 1)
                keep = self._expanded(rewards)
                value = float(rewards[keep].max())
            else:
                value = float(rewards.max())
            total += value
        return total / self.outcomes

    def _sample_outcome(self, belief: Belief, mode: int, current: int):
        """Observations of the scored landmarks at positions drawn from the belief, through the rig's
        sensor model and detection model (the other landmarks are not detected)."""
        n = belief.n_landmarks
        targets = [current] if current + 1 >= n else [current, current + 1]
        points, weights = belief.weighted_points(targets)
        truth = np.full((n, 2), np.nan)  # NaN is inside no cone: not detected
        for k, j in enumerate(targets):
            truth[j] = points[k, self.rng.choice(points.shape[1], p=weights[k] / weights[k].sum())]
        return self.rig.observe(truth, self.rig.gazes[mode], self.rng, (self.rng, self.rig.detection))
