"""Rewards: the Gaussian maths every estimator's MI shares, and the total reward of a mode."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .mi import landmark_information_gains, landmark_kl_samples

__all__ = ["RewardWeights", "total_reward", "reward_targets", "landmark_information_gains", "landmark_kl_samples"]


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the paper's reward ``γ·I_current + ξ·I_next − ζ·[mode changed]`` (docs/model.md).

    ``beyond`` (not in the paper; default 0) adds ``β·Σ_k I_k`` over every landmark after the next
    one, so that a look which finds a landmark the prior misplaces, before the robot gets to it,
    has value (docs/search.md).
    """

    gamma: float = 0.7
    xi: float = 0.3
    zeta: float = 0.01
    beyond: float = 0.0


def reward_targets(current: int, n_landmarks: int, weights: RewardWeights) -> list[int]:
    """The landmarks a decision scores: the current one and the next (the paper), and with
    ``weights.beyond > 0`` every later one, in course order."""
    last = n_landmarks if weights.beyond > 0 else min(current + 2, n_landmarks)
    return list(range(current, last))


def total_reward(
    gain_current: np.ndarray, gain_next: np.ndarray, changed: np.ndarray, weights: RewardWeights,
    gain_beyond: np.ndarray | None = None,
) -> np.ndarray:
    """The reward of each mode: ``γ·I_cur + ξ·I_next [+ β·Σ I_beyond] − ζ·changed`` (arrays over
    modes, nats; ``gain_beyond`` is the sum of the gains of the landmarks after the next)."""
    scores = weights.gamma * np.asarray(gain_current)
    scores += weights.xi * np.asarray(gain_next)
    if gain_beyond is not None:
        scores += weights.beyond * np.asarray(gain_beyond)
    scores -= weights.zeta * np.asarray(changed)
    return scores
