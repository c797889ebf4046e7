"""Gaze policies: choose a camera mode each step. ``active`` is the paper's myopic MI planner.

Every policy returns a :class:`Decision` holding the mode and the reward terms it computed, so the
recorder can keep them. Policies registered in :data:`POLICIES`; one new class plus one line adds one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Protocol, runtime_checkable

import numpy as np

from .belief import Belief
from .navigation import Navigator
from .registry import Registry
from .reward import RewardWeights, reward_targets, total_reward
from .rig import Rig
from .schema import Check, checked
from .types import Control

__all__ = ["Decision", "Policy", "ActivePolicy", "FixedPolicy", "RandomPolicy", "POLICIES", "make_policy", "Samples",
           "Weight", "MAX_SAMPLES"]

#: The most Monte-Carlo draws K per landmark and decision. A decision's arrays grow as K × modes ×
#: landmarks scored (~1–2 kB per draw with the paper's six modes): 10 000 draws are ~20 MB.
MAX_SAMPLES = 10_000
#: K, the Monte-Carlo draws per landmark and decision, in [1, MAX_SAMPLES].
Samples = Annotated[int, Check(ge=1, le=MAX_SAMPLES)]
#: a reward weight or switching cost, nats (bounded so that no score overflows)
Weight = Annotated[float, Check(ge=0, le=1000)]


#: what a policy that computes no scores records: an empty, read-only array, shared
_NOTHING = np.full(0, np.nan)
_NOTHING.setflags(write=False)


@dataclass(frozen=True, eq=False)
class Decision:
    """A chosen gaze and what the choice was based on (NaN where a policy computes nothing).

    Attributes:
        mode: the chosen mode's name, or ``None`` for a gaze that is none of the rig's modes.
        gaze: the chosen pan angle of every camera, (C,), rad — ``None``: the mode's (a rig with
            :attr:`~gazefg.rig.Rig.continuous` gaze takes any within its pan limits).
        scores: total reward of every mode of the rig, shape (M,), nats.
        gain_current: MI of every mode about the current landmark, (M,), nats.
        gain_next: MI of every mode about the next landmark, (M,), nats (0 after the last).
        switch_cost: the switching cost paid by the chosen mode.
    """

    mode: str | None
    scores: np.ndarray = field(default_factory=lambda: _NOTHING)
    gain_current: np.ndarray = field(default_factory=lambda: _NOTHING)
    gain_next: np.ndarray = field(default_factory=lambda: _NOTHING)
    switch_cost: float = 0.0
    gaze: np.ndarray | None = None


@runtime_checkable
class Policy(Protocol):
    """Chooses the gaze mode for the next step."""

    def reset(self, rng: np.random.Generator) -> None:
        """Start an episode with the policy's own random generator."""

    def choose(self, belief: Belief, control: Control, current: int, navigator: Navigator | None = None) -> Decision:
        """The mode for the step about to be driven with ``control``; ``current`` is the index of the
        landmark the robot is heading to. ``navigator`` is the live navigator, for a planner that
        predicts the path beyond this step (it drives copies; a policy never changes it)."""


class _PolicyBase:
    def __init__(self, rig: Rig):
        self.rig = rig
        self.previous: str | None = None
        self.rng = np.random.default_rng(0)

    def reset(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.previous = None  # the first decision pays no switching cost (the paper's g at t = 0)

    def _decided(self, decision: Decision) -> Decision:
        self.previous = decision.mode
        return decision


@checked
class ActivePolicy(_PolicyBase):
    """The paper's myopic planner: ``argmax_a γ·I(L_i; Z|a) + ξ·I(L_{i+1}; Z|a) − ζ·[a ≠ a_prev]``.

    Scored on a copy of the belief predicted with the control about to be applied; the live belief
    is untouched. Ties go to the earliest mode in the rig's order. With ``beyond`` > 0 (not the
    paper) the landmarks after the next one are scored too, each with weight β.

    Args:
        rig: cameras and modes.
        dt: step length, s.
        samples: K, Monte-Carlo draws per landmark and decision.
        gamma, xi, zeta: reward weights γ, ξ and switching cost ζ (nats).
        beyond: β, the weight of each landmark after the next (0: the paper, which scores two).
    """

    def __init__(self, rig: Rig, dt: float = 1.0, samples: Samples = 10, gamma: Weight = 0.7,
                 xi: Weight = 0.3, zeta: Weight = 0.01, beyond: Weight = 0.0):
        super().__init__(rig)
        self.dt = float(dt)
        self.samples = int(samples)
        self.weights = RewardWeights(gamma, xi, zeta, beyond)
        # row i: which modes differ from mode i (1.0) or not (0.0); the last row (no previous mode): none
        m = len(rig.mode_names)
        self._changed = np.vstack((1.0 - np.eye(m), np.zeros(m)))

    def choose(self, belief: Belief, control: Control, current: int, navigator: Navigator | None = None) -> Decision:
        n_landmarks = belief.n_landmarks  # the live belief's: asking the copy could settle its prediction
        predicted = belief.copy()
        predicted.predict(control, self.dt)
        targets = reward_targets(current, n_landmarks, self.weights)
        gains = predicted.information_gains(targets, self.rig, self.samples, self.rng)
        gain_next = gains[1] if len(targets) >= 2 else np.zeros(len(self.rig.mode_names))
        gain_beyond = gains[2:].sum(axis=0) if len(targets) > 2 else None
        names = self.rig.mode_names
        changed = self._changed[names.index(self.previous)] if self.previous is not None else self._changed[-1]
        scores = total_reward(gains[0], gain_next, changed, self.weights, gain_beyond)
        best = int(scores.argmax())  # the first maximum: ties go to the earliest mode
        return self._decided(
            Decision(names[best], scores, gains[0], gain_next, self.weights.zeta * float(changed[best]))
        )


class FixedPolicy(_PolicyBase):
    """Always the same mode (the paper's baseline: ``a``, all cameras forward)."""

    def __init__(self, rig: Rig, mode: str = "a"):
        super().__init__(rig)
        rig.mode_index(mode)
        self.mode = mode

    def choose(self, belief: Belief, control: Control, current: int, navigator: Navigator | None = None) -> Decision:
        return self._decided(Decision(self.mode))


class RandomPolicy(_PolicyBase):
    """A uniformly random mode each step, from the episode's policy generator."""

    def choose(self, belief: Belief, control: Control, current: int, navigator: Navigator | None = None) -> Decision:
        names = self.rig.mode_names
        return self._decided(Decision(names[int(self.rng.integers(len(names)))]))


#: name → "module:Class"; constructors take the rig and ``dt`` from the caller, the rest from config.
POLICIES = Registry(
    "policy",
    {
        "active": "gazefg.policy:ActivePolicy",
        "active-continuous": "gazefg.continuous:ContinuousActivePolicy",
        "fixed": "gazefg.policy:FixedPolicy",
        "random": "gazefg.policy:RandomPolicy",
        "lookahead": "gazefg.planning:LookaheadPolicy",
    },
    context=("rig", "dt"),
)


def make_policy(name: str, rig: Rig, dt: float = 1.0, **params) -> Policy:
    """Build the policy ``name`` for ``rig`` and step length ``dt`` (s); ``params`` are its config keys."""
    return POLICIES.make(name, rig=rig, dt=dt, **params)
