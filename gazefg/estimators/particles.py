"""A particle belief per landmark, in the robot frame: the paper's independence assumption with a
belief that can say "it is not where I looked".

Each landmark j keeps M weighted particles (robot frame). The prediction moves every particle by the
exact (not linearised) landmark transition under its own draw of the executed control N(û, Q); the
update weighs every particle by the likelihood of the step's outcome for its landmark — the detection
pattern under the look and the stereo points or bearing — and, for every landmark not detected, by
the chance that the look missed it (:mod:`gazefg.sensing`). Landmarks stay independent, as in the
paper's EKF, so what is learnt of one never moves another.

Resampling: when a landmark's effective sample size falls below ``resample_below``·M, its particles
are resampled systematically and regularised — each moved by a Gaussian kernel with the particle
set's own covariance scaled by Silverman's bandwidth h² = (4 / (M (d + 2)))^(2 / (d + 4)), d = 2 —
so the set never collapses onto a few points.

Measurements more precise than the particles' spacing (a camera's 0.1° bearing against a set several
degrees wide): if plain reweighting would leave fewer than ``kernel_below``·M effective particles, the
set is read as the kernel density it stands for and each kernel takes the measurement's Kalman update
(:func:`kernel_update`) — otherwise one particle would carry the whole posterior, with its range.

Recovery: a belief can be wrong. If an observation is improbable under every particle (the best
particle's measurement lies more than ``recovery_sigma`` standard deviations away), half the
particles are redrawn from what the observation alone says — around a stereo point with its noise,
or along a bearing's ray at the ranges the particles had — before the update weighs them; if a
non-detection was all but certain not to happen (the belief gave the look a chance ≥ 1 − ε of seeing
the landmark), the set is spread to twice its extent about its mean before the non-detection weighs
it. Weights are kept as logarithms and normalised after every update, so no weight is ever NaN.

``landmarks()`` answers with each set's weighted mean and covariance (moment matching), so the
navigator, records and figures work as for the Gaussian estimators; ``entropy()`` is the sum over
landmarks of the entropy of that moment-matched Gaussian — the largest entropy any belief with these
moments can have, equal to it for a Gaussian cloud.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from itertools import groupby
from typing import Annotated

import numpy as np

from .._fastpath import shallow_copy
from ..belief import BeliefBase, as_prior, check_control_cov, check_landmarks, check_scored
from ..models import (
    PAPER_CONTROL_COV,
    control_noise_root,
    effective_control_cov,
    gaussian_entropy,
    transition,
    wrap_angle,
)
from ..reward import landmark_information_gains
from ..reward.particles import particle_information_gains
from ..rig import Look, Rig
from ..schema import Check, Positive, Probability, checked, one_of
from ..sensing import (
    DETECTION_FLOOR,
    combine_stereo,
    detection_log_likelihood,
    measurement_log_likelihood,
)
from ..types import Control, Observation

__all__ = ["Fraction", "ParticleBelief", "ParticleSets", "Particles", "kernel_update", "needs_kernel_update",
           "cholesky_2x2", "outcomes_to_weigh", "silverman_h2", "systematic_indices", "weighted_moments"]

#: a share in (0, 1]: resampling thresholds
Fraction = Annotated[float, Check(gt=0, le=1)]
#: a particle count: memory grows with it (N · M points, and P · N · M for the joint belief)
Particles = Annotated[int, Check(ge=1, le=100_000)]

#: the covariance added to a moment-matched covariance so it is always positive definite, m²
COV_FLOOR_M2 = 1e-8


class ParticleSets:
    """Weighted particle sets over 2-D points, one per landmark: the shared machinery of the particle
    estimators (moments, effective sample size, regularised resampling).

    Attributes:
        points: (N, M, 2), m.
        log_weights: (N, M), normalised (logsumexp 0 per landmark).
    """

    def __init__(self, points: np.ndarray, log_weights: np.ndarray):
        self.points = points
        self.log_weights = log_weights

    @classmethod
    def from_gaussians(cls, means: np.ndarray, covs: np.ndarray, particles: int,
                       rng: np.random.Generator) -> ParticleSets:
        """M equally weighted draws from each N(μ_j, Σ_j), centred and whitened so that each set's
        mean and covariance are exactly μ_j and Σ_j (for M ≥ 3; fewer points are the draws as they are)."""
        z = rng.standard_normal((len(means), particles, 2))
        if particles >= 3:
            z -= z.mean(axis=1, keepdims=True)
            sample = np.einsum("nmd,nme->nde", z, z) / particles
            z = z @ np.linalg.inv(np.linalg.cholesky(sample)).swapaxes(-1, -2)
        points = means[:, None, :] + z @ np.linalg.cholesky(covs).swapaxes(-1, -2)
        return cls(points, np.full((len(means), particles), -math.log(particles)))

    def copy(self) -> ParticleSets:
        return ParticleSets(self.points.copy(), self.log_weights.copy())

    @property
    def weights(self) -> np.ndarray:
        """Normalised weights (N, M)."""
        return np.exp(self.log_weights)

    def moments(self, rows: Sequence[int] | slice = slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """Weighted means (L, 2) and covariances (L, 2, 2) of some sets (all by default), with
        :data:`COV_FLOOR_M2` on the diagonal."""
        return weighted_moments(np.exp(self.log_weights[rows]), self.points[rows])

    def normalise(self, rows: np.ndarray | slice = slice(None)) -> None:
        lw = self.log_weights[rows]
        top = lw.max(axis=-1, keepdims=True)
        self.log_weights[rows] = lw - (top + np.log(np.exp(lw - top).sum(axis=-1, keepdims=True)))

    def effective_size(self) -> np.ndarray:
        """1 / Σ w², (N,)."""
        return 1.0 / np.exp(2.0 * self.log_weights).sum(axis=-1)

    def resample(self, rows: np.ndarray, rng: np.random.Generator) -> None:
        """Systematic resampling of the sets ``rows``, then the regularisation kernel."""
        if len(rows) == 0:
            return
        M = self.points.shape[1]
        w = np.exp(self.log_weights[rows])
        _, cov = weighted_moments(w, self.points[rows])
        index = systematic_indices(w, rng)
        chosen = self.points[rows[:, None], index]
        kernel = cholesky_2x2(silverman_h2(M) * cov)
        self.points[rows] = chosen + rng.standard_normal(chosen.shape) @ kernel.swapaxes(-1, -2)
        self.log_weights[rows] = -math.log(M)


def weighted_moments(weights: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Means (..., 2) and covariances (..., 2, 2) of point sets (..., M, 2) under normalised
    ``weights`` (..., M), with :data:`COV_FLOOR_M2` on the diagonal."""
    mean = np.matmul(weights[..., None, :], points)[..., 0, :]
    d = points - mean[..., None, :]
    cov = np.matmul(d.swapaxes(-1, -2) * weights[..., None, :], d)
    cov[..., 0, 0] += COV_FLOOR_M2
    cov[..., 1, 1] += COV_FLOOR_M2
    return mean, cov


def cholesky_2x2(cov: np.ndarray) -> np.ndarray:
    """The lower Cholesky factors (..., 2, 2) of positive definite (..., 2, 2) matrices, written out
    (numpy.linalg's per-call cost is most of it for a few 2 × 2 matrices)."""
    out = np.zeros(cov.shape)
    out[..., 0, 0] = l00 = np.sqrt(cov[..., 0, 0])
    out[..., 1, 0] = l10 = cov[..., 1, 0] / l00
    out[..., 1, 1] = np.sqrt(cov[..., 1, 1] - l10 * l10)
    return out


def outcomes_to_weigh(observations: Sequence[Observation], look: Look | None,
                      n_landmarks: int) -> tuple[dict[int, list[Observation]], Sequence[int]]:
    """A step's observations by landmark, and the landmarks whose outcome the update weighs: every
    landmark under a look (a non-detection is an outcome too), only those observed without one."""
    check_landmarks(observations, n_landmarks)
    by_landmark: dict[int, list[Observation]] = {}
    for obs in observations:
        by_landmark.setdefault(obs.landmark, []).append(obs)
    return by_landmark, range(n_landmarks) if look is not None else sorted(by_landmark)


def silverman_h2(n: int, dim: int = 2) -> float:
    """Silverman's squared bandwidth factor h² = (4 / (n (d + 2)))^(2 / (d + 4)) for n points in d
    dimensions: the regularisation kernel is N(0, h²Σ) with Σ the set's covariance."""
    return (4.0 / (n * (dim + 2))) ** (2.0 / (dim + 4))


def needs_kernel_update(log_weights: np.ndarray, log_likelihood: np.ndarray, kernel_below: float) -> bool:
    """Whether weighing the sets ``log_weights`` (B, M) by ``log_likelihood`` (B, M) would leave any
    of them with fewer than ``kernel_below``·M effective particles — the measurement is then too
    precise for the sets' spacing and :func:`kernel_update` should weigh them instead."""
    joint = log_weights + log_likelihood
    w = np.exp(joint - joint.max(axis=-1, keepdims=True))
    ess = w.sum(axis=-1) ** 2 / (w * w).sum(axis=-1)
    return bool(np.any(ess < kernel_below * log_weights.shape[-1]))


def kernel_update(points: np.ndarray, log_weights: np.ndarray, observations: Sequence[Observation],
                  rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The measurement update of particle sets read as the kernel densities they stand for.

    A set of M weighted points with mean x̄ and covariance Σ stands for the mixture
    Σ_i w_i N(m_i, h²Σ) with shrunk centres m_i = a·x_i + (1 − a)·x̄, a = √(1 − h²) (Silverman's h²),
    which has the set's mean and covariance. Each component takes the measurements' Kalman update
    (stereo: H = I; bearing: the Jacobian at the component's centre), so its weight is multiplied by
    its predictive likelihood N(z; h(m_i), H h²Σ Hᵀ + R), and the new point is drawn from its
    posterior. Where a plain reweighting would leave one particle standing — a camera's 0.1° bearing
    against a set several degrees wide — this keeps the set's spread along what was not measured
    (the range, for a bearing) and gives the measured direction the precision the measurement has.

    Args:
        points: B sets of M robot-frame points, (B, M, 2), m.
        log_weights: their normalised log weights, (B, M).
        observations: one landmark's observations of the step (stereo points, bearings).
        rng: draws the new points.
    Returns:
        the new points (B, M, 2) and the log predictive likelihood of each component (B, M), nats
        (every term kept: the components' innovation covariances differ).
    """
    B, M, _ = points.shape
    h2 = silverman_h2(M)
    mean, cov = weighted_moments(np.exp(log_weights), points)
    a = math.sqrt(1.0 - h2)
    m0, m1 = (a * points[..., i] + (1.0 - a) * mean[:, None, i] for i in range(2))  # centres, (B, M)
    # each component's covariance C = [[c00, c01], [c01, c11]], (B, 1) until a bearing makes it (B, M)
    c00, c01, c11 = (h2 * cov[:, i, j, None] for i, j in ((0, 0), (0, 1), (1, 1)))
    ll = np.zeros((B, M))
    for kind, run in groupby(observations, key=lambda o: o.kind):
        if kind == "stereo":  # consecutive stereo points as one; H = I: S = C + R, K = C S⁻¹
            obs = combine_stereo(list(run))
            ll += obs.log_factor
            r00, r01, r11 = obs.noise[0, 0], 0.5 * (obs.noise[0, 1] + obs.noise[1, 0]), obs.noise[1, 1]
            s00, s01, s11 = c00 + r00, c01 + r01, c11 + r11
            det = s00 * s11 - s01 * s01
            v0, v1 = obs.value[0] - m0, obs.value[1] - m1
            ll -= 0.5 * ((s11 * v0 * v0 - 2.0 * s01 * v0 * v1 + s00 * v1 * v1) / det + np.log(det)
                         + 2.0 * math.log(2.0 * math.pi))
            k00, k01 = (c00 * s11 - c01 * s01) / det, (c01 * s00 - c00 * s01) / det
            k10, k11 = (c01 * s11 - c11 * s01) / det, (c11 * s00 - c01 * s01) / det
            m0, m1 = m0 + k00 * v0 + k01 * v1, m1 + k10 * v0 + k11 * v1
            c00, c01, c11 = c00 - (k00 * c00 + k01 * c01), c01 - (k00 * c01 + k01 * c11), c11 - (k10 * c01 + k11 * c11)
            continue
        for obs in run:  # H = J, each bearing's Jacobian at the component's centre
            d0, d1 = m0 - obs.origin[0], m1 - obs.origin[1]
            r2 = np.maximum(d0 * d0 + d1 * d1, 1e-12)
            j0, j1 = -d1 / r2, d0 / r2
            cj0, cj1 = c00 * j0 + c01 * j1, c01 * j0 + c11 * j1  # C Jᵀ
            S = j0 * cj0 + j1 * cj1 + obs.noise[0, 0]
            innovation = wrap_angle(obs.value[0] - np.arctan2(d1, d0))
            ll -= 0.5 * (innovation**2 / S + np.log(2.0 * math.pi * S))
            k0, k1 = cj0 / S, cj1 / S
            m0, m1 = m0 + k0 * innovation, m1 + k1 * innovation
            c00, c01, c11 = c00 - k0 * cj0, c01 - k0 * cj1, c11 - k1 * cj1
    # a draw from each component's posterior N(m, C + floor·I), through C's Cholesky factor
    l00 = np.sqrt(c00 + COV_FLOOR_M2)
    l10 = c01 / l00
    l11 = np.sqrt(np.maximum(c11 + COV_FLOOR_M2 - l10 * l10, 0.0))
    z = rng.standard_normal((B, M, 2))
    new = np.empty((B, M, 2))
    new[..., 0] = m0 + l00 * z[..., 0]
    new[..., 1] = m1 + l10 * z[..., 0] + l11 * z[..., 1]
    return new, ll


def systematic_indices(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Systematic resampling of each row of ``weights`` (R, M) (normalised or not): M indices per row,
    (R, M), from one uniform number per row."""
    R, M = weights.shape
    cdf = np.cumsum(weights, axis=-1)
    cdf /= cdf[:, -1:]
    positions = (rng.random((R, 1)) + np.arange(M)) / M
    rows = np.arange(R)[:, None]
    index = np.searchsorted((cdf + rows).ravel(), (positions + rows).ravel(), side="right").reshape(R, M) - rows * M
    return np.minimum(index, M - 1)


@checked
class ParticleBelief(BeliefBase):
    """Independent weighted particle sets per landmark, robot frame (see the module docstring).

    Args:
        prior_means: landmark means at the start, robot frame, (N, 2), m.
        prior_covs: their covariances (N, 2, 2), m²: the particles start as draws from these Gaussians.
        control_cov: Q, (2, 2), (m/s)² and (rad/s)².
        rng: the belief's own random generator (particle draws, control noise, resampling); the caller
            derives it from the run's seed.
        particles: M, particles per landmark (≥ 1).
        resample_below: resample a set when its effective sample size falls below this fraction of M,
            in (0, 1].
        kernel_below: a detection whose plain reweighting would leave fewer than this fraction of M
            effective particles takes the kernel update instead (:func:`kernel_update`), in [0, 1];
            0: never.
        reward: ``"full"`` — the mutual information with the detection event (a look that misses is
            worth something, :mod:`gazefg.reward.particles`) — or ``"gaussian"`` — the paper's reward
            on the moment-matched Gaussians.
        recovery_sigma: an observation farther than this many standard deviations from every
            particle triggers the recovery (> 0).
    """

    def __init__(self, prior_means: np.ndarray, prior_covs: np.ndarray, control_cov: np.ndarray = PAPER_CONTROL_COV,
                 rng: np.random.Generator | None = None, particles: Particles = 512,
                 resample_below: Fraction = 0.5, kernel_below: Probability = 0.1,
                 reward: Annotated[str, one_of("full", "gaussian")] = "full", recovery_sigma: Positive = 4.0):
        means, covs = as_prior(prior_means, prior_covs)
        self.control_cov = check_control_cov(control_cov)
        self.particles = int(particles)
        self.resample_below, self.kernel_below = float(resample_below), float(kernel_below)
        self.reward = reward
        self.recovery_sigma = float(recovery_sigma)
        self._rng = np.random.default_rng(0) if rng is None else rng
        self._sets = ParticleSets.from_gaussians(means, covs, self.particles, self._rng)

    # --- the live belief -------------------------------------------------------------------------
    @property
    def sets(self) -> ParticleSets:
        """The particle sets (points (N, M, 2) robot frame, log-weights (N, M)); read-only use."""
        return self._sets

    def predict(self, control: Control, dt: float) -> None:
        Q = effective_control_cov(float(control.v), float(control.omega), self.control_cov)
        pts = self._sets.points
        if not Q.any():
            self._sets.points = transition(pts, float(control.v), float(control.omega), dt)
            return
        u = self._rng.standard_normal(pts.shape[:-1] + (2,)) @ control_noise_root(Q).T  # (N, M, 2)
        self._sets.points = transition(pts, control.v + u[..., 0], control.omega + u[..., 1], dt)

    def update(self, observations: Sequence[Observation], look: Look | None = None) -> None:
        by_landmark, rows = outcomes_to_weigh(observations, look, self.n_landmarks)
        sets = self._sets
        rows = np.asarray(rows, dtype=int)
        seen = np.isin(rows, list(by_landmark))
        detection = None  # log(1 − π) of the detected landmarks' particles, log π of the others, (R, M)
        if look is not None:
            p = look.detection_probability(sets.points[rows])  # every weighed landmark's, once (R, M, C)
            missed = np.flatnonzero(~seen)
            w_miss = (np.exp(sets.log_weights[rows[missed]]) * np.prod(1.0 - p[missed], axis=-1)).sum(axis=-1)
            for r in missed[w_miss < DETECTION_FLOOR]:  # not seen, and the belief was all but sure to see it
                self._spread(rows[r])
                p[r] = look.detection_probability(sets.points[rows[r]])
            detection = detection_log_likelihood(sets.points[rows], seen, look, p=p)
        touched = []
        for r in np.flatnonzero(seen):  # the detected landmarks, in order (they may draw random numbers)
            j, obs = rows[r], by_landmark[rows[r]]
            measured = measurement_log_likelihood(sets.points[j], obs)
            if self._recover_from_observation(j, obs, measured):
                measured = measurement_log_likelihood(sets.points[j], obs)
                if look is not None:
                    detection[r] = detection_log_likelihood(sets.points[j], True, look)
            ll = measured if detection is None else measured + detection[r]  # outcome_log_likelihood
            if needs_kernel_update(sets.log_weights[j][None], ll[None], self.kernel_below):
                moved, kernel_ll = kernel_update(sets.points[j][None], sets.log_weights[j][None], obs, self._rng)
                ll = kernel_ll[0] if detection is None else kernel_ll[0] + detection[r]
                sets.points[j] = moved[0]
            sets.log_weights[j] += ll
            touched.append(j)
        if detection is not None and not seen.all():  # the non-detections, all at once
            ll = detection[~seen]
            told = np.any(ll - ll.max(axis=-1, keepdims=True) < -1e-12, axis=-1)  # else nothing learnt
            sets.log_weights[rows[~seen][told]] += ll[told]
            touched.extend(rows[~seen][told].tolist())
        if not touched:
            return
        touched = np.sort(touched)
        sets.normalise(touched)
        sets.resample(touched[sets.effective_size()[touched] < self.resample_below * self.particles], self._rng)

    def _recover_from_observation(self, j: int, observations: Sequence[Observation], measured: np.ndarray) -> bool:
        """Redraw half the particles of landmark j from the observation if it lies far from all of
        them (``measured``: the observations' log-likelihood of each particle); whether it did."""
        pts = self._sets.points[j]
        if -2.0 * measured.max() <= self.recovery_sigma**2:
            # Σ_k m²_k at the best particle bounds every observation's own m²_k there: none is far
            return False
        worst = []
        for obs in observations:
            if obs.kind == "stereo":
                m2 = -2.0 * measurement_log_likelihood(pts, [obs])  # (z − x)ᵀR⁻¹(z − x)
            else:
                dd = pts - obs.origin
                r = (obs.value[0] - np.arctan2(dd[:, 1], dd[:, 0]) + np.pi) % (2 * np.pi) - np.pi
                m2 = r**2 / obs.noise[0, 0]
            worst.append(m2.min())
        if max(worst) <= self.recovery_sigma**2:
            return False
        M = self.particles
        half = self._rng.permutation(M)[: M // 2]
        obs = observations[0]
        if obs.kind == "stereo":
            fresh = obs.value + self._rng.standard_normal((len(half), 2)) @ np.linalg.cholesky(obs.noise).T
        else:
            ranges = np.hypot(*(pts[half] - obs.origin).T)
            beta = obs.value[0] + math.sqrt(obs.noise[0, 0]) * self._rng.standard_normal(len(half))
            fresh = obs.origin + ranges[:, None] * np.column_stack((np.cos(beta), np.sin(beta)))
        pts[half] = fresh
        self._sets.log_weights[j] = -math.log(M)
        return True

    def _spread(self, j: int) -> None:
        mean, _ = self._sets.moments([j])
        self._sets.points[j] = mean[0] + 2.0 * (self._sets.points[j] - mean[0])

    @property
    def n_landmarks(self) -> int:
        return self._sets.points.shape[0]

    def landmarks(self) -> tuple[np.ndarray, np.ndarray]:
        return self._sets.moments()

    def marginal(self, landmarks: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """Moment-matched means (L, 2) and the block-diagonal joint covariance (2L, 2L) of some
        landmarks (independent in this belief), O(L·M)."""
        check_scored(landmarks, self.n_landmarks)
        means, covs = self._sets.moments(list(landmarks))
        joint = np.zeros((2 * len(means), 2 * len(means)))
        for i, c in enumerate(covs):
            joint[2 * i:2 * i + 2, 2 * i:2 * i + 2] = c
        return means, joint

    def entropy(self) -> float:
        return float(np.sum(gaussian_entropy(self._sets.moments()[1])))

    def weighted_points(self, landmarks: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        rows = list(landmarks)
        return self._sets.points[rows].copy(), np.exp(self._sets.log_weights[rows])

    # --- what-ifs --------------------------------------------------------------------------------
    def information_gains(self, landmarks: Sequence[int], rig: Rig, samples: int,
                          rng: np.random.Generator) -> np.ndarray:
        check_scored(landmarks, self.n_landmarks)
        rows = list(landmarks)
        if self.reward == "gaussian":
            means, covs = self._sets.moments(rows)
            return landmark_information_gains(means, covs, rig, samples, rng, landmarks)
        return particle_information_gains(self._sets.points[rows], self._sets.log_weights[rows], rig, samples, rng)

    def copy(self) -> ParticleBelief:
        new = shallow_copy(self)
        new._sets = self._sets.copy()
        # The copy draws the same random numbers the original would: a what-if copy predicted with the
        # control about to be applied is then the prediction the live belief will make.
        new._rng = np.random.Generator(type(self._rng.bit_generator)())
        new._rng.bit_generator.state = self._rng.bit_generator.state
        return new
