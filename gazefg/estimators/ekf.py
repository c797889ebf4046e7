"""The paper's estimator: one filterpy EKF per landmark, in the robot frame, landmarks independent."""

from __future__ import annotations

import weakref
from collections.abc import Sequence

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from .._fastpath import entropies, predicted_landmarks, shallow_copy
from ..belief import BeliefBase, as_prior, check_control_cov, check_landmarks, check_scored
from ..errors import EstimatorError
from ..models import (
    PAPER_CONTROL_COV,
    angle_residual,
    bearing,
    bearing_jacobian,
    displacement,
    effective_control_cov,
    stereo,
    stereo_jacobian,
    transition,
    transition_jacobians,
)
from ..reward import landmark_information_gains
from ..rig import Look, Rig
from ..types import Control, Observation

__all__ = ["EkfBelief", "MAX_PENDING"]

#: Predictions a belief keeps pending before applying them to every filter (what-ifs apply the
#: pending ones to the few landmarks they read, so a long queue would only slow those down).
MAX_PENDING = 8


class _LandmarkFilter(ExtendedKalmanFilter):
    """filterpy's EKF with the model's nonlinear landmark transition (docs/model.md) as its state prediction.

    ``predict(u)`` takes ``u`` = the transitioned mean ``f(x, û)``, computed for all landmarks at once
    by :meth:`EkfBelief.predict`; ``F`` and ``Q`` must be set for that step beforehand.
    """

    def predict_x(self, u=0) -> None:
        self.x = u


class EkfBelief(BeliefBase):
    """Independent EKFs, one per landmark, in the current robot frame (the paper's estimator, docs/model.md).

    What-ifs are cheap, because the policy copies and predicts the belief at every step to score the
    modes: a copy shares the filters until one of the two changes them while the other is still
    alive (copy on write), and predictions are applied to the filters — by filterpy's own
    ``predict`` — only when the belief is next read or updated. Scoring modes on a copy just
    predicted reads the predicted moments of the landmarks it scores, computed with the same
    equations for those landmarks alone; so a decision costs the same whatever N is.

    Cost, N landmarks: ``predict`` and ``copy`` O(1); ``moments``, ``marginal`` and
    ``information_gains`` of L landmarks O(L); ``update`` O(N) (pending predictions applied to
    every filter) plus O(1) per observation; ``landmarks`` and ``entropy`` O(N).

    Args:
        prior_means: landmark means at the start, robot frame, shape (N, 2), m.
        prior_covs: their covariances, shape (N, 2, 2), m².
        control_cov: control noise covariance Q = diag(σv², σω²), shape (2, 2), (m/s)² and (rad/s)².
    """

    def __init__(self, prior_means: np.ndarray, prior_covs: np.ndarray, control_cov: np.ndarray = PAPER_CONTROL_COV):
        means, covs = as_prior(prior_means, prior_covs)
        self.control_cov = check_control_cov(control_cov)
        self._filters: list[_LandmarkFilter] = []
        for m, c in zip(means, covs):
            kf = _LandmarkFilter(dim_x=2, dim_z=2)
            kf.x, kf.P = m, c  # 1-D x keeps filterpy's residuals 1-D (docs/estimators.md)
            self._filters.append(kf)
        # The beliefs holding these filter objects: one that writes while another is alive clones first.
        self._sharers: weakref.WeakSet = weakref.WeakSet([self])
        self._pending: tuple[tuple[float, float, float], ...] = ()  # (v, ω, dt) of predictions not yet applied

    @property
    def filters(self) -> list[_LandmarkFilter]:
        """The N filterpy ``ExtendedKalmanFilter`` objects (``x`` (2,), ``P`` (2, 2)), up to date and this
        belief's own: changing them changes no copy."""
        self._settle()
        self._own()
        return self._filters

    def _own(self) -> None:
        if len(self._sharers) > 1:
            self._sharers.discard(self)
            self._filters = [shallow_copy(kf) for kf in self._filters]
            self._sharers = weakref.WeakSet([self])

    def _settle(self) -> None:
        """Apply the pending predictions to every filter, in order, with filterpy's ``predict``."""
        if not self._pending:
            return
        self._own()
        pending, self._pending = self._pending, ()
        for v, omega, dt in pending:
            moved, F_s, Q = self._prediction_terms(np.array([kf.x for kf in self._filters]), v, omega, dt)
            for kf, Q_j, x_next in zip(self._filters, Q, moved):
                kf.F, kf.Q = F_s, Q_j
                kf.predict(u=x_next)

    def _prediction_terms(self, means: np.ndarray, v: float, omega: float, dt: float):
        """The transitioned means (N, 2), ``F_s`` (2, 2) and each landmark's ``F_u Q F_uᵀ`` (N, 2, 2)."""
        moved = transition(means, v, omega, dt)
        F_s, F_u = transition_jacobians(means, v, omega, dt, moved)
        Q = F_u @ effective_control_cov(v, omega, self.control_cov) @ F_u.swapaxes(-1, -2)
        return moved, F_s, Q

    # --- the live belief -------------------------------------------------------------------------
    def predict(self, control: Control, dt: float) -> None:
        """O(1): queued; applied to every filter when the belief is next read or updated."""
        if len(self._pending) >= MAX_PENDING:
            self._settle()
        self._pending = self._pending + ((float(control.v), float(control.omega), float(dt)),)

    def update(self, observations: Sequence[Observation], look: Look | None = None) -> None:
        """O(N) if predictions are pending (every filter predicted), plus O(1) per observation."""
        if not observations:
            return
        check_landmarks(observations, len(self._filters))
        self._settle()
        self._own()
        for obs in observations:
            kf = self._filters[obs.landmark]
            if obs.kind == "stereo":
                kf.update(obs.value, stereo_jacobian, stereo, R=obs.noise)
            else:
                o = obs.origin
                kf.update(
                    obs.value,
                    lambda x, o=o: bearing_jacobian(x, o),  # called here, in this iteration
                    lambda x, o=o: np.atleast_1d(bearing(x, o)),
                    R=obs.noise,
                    residual=angle_residual,
                )
            if not (np.all(np.isfinite(kf.x)) and np.all(np.isfinite(kf.P))):
                raise EstimatorError(
                    f"EKF of landmark {obs.landmark + 1} became non-finite after a {obs.kind} "
                    f"observation {obs.value.tolist()} (noise {obs.noise.tolist()})"
                )

    @property
    def n_landmarks(self) -> int:
        return len(self._filters)

    def landmarks(self) -> tuple[np.ndarray, np.ndarray]:
        """O(N)."""
        self._settle()
        return np.array([kf.x for kf in self._filters]), np.array([kf.P for kf in self._filters])

    def entropy(self) -> float:
        """The sum of the landmarks' entropies ½·ln((2πe)²·det P), O(N); NaN if a block's
        determinant is <= 0."""
        self._settle()
        return sum(entropies(kf.P.ravel().tolist() for kf in self._filters))

    # --- what-ifs --------------------------------------------------------------------------------
    def moments(self, landmarks: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """Means (L, 2) and covariances (L, 2, 2) of some landmarks, pending predictions included,
        without touching the filters: per prediction ``x⁺ = f(x, û)``, ``P⁺ = F_s P F_sᵀ + F_u Q F_uᵀ``.
        O(L) for each pending prediction.

        The landmarks read are predicted alone (:func:`gazefg._fastpath.predicted_landmarks`, the
        equations of ``models.transition`` and ``transition_jacobians`` that :meth:`_settle` hands to
        filterpy): the policy reads two landmarks per decision.
        """
        states = [(*kf.x.tolist(), *kf.P.ravel().tolist()) for kf in (self._filters[j] for j in landmarks)]
        for v, omega, dt in self._pending:
            states = predicted_landmarks(states, *displacement(v, omega, dt), dt,
                                         effective_control_cov(v, omega, self.control_cov).tolist())
        out = np.array(states).reshape(-1, 6)
        return out[:, :2].copy(), out[:, 2:].reshape(-1, 2, 2)

    def marginal(self, landmarks: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """Means (L, 2) and the block-diagonal joint covariance (2L, 2L) of some landmarks (the
        landmarks are independent in this belief), O(L²)."""
        check_scored(landmarks, len(self._filters))
        means, covs = self.moments(landmarks)
        joint = np.zeros((2 * len(means), 2 * len(means)))
        for i, c in enumerate(covs):
            joint[2 * i:2 * i + 2, 2 * i:2 * i + 2] = c
        return means, joint

    def information_gains(
        self, landmarks: Sequence[int], rig: Rig, samples: int, rng: np.random.Generator
    ) -> np.ndarray:
        """The per-landmark MI on the scored landmarks' own moments: O(L·K·M), whatever N is."""
        check_scored(landmarks, len(self._filters))
        means, covs = self.moments(landmarks)
        return landmark_information_gains(means, covs, rig, samples, rng, landmarks)

    def copy(self) -> EkfBelief:
        """O(1)."""
        # Both keep the filter objects until one writes while the other lives: _own() clones them
        # then. filterpy rebinds x, P and its bookkeeping arrays on every predict/update and never
        # writes into them, so shallow clones of the filters are independent (tests/test_ekf.py).
        new = shallow_copy(self)
        self._sharers.add(new)
        return new
