"""The paper's estimator: one EKF per landmark, in the robot frame, landmarks independent."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .._fastpath import (
    State,
    all_finite,
    bearing_update,
    entropies,
    predicted_landmarks,
    shallow_copy,
    stereo_update,
)
from ..belief import BeliefBase, as_prior, check_control_cov, check_landmarks, check_scored
from ..errors import EstimatorError
from ..models import BEARING_FLOOR_M2, PAPER_CONTROL_COV, displacement, effective_control_cov
from ..reward import landmark_information_gains
from ..rig import Look, Rig
from ..types import Control, Observation

__all__ = ["EkfBelief", "MAX_PENDING"]

#: Predictions a belief keeps pending before applying them to every landmark (what-ifs apply the
#: pending ones to the few landmarks they read, so a long queue would only slow those down).
MAX_PENDING = 8


class EkfBelief(BeliefBase):
    """Independent EKFs, one per landmark, in the current robot frame (the paper's estimator, docs/model.md).

    Each landmark's filter is filterpy's ``ExtendedKalmanFilter`` — the prediction
    ``x⁺ = f(x, û)``, ``P⁺ = F_s P F_sᵀ + F_u Q F_uᵀ`` and the Joseph-form update with the stereo or
    bearing model — evaluated on the landmark's mean and covariance as six floats
    (:func:`gazefg._fastpath.predicted_landmarks`, ``stereo_update``, ``bearing_update``): a step
    touches a few two-state filters, on which numpy's per-call overhead costs several times the
    arithmetic. filterpy stays the reference: :class:`gazefg.testing.LandmarkFilters` is one filterpy
    filter per landmark, and the tests hold the two equal (docs/estimators.md).

    What-ifs are cheap, because the policy copies and predicts the belief at every step to score the
    modes: a copy shares the landmarks' states (each write makes a new list), and predictions are
    applied to every landmark only when the belief is next read or updated. Scoring modes on a copy
    just predicted predicts the landmarks it scores alone, with the same equations; so a decision
    costs the same whatever N is.

    Cost, N landmarks: ``predict`` and ``copy`` O(1); ``moments``, ``marginal`` and
    ``information_gains`` of L landmarks O(L); ``update`` O(N) (pending predictions applied to
    every landmark, and the new list) plus O(1) per observation; ``landmarks`` and ``entropy`` O(N).

    Args:
        prior_means: landmark means at the start, robot frame, shape (N, 2), m.
        prior_covs: their covariances, shape (N, 2, 2), m².
        control_cov: control noise covariance Q = diag(σv², σω²), shape (2, 2), (m/s)² and (rad/s)².
    """

    def __init__(self, prior_means: np.ndarray, prior_covs: np.ndarray, control_cov: np.ndarray = PAPER_CONTROL_COV):
        means, covs = as_prior(prior_means, prior_covs)
        self.control_cov = check_control_cov(control_cov)
        # (x, y, P₀₀, P₀₁, P₁₀, P₁₁) of every landmark; never written in place (copies share it)
        self._states: list[State] = [(*m, *c) for m, c in zip(means.tolist(), covs.reshape(-1, 4).tolist())]
        self._pending: tuple[tuple[float, float, float], ...] = ()  # (v, ω, dt) of predictions not yet applied

    def _predicted(self, states: list[State], v: float, omega: float, dt: float) -> list[State]:
        """``states`` after one step with control (v, ω) held for dt."""
        return predicted_landmarks(states, *displacement(v, omega, dt), dt,
                                   effective_control_cov(v, omega, self.control_cov).tolist())

    def _settle(self) -> None:
        """Apply the pending predictions to every landmark, in order."""
        pending, self._pending = self._pending, ()
        for v, omega, dt in pending:
            self._states = self._predicted(self._states, v, omega, dt)

    # --- the live belief -------------------------------------------------------------------------
    def predict(self, control: Control, dt: float) -> None:
        """O(1): queued; applied to every landmark when the belief is next read or updated."""
        if len(self._pending) >= MAX_PENDING:
            self._settle()
        self._pending = self._pending + ((float(control.v), float(control.omega), float(dt)),)

    def update(self, observations: Sequence[Observation], look: Look | None = None) -> None:
        """The EKF update of each observed landmark, one observation after another; O(N) if
        predictions are pending (every landmark predicted), plus O(1) per observation."""
        if not observations:
            return
        check_landmarks(observations, len(self._states))
        self._settle()
        states = list(self._states)
        for obs in observations:
            j = obs.landmark
            if obs.kind == "stereo":
                state = stereo_update(states[j], obs.value.tolist(), obs.noise.tolist())
            else:
                state = bearing_update(states[j], float(obs.value[0]), float(obs.noise[0, 0]), obs.origin.tolist(),
                                       BEARING_FLOOR_M2)
            if not all_finite(state):
                raise EstimatorError(
                    f"EKF of landmark {j + 1} became non-finite after a {obs.kind} "
                    f"observation {obs.value.tolist()} (noise {obs.noise.tolist()})"
                )
            states[j] = state
        self._states = states

    @property
    def n_landmarks(self) -> int:
        return len(self._states)

    def landmarks(self) -> tuple[np.ndarray, np.ndarray]:
        """O(N)."""
        self._settle()
        out = np.array(self._states)
        return out[:, :2].copy(), out[:, 2:].reshape(-1, 2, 2)

    def entropy(self) -> float:
        """The sum of the landmarks' entropies ½·ln((2πe)²·det P), O(N); NaN if a block's
        determinant is <= 0."""
        self._settle()
        return sum(entropies(s[2:] for s in self._states))

    # --- what-ifs --------------------------------------------------------------------------------
    def moments(self, landmarks: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """Means (L, 2) and covariances (L, 2, 2) of some landmarks, pending predictions included,
        without applying them to the others: O(L) for each pending prediction."""
        states = [self._states[j] for j in landmarks]
        for v, omega, dt in self._pending:
            states = self._predicted(states, v, omega, dt)
        out = np.array(states).reshape(-1, 6)
        return out[:, :2].copy(), out[:, 2:].reshape(-1, 2, 2)

    def marginal(self, landmarks: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """Means (L, 2) and the block-diagonal joint covariance (2L, 2L) of some landmarks (the
        landmarks are independent in this belief), O(L²)."""
        check_scored(landmarks, len(self._states))
        means, covs = self.moments(landmarks)
        joint = np.zeros((2 * len(means), 2 * len(means)))
        for i, c in enumerate(covs):
            joint[2 * i:2 * i + 2, 2 * i:2 * i + 2] = c
        return means, joint

    def information_gains(
        self, landmarks: Sequence[int], rig: Rig, samples: int, rng: np.random.Generator
    ) -> np.ndarray:
        """The per-landmark MI on the scored landmarks' own moments: O(L·K·M), whatever N is."""
        check_scored(landmarks, len(self._states))
        means, covs = self.moments(landmarks)
        return landmark_information_gains(means, covs, rig, samples, rng, landmarks)

    def copy(self) -> EkfBelief:
        """O(1): the copy shares the states, which neither writes in place."""
        return shallow_copy(self)
