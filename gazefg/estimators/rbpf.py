"""A joint particle belief, FastSLAM-style: particles over the robot's pose, each carrying its own
world-frame particle set of every landmark.

The per-landmark beliefs of the paper (and of :mod:`.particles`) live in the robot frame, so every
step's heading noise smears every landmark alike and a landmark never seen grows metres wide. Here
the world frame is the robot's frame at the start; the landmarks do not move in it, and the robot's
pose carries the motion noise once, for all landmarks. Conditioned on a pose history the landmarks
are independent (the factorisation of FastSLAM), so each pose particle p holds, per landmark j, M
weighted points in the world frame. A landmark already seen pins the poses that agree with it, and
through them bounds the heading error of the landmarks not yet seen.

- Prediction: each pose particle moves by the motion model under its own draw of N(û, Q); the
  landmark sets are static.
- Update: every landmark's step outcome — its detection pattern and measurements, or a non-detection
  (:mod:`gazefg.sensing`) — weighs the points of its set in each pose particle's robot frame; the
  pose particle's weight is multiplied by each outcome's likelihood under its own sets (the sum of
  its points' weights times their likelihoods).
- Precise measurements: if weighing a landmark's sets by a detection would leave any pose's set with
  fewer than ``kernel_below``·M effective points, every pose's set of that landmark takes the kernel
  update of :func:`.particles.kernel_update` instead (each point read as a kernel of the set's
  density, moved by its Kalman update), so a 0.1° bearing does not leave one point carrying the range.
- Resampling: a landmark set whose effective size falls below ``resample_below``·M is resampled
  systematically and regularised (Silverman's kernel, as in :mod:`.particles`); the poses likewise,
  below ``resample_below``·P, each resampled pose taking its landmark sets along. With
  ``pose_kernel`` > 0 the resampled poses are regularised too: each is moved by a draw from
  N(0, pose_kernel·h²·Σ_pose) (Σ_pose the weighted pose covariance, h² Silverman's factor for three
  dimensions), so that a step whose evidence leaves a few poses standing does not leave the heading
  known to the spread of those few.
- Recovery: as in :mod:`.particles` — an observation far from every point of every pose's set
  reseeds half of each set from the observation (an observation some pose explains is evidence for
  that pose, not a failure), and a non-detection a pose's set held all but impossible spreads that
  set to twice its extent first.

The robot-frame belief of a landmark is the mixture of every pose particle's set seen from that
pose: ``landmarks()`` moment-matches it (the navigator, records and figures), ``weighted_points``
and the reward use a systematic subsample of ``reward_points`` points of it. The reward is the full
mutual information of :mod:`gazefg.reward.particles` on that marginal (a look's information about
the pose, and through it about the other landmarks, is not counted).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Annotated

import numpy as np

from .._fastpath import shallow_copy
from ..belief import BeliefBase, as_prior, check_control_cov, check_scored
from ..models import (
    PAPER_CONTROL_COV,
    control_noise_root,
    effective_control_cov,
    gaussian_entropy,
    wrap_angle,
)
from ..reward.particles import particle_information_gains
from ..rig import Look, Rig
from ..schema import Check, Positive, Probability, checked
from ..sensing import DETECTION_FLOOR, detection_log_likelihood, outcome_log_likelihood
from ..types import Control, Observation
from .particles import (
    COV_FLOOR_M2,
    Fraction,
    Particles,
    kernel_update,
    needs_kernel_update,
    outcomes_to_weigh,
    silverman_h2,
    systematic_indices,
)

__all__ = ["JointParticleBelief"]

#: ``pose_kernel``'s bounds: a multiple of Silverman's bandwidth.
KernelScale = Annotated[float, Check(ge=0, le=10)]
#: Added to the diagonal of the pose covariance the pose kernel is drawn from (m², m², rad²): a
#: kernel exists when every pose particle is the same.
POSE_COV_FLOOR = 1e-12


def _logsumexp(a: np.ndarray, axis: int = -1) -> np.ndarray:
    top = a.max(axis=axis, keepdims=True)
    return np.squeeze(top, axis) + np.log(np.exp(a - top).sum(axis=axis))


@checked
class JointParticleBelief(BeliefBase):
    """Pose particles with per-pose world-frame landmark particle sets (see the module docstring).

    Args:
        prior_means: landmark means at the start, robot frame (= world frame), (N, 2), m.
        prior_covs: their covariances (N, 2, 2), m².
        control_cov: Q, (2, 2), (m/s)² and (rad/s)².
        rng: the belief's own random generator; the caller derives it from the run's seed.
        poses: P, pose particles (≥ 1).
        particles: M, points per landmark and pose particle (≥ 1).
        resample_below: resample when an effective sample size falls below this fraction, in (0, 1].
        kernel_below: a detection whose plain reweighting would leave any pose's set of the landmark
            with fewer than this fraction of M effective particles takes the kernel update in every
            pose's set (:func:`~gazefg.estimators.particles.kernel_update`), in [0, 1]; 0: never.
        reward_points: points of each landmark's robot-frame marginal the reward and
            ``weighted_points`` use (a systematic subsample; ≥ 1).
        recovery_sigma: an observation farther than this many standard deviations from every point
            of every pose's set reseeds half of the sets (> 0).
        pose_kernel: the scale of the regularisation kernel on resampled poses, a multiple of
            Silverman's bandwidth (0: none, plain systematic resampling; 1: Silverman's), in [0, 10].
    """

    def __init__(self, prior_means: np.ndarray, prior_covs: np.ndarray, control_cov: np.ndarray = PAPER_CONTROL_COV,
                 rng: np.random.Generator | None = None, poses: Particles = 32, particles: Particles = 128,
                 resample_below: Fraction = 0.5, kernel_below: Probability = 0.1, reward_points: Particles = 512,
                 recovery_sigma: Positive = 4.0, pose_kernel: KernelScale = 0.0):
        means, covs = as_prior(prior_means, prior_covs)
        self.control_cov = check_control_cov(control_cov)
        self.n_poses, self.particles, self.reward_points = int(poses), int(particles), int(reward_points)
        self.resample_below, self.recovery_sigma = float(resample_below), float(recovery_sigma)
        self.kernel_below, self.pose_kernel = float(kernel_below), float(pose_kernel)
        self._rng = np.random.default_rng(0) if rng is None else rng
        from .particles import ParticleSets

        prior = ParticleSets.from_gaussians(means, covs, self.particles, self._rng)
        P = self.n_poses
        self._poses = np.zeros((P, 3))  # world frame = the robot's frame at the start, exactly known
        self._log_pose_w = np.full(P, -math.log(P))
        self._points = np.repeat(prior.points[None], P, axis=0)  # (P, N, M, 2), world frame
        self._log_w = np.repeat(prior.log_weights[None], P, axis=0)  # (P, N, M), normalised per (p, j)
        self._local: np.ndarray | None = None  # the points in each pose's robot frame, while poses and points stay

    # --- frames ----------------------------------------------------------------------------------
    def _robot_frame(self, landmark: int | slice) -> np.ndarray:
        """Landmark points seen from each pose particle: (P, M, 2) for one landmark, (P, N', M, 2)
        for a slice (computed for all landmarks once per state and kept until the next change)."""
        if self._local is None:
            x, y, th = (self._poses[:, i, None, None] for i in range(3))
            c, s = np.cos(th), np.sin(th)
            dx, dy = self._points[..., 0] - x, self._points[..., 1] - y
            self._local = np.stack((c * dx + s * dy, -s * dx + c * dy), axis=-1)
        return self._local[:, landmark]

    def _to_world(self, robot_points: np.ndarray, poses: np.ndarray) -> np.ndarray:
        """Robot-frame points (R, K, 2) of the pose particles ``poses`` (R,) into the world frame."""
        x, y, th = (self._poses[poses, i, None] for i in range(3))
        c, s = np.cos(th), np.sin(th)
        px, py = robot_points[..., 0], robot_points[..., 1]
        return np.stack((x + c * px - s * py, y + s * px + c * py), axis=-1)

    def _mixture(self, landmark: int) -> tuple[np.ndarray, np.ndarray]:
        """The robot-frame marginal of one landmark: points (P·M, 2) and weights (P·M,)."""
        w = np.exp(self._log_pose_w[:, None] + self._log_w[:, landmark])
        return self._robot_frame(landmark).reshape(-1, 2), (w / w.sum()).reshape(-1)

    # --- the live belief -------------------------------------------------------------------------
    def predict(self, control: Control, dt: float) -> None:
        v, omega = float(control.v), float(control.omega)
        Q = effective_control_cov(v, omega, self.control_cov)
        if Q.any():
            u = self._rng.standard_normal((self.n_poses, 2)) @ control_noise_root(Q).T
            v, omega = v + u[:, 0], omega + u[:, 1]
        th = self._poses[:, 2]
        d = v * dt
        self._poses = np.column_stack((self._poses[:, 0] + d * np.cos(th), self._poses[:, 1] + d * np.sin(th),
                                       (th + omega * dt + np.pi) % (2.0 * np.pi) - np.pi))
        self._local = None

    def update(self, observations: Sequence[Observation], look: Look | None = None) -> None:
        by_landmark, rows = outcomes_to_weigh(observations, look, self.n_landmarks)
        touched = []
        for j in rows:
            seen = by_landmark.get(j, [])
            local = self._robot_frame(j)  # (P, M, 2)
            p = None if look is None else look.detection_probability(local)
            if seen:
                self._recover_from_observation(j, seen, local)
                if self._local is None:  # reseeded
                    local = self._robot_frame(j)
                    p = None if look is None else look.detection_probability(local)
            elif look is not None and self._spread_where_impossible(j, p):
                local = self._robot_frame(j)
                p = look.detection_probability(local)
            ll = outcome_log_likelihood(local, seen, look, p=p)  # (P, M)
            if seen and needs_kernel_update(self._log_w[:, j], ll, self.kernel_below):
                moved, kernel_ll = kernel_update(local, self._log_w[:, j], seen, self._rng)
                ll = kernel_ll + detection_log_likelihood(local, True, look, p=p)
                self._points[:, j] = self._to_world(moved, np.arange(self.n_poses))
                self._local = None
            if not seen and not np.any(ll - ll.max() < -1e-12):
                continue
            joint = self._log_w[:, j] + ll
            evidence = _logsumexp(joint)  # log p(outcome | pose p), (P,)
            self._log_w[:, j] = joint - evidence[:, None]
            self._log_pose_w += evidence
            touched.append(j)
        if not touched:
            return
        self._log_pose_w -= _logsumexp(self._log_pose_w)
        for j in touched:
            self._resample_sets(j)
        self._resample_poses()

    def _recover_from_observation(self, j: int, observations: Sequence[Observation], local: np.ndarray) -> None:
        """Reseed half of every pose's set of landmark j from the observation if no point of any
        pose's set explains it (``local``: the sets in each pose's frame)."""
        obs = observations[0]
        if obs.kind == "stereo":
            d = obs.value - local
            m2 = np.einsum("pmd,de,pme->pm", d, np.linalg.inv(obs.noise), d)
        else:
            dd = local - obs.origin
            r = (obs.value[0] - np.arctan2(dd[..., 1], dd[..., 0]) + np.pi) % (2 * np.pi) - np.pi
            m2 = r**2 / obs.noise[0, 0]
        if m2.min() <= self.recovery_sigma**2:
            return  # some pose explains it: the poses that do not are weighed down, not repaired
        lost = np.arange(self.n_poses)
        M = self.particles
        half = self._rng.permutation(M)[: M // 2]
        if obs.kind == "stereo":
            fresh = obs.value + self._rng.standard_normal((len(lost), len(half), 2)) @ np.linalg.cholesky(obs.noise).T
        else:
            ranges = np.hypot(*np.moveaxis(local[lost][:, half] - obs.origin, -1, 0))
            beta = obs.value[0] + math.sqrt(obs.noise[0, 0]) * self._rng.standard_normal((len(lost), len(half)))
            fresh = obs.origin + ranges[..., None] * np.stack((np.cos(beta), np.sin(beta)), axis=-1)
        local = local.copy()
        local[np.ix_(lost, half)] = fresh
        world = self._to_world(local[lost], lost)
        self._points[lost, j] = world
        self._log_w[lost, j] = -math.log(M)
        self._local = None

    def _spread_where_impossible(self, j: int, p: np.ndarray) -> bool:
        """Spread the sets of landmark j that held a non-detection all but impossible (per-camera
        detection chances ``p`` (P, M, C)); whether any was."""
        miss = np.prod(1.0 - p, axis=-1)  # (P, M)
        sure = np.flatnonzero(np.einsum("pm,pm->p", np.exp(self._log_w[:, j]), miss) < DETECTION_FLOOR)
        if len(sure) == 0:
            return False
        w = np.exp(self._log_w[sure, j])
        mean = np.einsum("pm,pmd->pd", w, self._points[sure, j])
        self._points[sure, j] = mean[:, None] + 2.0 * (self._points[sure, j] - mean[:, None])
        self._local = None
        return True

    def _resample_sets(self, j: int) -> None:
        M = self.particles
        w = np.exp(self._log_w[:, j])  # (P, M)
        low = np.flatnonzero(1.0 / (w * w).sum(axis=1) < self.resample_below * M)
        if len(low) == 0:
            return
        index = systematic_indices(w[low], self._rng)
        chosen = np.take_along_axis(self._points[low, j], index[..., None], axis=1)
        mean = np.einsum("pm,pmd->pd", w[low], self._points[low, j])
        d = self._points[low, j] - mean[:, None]
        cov = np.einsum("pm,pmd,pme->pde", w[low], d, d) + COV_FLOOR_M2 * np.eye(2)
        kernel = np.linalg.cholesky(silverman_h2(M) * cov)
        self._points[low, j] = chosen + np.einsum("pmd,ped->pme", self._rng.standard_normal(chosen.shape), kernel)
        self._log_w[low, j] = -math.log(M)
        self._local = None

    def _resample_poses(self) -> None:
        w = np.exp(self._log_pose_w)
        if 1.0 / float(w @ w) >= self.resample_below * self.n_poses:
            return
        index = systematic_indices(w[None], self._rng)[0]
        if self.pose_kernel > 0.0:
            heading = math.atan2(float(w @ np.sin(self._poses[:, 2])), float(w @ np.cos(self._poses[:, 2])))
            d = self._poses - np.array([w @ self._poses[:, 0], w @ self._poses[:, 1], heading])
            d[:, 2] = wrap_angle(d[:, 2])
            cov = np.einsum("p,pd,pe->de", w, d, d) + POSE_COV_FLOOR * np.eye(3)
            kernel = np.linalg.cholesky(self.pose_kernel * silverman_h2(self.n_poses, dim=3) * cov)
            self._poses = self._poses[index] + self._rng.standard_normal((self.n_poses, 3)) @ kernel.T
            self._local = None  # every pose moved
        else:
            self._poses = self._poses[index]
            self._local = None if self._local is None else self._local[index]
        self._points = self._points[index]
        self._log_w = self._log_w[index]
        self._log_pose_w = np.full(self.n_poses, -math.log(self.n_poses))

    @property
    def n_landmarks(self) -> int:
        return self._points.shape[1]

    def landmarks(self) -> tuple[np.ndarray, np.ndarray]:
        pts = self._robot_frame(slice(None))  # (P, N, M, 2)
        w = np.exp(self._log_pose_w[:, None, None] + self._log_w)  # (P, N, M)
        w /= w.sum(axis=(0, 2), keepdims=True)
        mean = np.einsum("pnm,pnmd->nd", w, pts)
        d = pts - mean[None, :, None]
        cov = np.einsum("pnm,pnmd,pnme->nde", w, d, d) + COV_FLOOR_M2 * np.eye(2)
        return mean, cov

    def marginal(self, landmarks: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """Moment-matched means (L, 2) and joint covariance (2L, 2L) of some landmarks' robot-frame
        mixture: given a pose the landmarks are independent, so two landmarks covary only through
        the spread of their per-pose means, O(P·M·L + P·L²)."""
        check_scored(landmarks, self.n_landmarks)
        rows = list(landmarks)
        pts = self._robot_frame(slice(None))[:, rows]  # (P, L, M, 2)
        w_in = np.exp(self._log_w[:, rows])  # (P, L, M), normalised per (p, j)
        w_pose = np.exp(self._log_pose_w)
        w_pose /= w_pose.sum()
        per_pose = np.einsum("plm,plmd->pld", w_in, pts)  # (P, L, 2)
        mean = np.einsum("p,pld->ld", w_pose, per_pose)
        d = pts - per_pose[:, :, None]
        within = np.einsum("p,plm,plmd,plme->lde", w_pose, w_in, d, d)  # E_p[Cov_j | p], (L, 2, 2)
        spread = (per_pose - mean).reshape(len(w_pose), -1)  # (P, 2L)
        joint = np.einsum("p,pa,pb->ab", w_pose, spread, spread)
        L = len(rows)
        for i in range(L):
            joint[2 * i:2 * i + 2, 2 * i:2 * i + 2] += within[i] + COV_FLOOR_M2 * np.eye(2)
        return mean, joint

    def entropy(self) -> float:
        return float(np.sum(gaussian_entropy(self.landmarks()[1])))

    def weighted_points(self, landmarks: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """A systematic subsample of ``reward_points`` equally weighted points of each landmark's
        robot-frame marginal, at the midpoints of the weights' cumulative sum (deterministic: reading
        twice gives the same points)."""
        rows = list(landmarks)
        n = self.reward_points
        out = np.empty((len(rows), n, 2))
        for k, j in enumerate(rows):
            pts, w = self._mixture(j)
            u = (np.arange(n) + 0.5) / n
            idx = np.minimum(np.searchsorted(np.cumsum(w), u * w.sum(), side="right"), len(w) - 1)
            out[k] = pts[idx]
        return out, np.full((len(rows), n), 1.0 / n)

    # --- what-ifs --------------------------------------------------------------------------------
    def information_gains(self, landmarks: Sequence[int], rig: Rig, samples: int,
                          rng: np.random.Generator) -> np.ndarray:
        check_scored(landmarks, self.n_landmarks)
        points, weights = self.weighted_points(landmarks)
        return particle_information_gains(points, np.log(weights), rig, samples, rng)

    def copy(self) -> JointParticleBelief:
        new = shallow_copy(self)
        for name in ("_poses", "_log_pose_w", "_points", "_log_w"):
            setattr(new, name, getattr(self, name).copy())
        new._local = None if self._local is None else self._local  # read-only: replaced, never written
        new._rng = np.random.Generator(type(self._rng.bit_generator)())
        new._rng.bit_generator.state = self._rng.bit_generator.state
        return new
