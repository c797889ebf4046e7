"""What the joint estimators share: a Gaussian over the robot pose and all landmarks, answered in the
current robot frame.

The joint state is ``s = (x, y, θ, l₁x, l₁y, …, l_Nx, l_Ny)`` (3 + 2N) in the *world* frame, which
is the robot frame at the start of the episode (the priors the estimators are built from are given
there, and the start pose is (0, 0, 0)). A landmark seen from the robot is

    r_j = R(θ)ᵀ (l_j − p),

so every robot-frame landmark position depends on the one shared pose: their joint covariance
``J Σ Jᵀ`` (2N × 2N) has cross terms, which is what the per-landmark EKF drops. The MI reward is
computed on that joint robot-frame Gaussian (:mod:`gazefg.reward.joint`), restricted to the
landmarks a decision can involve.

Cost is what keeps this usable at hundreds of landmarks (n = 3 + 2N): :class:`JointGaussian`
predicts in O(1) (motion touches only the pose, and the pose–landmark cross covariance is carried
lazily), folds a step's observations in with one O(n²) pass, copies in O(1), and gives any L
landmarks' robot-frame Gaussian in O(L²) — never a dense (3 + 2N)² product.
"""

from __future__ import annotations

import copy as _copy
import math
import weakref
from collections.abc import Sequence

import numpy as np

from .._fastpath import shallow_copy
from ..belief import BeliefBase, check_scored
from ..errors import EstimatorError
from ..models import (
    angle_residual,
    bearing,
    bearing_jacobian,
    effective_control_cov,
    pose_step,
    to_robot_frame,
)
from ..reward.joint import joint_information_gains, within_reach
from ..rig import Rig
from ..types import Observation

__all__ = ["POSE_DIM", "REACH_SIGMAS", "DRAW_ALL_UP_TO", "initial_moments", "robot_frame_jacobian", "robot_frame_joint",
           "robot_frame_moments", "robot_frame_marginals", "JointGaussian", "JointBeliefBase"]

#: Length of the pose part of the joint state: (x, y, θ).
POSE_DIM = 3
#: A decision draws the landmarks within this many standard deviations of a camera's cones
#: (:func:`gazefg.reward.joint.within_reach`): one farther out is seen by a draw with probability
#: below exp(−10²/2) ≈ 2·10⁻²², so leaving it out changes nothing but the cost ...
REACH_SIGMAS = 10.0
#: ... for a belief of more landmarks than this; up to it, every landmark is drawn: leaving a few
#: out saves nothing measurable, and drawing them all keeps the random numbers exactly those of
#: the whole belief (a study's results do not move with a landmark's distance to the cones).
DRAW_ALL_UP_TO = 16


def initial_moments(means: np.ndarray, covs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The joint world-frame Gaussian at the start of an episode: the pose (0, 0, 0), known exactly,
    then the landmark priors, independent of one another.

    Args:
        means: landmark prior means, shape (N, 2), m (the start robot frame is the world frame).
        covs: their covariances, shape (N, 2, 2), m².
    Returns:
        the mean (3 + 2N,) and the block-diagonal covariance (3 + 2N, 3 + 2N).
    """
    means = np.asarray(means, dtype=float)
    covs = np.asarray(covs, dtype=float)
    n = len(means)
    state = np.concatenate((np.zeros(POSE_DIM), means.reshape(-1)))
    cov = np.zeros((POSE_DIM + 2 * n, POSE_DIM + 2 * n))
    blocks = cov[POSE_DIM:, POSE_DIM:].reshape(n, 2, n, 2)
    blocks[np.arange(n), :, np.arange(n), :] = covs
    return state, cov


def robot_frame_jacobian(state: np.ndarray, landmarks: Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Robot-frame positions of landmarks and their Jacobian with respect to the joint state.

    Args:
        state: joint world-frame state (3 + 2N,): pose (m, m, rad), then landmarks (m).
        landmarks: which landmarks (default: all N), L of them.
    Returns:
        ``r`` shape (L, 2), m, and ``J = ∂r/∂s`` shape (2L, 3 + 2N): ``−Rᵀ`` on the position,
        ``(r_y, −r_x)`` on the heading and ``Rᵀ`` on the landmark's own coordinates. Dense: for tests
        and references (:func:`robot_frame_moments` is the structured product).
    """
    state = np.asarray(state, dtype=float)
    n = (len(state) - POSE_DIM) // 2
    idx = np.arange(n) if landmarks is None else np.asarray(landmarks, dtype=np.intp)
    r = to_robot_frame(state[POSE_DIM:].reshape(n, 2)[idx], state[:POSE_DIM])
    c, s = np.cos(state[2]), np.sin(state[2])
    r_t = np.array([[c, s], [-s, c]])  # world → robot rotation R(θ)ᵀ, for the Jacobian
    jac = np.zeros((2 * len(idx), len(state)))
    jac[:, :2] = np.tile(-r_t, (len(idx), 1))
    jac[0::2, 2] = r[:, 1]
    jac[1::2, 2] = -r[:, 0]
    for row, j in enumerate(idx):
        jac[2 * row:2 * row + 2, POSE_DIM + 2 * j:POSE_DIM + 2 * j + 2] = r_t
    return r, jac


def robot_frame_joint(state: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The joint belief in the current robot frame, linearised at the mean, as the dense product
    ``J Σ Jᵀ`` — O(N³), the reference :func:`robot_frame_moments` is tested against.

    Args:
        state: joint world-frame mean (3 + 2N,).
        cov: its covariance (3 + 2N, 3 + 2N).
    Returns:
        landmark means (N, 2), m, and their joint covariance (2N, 2N), m².
    """
    r, jac = robot_frame_jacobian(state)
    joint = jac @ cov @ jac.T
    return r, 0.5 * (joint + joint.T)


def _centred(pose: np.ndarray, pose_cov: np.ndarray, means: np.ndarray, cross: np.ndarray, block: np.ndarray):
    """The robot-frame Gaussian before its final rotation: ``d_j = l_j − p`` linearised about the
    heading, so that ``r_j = Rᵀ d_j``. Its covariance is the world-frame landmark block plus a
    rank-6 term from the pose: with ``V_j = ∂d_j/∂(x, y, θ) = [−I | ω_j]`` (``ω_j = R(r_jy, −r_jx)ᵀ =
    (d_jy, −d_jx)``, the heading's lever arm) and ``X = Σ_lp``,

        C′ = Σ_ll + V Σ_pp Vᵀ + V Xᵀ + X Vᵀ = Σ_ll + [V Σ_pp + X | V] [V | X]ᵀ.

    Returns the robot-frame means (L, 2), R (2, 2) and C′ (2L, 2L).
    """
    L = len(means)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    rot = np.array([[c, -s], [s, c]])  # R(θ); world → robot is Rᵀ
    offset = means - pose[:2]
    v = np.zeros((L, 2, POSE_DIM))
    v[:, 0, 0] = v[:, 1, 1] = -1.0
    v[:, 0, 2] = offset[:, 1]
    v[:, 1, 2] = -offset[:, 0]
    v = v.reshape(2 * L, POSE_DIM)
    x = cross.T  # (2L, 3): Σ_lp
    left = np.hstack((v @ pose_cov + x, v))
    out = block + left @ np.hstack((v, x)).T
    return offset @ rot, rot, 0.5 * (out + out.T)


def robot_frame_moments(pose: np.ndarray, pose_cov: np.ndarray, means: np.ndarray, cross: np.ndarray,
                        block: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Robot-frame Gaussian of L landmarks from the world-frame blocks that involve them, O(L²).

    ``r_j = Rᵀ(l_j − p)``: the covariance is ``Rᵀ C′ R`` block by block, C′ the world-landmark
    block plus a rank-6 pose term (see :func:`_centred`) — :func:`robot_frame_joint`'s ``J Σ Jᵀ``
    without its zeros.

    Args:
        pose: the pose mean (3,), m, m, rad; pose_cov: its covariance (3, 3).
        means: world-frame landmark means (L, 2), m.
        cross: their cross covariance with the pose, (3, 2L).
        block: their joint covariance (2L, 2L).
    Returns:
        means (L, 2), m, and the joint covariance (2L, 2L), m².
    """
    r, rot, centred = _centred(pose, pose_cov, means, cross, block)
    L = len(means)
    turned = (rot.T @ centred.reshape(L, 2, 2 * L)).reshape(2 * L, L, 2) @ rot  # each block Rᵀ C′_ij R
    return r, turned.reshape(2 * L, 2 * L)


def robot_frame_marginals(pose: np.ndarray, pose_cov: np.ndarray, means: np.ndarray, cross: np.ndarray,
                          diagonal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each landmark's own robot-frame Gaussian: the diagonal blocks of :func:`robot_frame_moments`,
    O(N), written out per component on (N,) arrays (cheaper than numpy's batched 2 × 3 products on
    arrays this shape: docs/scale.md).

    Args:
        pose, pose_cov, means, cross: as for :func:`robot_frame_moments`, N landmarks.
        diagonal: their world-frame 2 × 2 covariances (N, 2, 2).
    Returns:
        means (N, 2), m, and covariances (N, 2, 2), m².
    """
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = means[:, 0] - pose[0], means[:, 1] - pose[1]
    (p00, p01, p02), (_, p11, p12), (_, _, p22) = pose_cov.tolist()
    # X_j = Σ_{l_j, pose}: row b holds l_j's coordinate b against (x, y, θ).
    x00, x01, x02 = cross[0, 0::2], cross[1, 0::2], cross[2, 0::2]
    x10, x11, x12 = cross[0, 1::2], cross[1, 1::2], cross[2, 1::2]
    # C′ = Σ_jj + V P Vᵀ + V Xᵀ + X Vᵀ with V = [[−1, 0, dy], [0, −1, −dx]].
    a = diagonal[:, 0, 0] + p00 - 2.0 * dy * p02 + dy * dy * p22 + 2.0 * (dy * x02 - x00)
    d = diagonal[:, 1, 1] + p11 + 2.0 * dx * p12 + dx * dx * p22 - 2.0 * (x11 + dx * x12)
    b = (0.5 * (diagonal[:, 0, 1] + diagonal[:, 1, 0]) + p01 + dx * p02 - dy * p12 - dx * dy * p22
         + (dy * x12 - x10) - (x01 + dx * x02))
    out = np.empty((len(means), 2, 2))
    out[:, 0, 0] = c * c * a + 2.0 * c * s * b + s * s * d  # Rᵀ C′ R
    out[:, 1, 1] = s * s * a - 2.0 * c * s * b + c * c * d
    out[:, 0, 1] = out[:, 1, 0] = (c * c - s * s) * b + c * s * (d - a)
    return np.column_stack((c * dx + s * dy, c * dy - s * dx)), out


class JointGaussian:
    """The joint Gaussian over pose and landmarks (world frame), stored so that prediction, copies and
    reading a few landmarks cost what they touch.

    Kept: the pose mean (3,) and covariance (3, 3), current; the landmark means (2N,) and the
    covariance ``base`` (3 + 2N, 3 + 2N) as of the last update; and ``lift`` (3, 3), the product of
    the motion Jacobians of the predictions since, so that the current pose–landmark cross
    covariance is ``lift · base[pose, landmarks]`` (motion leaves the landmark block alone). A copy
    shares the large arrays (O(1)); they are read-only to everyone, and an update writes the new
    covariance into ``base`` itself only while no other live copy holds it — into a new array
    otherwise, in the same single pass (no clone first).

    The equations are filterpy's ``ExtendedKalmanFilter`` over the whole state — ``P ← F P Fᵀ + Q``
    with F the identity off the pose, and per observation the Joseph-form update with its optimal
    gain, which equals ``P − P Hᵀ S⁻¹ H P`` — evaluated on the non-zero columns of F and H only
    (``tests/estimators/test_ekf_slam.py`` holds the two equal to 1e-12).

    Args:
        state: the mean (3 + 2N,): pose (m, m, rad), then landmarks (m), world frame.
        cov: its covariance (3 + 2N, 3 + 2N), symmetric.
    """

    def __init__(self, state: np.ndarray, cov: np.ndarray):
        state = np.array(state, dtype=float)
        cov = np.array(cov, dtype=float)
        if cov.shape != (len(state), len(state)) or (len(state) - POSE_DIM) % 2:
            raise ValueError(f"a joint state (3 + 2N,) and its covariance, got {state.shape} and {cov.shape}")
        self.pose = state[:POSE_DIM].copy()
        self.pose_cov = cov[:POSE_DIM, :POSE_DIM].copy()
        # Landmarks correlated with the pose or with another landmark; the others are independent
        # 2 × 2 blocks, and stay so until observed (their rows of every update are exactly zero).
        n = (len(state) - POSE_DIM) // 2
        rows = cov[POSE_DIM:].reshape(n, 2, -1).copy()
        rows[np.arange(n), :, POSE_DIM + 2 * np.arange(n)] = 0.0
        rows[np.arange(n), :, POSE_DIM + 2 * np.arange(n) + 1] = 0.0
        self._coupled = rows.any(axis=(1, 2))
        self._set(state[POSE_DIM:], cov)

    def _set(self, landmark_means: np.ndarray, base: np.ndarray) -> None:
        landmark_means.setflags(write=False)
        base.setflags(write=False)
        if getattr(self, "base", None) is not base:  # a new array: the twins keep the old one among themselves
            holders = getattr(self, "_holders", None)
            if holders is not None:
                holders.discard(self)
            self._holders = weakref.WeakSet([self])  # the Gaussians sharing ``base``
        self.landmark_means = landmark_means
        self.base = base
        self.lift = np.eye(POSE_DIM)

    def _writable(self, fill: bool) -> np.ndarray:
        """An array to write the next ``base`` into: ``base`` itself while no live twin shares it,
        else a new one — a copy of ``base`` if ``fill``, else uninitialised."""
        if len(self._holders) > 1:
            return self.base.copy() if fill else np.empty_like(self.base)
        self.base.setflags(write=True)
        return self.base

    @property
    def n_landmarks(self) -> int:
        return len(self.landmark_means) // 2

    def twin(self) -> JointGaussian:
        """An independent copy, O(1): the shared arrays are never written."""
        new = shallow_copy(self)
        new.pose, new.pose_cov, new.lift = self.pose.copy(), self.pose_cov.copy(), self.lift.copy()
        self._holders.add(new)
        return new

    # --- reading ---------------------------------------------------------------------------------
    def cross(self, landmarks: Sequence[int] | np.ndarray | None = None) -> np.ndarray:
        """The current pose–landmark cross covariance (3, 2L) of some landmarks (default all), O(L)."""
        if landmarks is None:
            return self.lift @ self.base[:POSE_DIM, POSE_DIM:]
        return self.lift @ self.base[:POSE_DIM, _columns(landmarks)]

    @property
    def mean(self) -> np.ndarray:
        """The whole mean (3 + 2N,), a new array, O(N)."""
        return np.concatenate((self.pose, self.landmark_means))

    @property
    def cov(self) -> np.ndarray:
        """The whole current covariance (3 + 2N, 3 + 2N), a new array, O(N²)."""
        out = self.base.copy()
        cross = self.cross()
        out[:POSE_DIM, :POSE_DIM] = self.pose_cov
        out[:POSE_DIM, POSE_DIM:] = cross
        out[POSE_DIM:, :POSE_DIM] = cross.T
        return out

    def _landmark_blocks(self, landmarks: Sequence[int] | None):
        """Means (L, 2), Σ_pl (3, 2L) and Σ_ll (2L, 2L) of some landmarks (None: all, as views)."""
        if landmarks is None:
            return self.landmark_means.reshape(-1, 2), self.cross(), self.base[POSE_DIM:, POSE_DIM:]
        cols = _columns(landmarks)
        return self.landmark_means[cols - POSE_DIM].reshape(-1, 2), self.cross(landmarks), self.base[np.ix_(cols, cols)]

    def robot_frame(self, landmarks: Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Robot-frame means (L, 2) and joint covariance (2L, 2L) of some landmarks (default all), O(L²)."""
        means, cross, block = self._landmark_blocks(landmarks)
        return robot_frame_moments(self.pose, self.pose_cov, means, cross, block)

    def robot_frame_logdet(self) -> float:
        """ln det of the 2N × 2N robot-frame covariance of all landmarks; NaN if it is not positive
        definite. O(s³ + N) for the s landmarks ever correlated (observed): the rotation is
        orthogonal, so it is ln det C′ (:func:`_centred`), and C′ is the landmark block plus a rank-6
        term, so (the matrix determinant lemma) with C′ = Σ_ll + M Nᵀ,

            ln det C′ = ln det Σ_ll + ln det(I₆ + Nᵀ Σ_ll⁻¹ M),

        where Σ_ll is the dense block of the correlated landmarks beside the independent 2 × 2 blocks
        of the others (a Cholesky factor of the first, closed forms for the rest). Up to
        :data:`_DIRECT_LOGDET_UP_TO` landmarks, a Cholesky factor of C′ itself is cheaper."""
        n = self.n_landmarks
        means, cross, block = self._landmark_blocks(None)
        if n <= _DIRECT_LOGDET_UP_TO:
            try:
                chol = np.linalg.cholesky(_centred(self.pose, self.pose_cov, means, cross, block)[2])
            except np.linalg.LinAlgError:
                return math.nan
            return 2.0 * float(np.sum(np.log(np.diagonal(chol))))
        offset = means - self.pose[:2]
        v = np.zeros((n, 2, POSE_DIM))
        v[:, 0, 0] = v[:, 1, 1] = -1.0
        v[:, 0, 2] = offset[:, 1]
        v[:, 1, 2] = -offset[:, 0]
        v = v.reshape(2 * n, POSE_DIM)
        x = cross.T
        left, right = np.hstack((v @ self.pose_cov + x, v)), np.hstack((v, x))  # C′ = Σ_ll + left · rightᵀ
        solved = np.empty_like(left)  # Σ_ll⁻¹ · left
        coupled = np.flatnonzero(self._coupled)
        alone = np.flatnonzero(~self._coupled)
        logdet = 0.0
        if coupled.size:
            cols = _columns(coupled)
            try:
                chol = np.linalg.cholesky(self.base[np.ix_(cols, cols)])
            except np.linalg.LinAlgError:
                return math.nan
            logdet += 2.0 * float(np.sum(np.log(np.diagonal(chol))))
            rows = cols - POSE_DIM
            solved[rows] = np.linalg.solve(self.base[np.ix_(cols, cols)], left[rows])
        if alone.size:
            j = POSE_DIM + 2 * alone
            a, b, d = self.base[j, j], self.base[j, j + 1], self.base[j + 1, j + 1]
            det = a * d - b * b
            if not np.all(det > 0.0) or not np.all(a > 0.0):
                return math.nan
            logdet += float(np.sum(np.log(det)))
            top, bottom = left[2 * alone], left[2 * alone + 1]
            solved[2 * alone] = (d[:, None] * top - b[:, None] * bottom) / det[:, None]
            solved[2 * alone + 1] = (a[:, None] * bottom - b[:, None] * top) / det[:, None]
        sign, small = np.linalg.slogdet(np.eye(2 * POSE_DIM) + right.T @ solved)
        return logdet + float(small) if sign > 0 else math.nan

    def robot_frame_blocks(self) -> tuple[np.ndarray, np.ndarray]:
        """Robot-frame means (N, 2) and the 2 × 2 covariance of every landmark (N, 2, 2), O(N)."""
        rows = POSE_DIM + 2 * np.arange(self.n_landmarks)
        diagonal = np.empty((len(rows), 2, 2))
        diagonal[:, 0, 0] = self.base[rows, rows]
        diagonal[:, 0, 1] = self.base[rows, rows + 1]
        diagonal[:, 1, 0] = self.base[rows + 1, rows]
        diagonal[:, 1, 1] = self.base[rows + 1, rows + 1]
        return robot_frame_marginals(self.pose, self.pose_cov, self.landmark_means.reshape(-1, 2),
                                     self.cross(), diagonal)

    # --- changing --------------------------------------------------------------------------------
    def predict_control(self, v: float, omega: float, dt: float, control_cov: np.ndarray) -> None:
        """Predict one step of the motion model (forward ``v·dt``, then turn ``ω·dt``) with control
        noise ``control_cov`` (2, 2), Jacobians at the prior heading, O(1):
        ``Σ_pp ← F Σ_pp Fᵀ + G Q Gᵀ``, the cross covariance ``← F ·`` (carried in ``lift``)."""
        c, s = math.cos(self.pose[2]), math.sin(self.pose[2])
        F = np.eye(POSE_DIM)
        F[0, 2], F[1, 2] = -v * dt * s, v * dt * c
        G = np.array([[dt * c, 0.0], [dt * s, 0.0], [0.0, dt]])
        self.pose_cov = F @ self.pose_cov @ F.T + G @ effective_control_cov(v, omega, control_cov) @ G.T
        self.lift = F @ self.lift
        self.pose = pose_step(self.pose, v, omega, dt)

    def update(self, observations: Sequence[Observation]) -> None:
        """Fold in robot-frame observations one after another (each linearised at the mean the
        previous ones left, as sequential EKF updates are), with one O(n²) pass at the end.

        Each observation of landmark j touches the five columns c = (pose, l_j) of H: with
        ``B = P[:, c] H_cᵀ`` (n, m) and ``S = H_c P[c, c] H_cᵀ + R = L Lᵀ``, the update is
        ``x ← x + B S⁻¹ y`` and ``P ← P − W Wᵀ`` with ``W = B L⁻ᵀ``. The columns a later
        observation needs are read through the W's so far (O(n·m) each); ``P`` itself is written
        once, ``base − [W…][W…]ᵀ`` with the pose rows from the current pose blocks. Cost
        O(n·M²) for the M measurement rows, plus the O(n²) pass.

        Raises:
            EstimatorError: if the state becomes non-finite (naming the observation); the
                Gaussian is then left as it was.
        """
        if not observations:
            return
        n_l = len(self.landmark_means)
        cross = self.cross()  # the current Σ_pL (3, 2N)
        state = np.concatenate((self.pose, self.landmark_means))
        factors: list[np.ndarray] = []  # the W of each observation, (n, m)
        for obs in observations:
            j = POSE_DIM + 2 * obs.landmark
            cols = np.array([0, 1, 2, j, j + 1])
            # P_prev[:, c]: the pose columns from the current pose blocks, the landmark's from base.
            columns = np.empty((POSE_DIM + n_l, 5))
            columns[:POSE_DIM, :POSE_DIM] = self.pose_cov
            columns[POSE_DIM:, :POSE_DIM] = cross.T
            columns[:POSE_DIM, POSE_DIM:] = cross[:, j - POSE_DIM:j - POSE_DIM + 2]
            columns[POSE_DIM:, POSE_DIM:] = self.base[POSE_DIM:, j:j + 2]
            if factors:
                done = np.hstack(factors)
                columns -= done @ done[cols].T
            r, h = _robot_frame_jacobian_of(state[:POSE_DIM], state[j:j + 2])
            if obs.kind == "stereo":
                predicted, jac = r, h
                residual = np.asarray(obs.value, dtype=float) - predicted
            else:
                jac = bearing_jacobian(r, obs.origin) @ h  # (1, 5)
                residual = np.atleast_1d(angle_residual(np.asarray(obs.value, dtype=float), bearing(r, obs.origin)))
            b = columns @ jac.T  # (n, m)
            s = jac @ b[cols] + np.asarray(obs.noise, dtype=float)
            root = _inverse_cholesky(0.5 * (s + s.T))  # L⁻¹
            w = b @ root.T  # B L⁻ᵀ
            state = state + w @ (root @ residual)
            if not (np.all(np.isfinite(w)) and np.all(np.isfinite(state))):
                raise EstimatorError(
                    f"the joint EKF became non-finite after a {obs.kind} observation of landmark {obs.landmark + 1}: "
                    f"{np.asarray(obs.value).tolist()} (noise {np.asarray(obs.noise).tolist()})"
                )
            factors.append(w)
        w = np.hstack(factors)
        pose_rows = np.hstack((self.pose_cov, cross)) - w[:POSE_DIM] @ w.T  # P_new[pose, :]
        coupled = self._coupled.copy()
        coupled[[obs.landmark for obs in observations]] = True
        self._coupled = coupled
        base = _subtract_outer(self.base, w, self._writable(fill=False))
        base[:POSE_DIM, :] = pose_rows
        base[:, :POSE_DIM] = pose_rows.T
        self.pose = state[:POSE_DIM].copy()
        self.pose_cov = pose_rows[:, :POSE_DIM].copy()
        self._set(state[POSE_DIM:].copy(), base)

    def assign(self, pose: np.ndarray, landmarks: Sequence[int], means: np.ndarray, joint: np.ndarray) -> None:
        """Replace the pose and some landmarks by a new joint Gaussian of them — mean ``pose`` (3,)
        and ``means`` (L, 2), covariance ``joint`` (3 + 2L, 3 + 2L) — computed elsewhere (the
        smoother's marginals). The other landmarks keep their means and blocks; they must be
        uncorrelated with the pose and with these landmarks (their cross blocks stay zero). O(L²)
        in place, O(n²) if a live twin shares ``base``."""
        rows = np.concatenate((np.arange(POSE_DIM), _columns(landmarks)))
        coupled = self._coupled.copy()
        coupled[np.asarray(landmarks, dtype=np.intp)] = True
        self._coupled = coupled
        base = self._writable(fill=True)
        base[np.ix_(rows, rows)] = joint
        landmark_means = self.landmark_means.copy()
        landmark_means[rows[POSE_DIM:] - POSE_DIM] = np.asarray(means, dtype=float).reshape(-1)
        self.pose = np.array(pose, dtype=float)
        self.pose_cov = np.array(joint[:POSE_DIM, :POSE_DIM])
        self._set(landmark_means, base)


def _inverse_cholesky(s: np.ndarray) -> np.ndarray:
    """L⁻¹ for the lower Cholesky factor L of a small SPD matrix (closed form for 1 × 1 and 2 × 2,
    the sizes of a bearing and a stereo innovation); NaN if it is not positive definite."""
    if s.shape == (1, 1):
        return np.array([[1.0 / math.sqrt(s[0, 0])]]) if s[0, 0] > 0.0 else np.full((1, 1), math.nan)
    if s.shape == (2, 2):
        a, b, d = float(s[0, 0]), float(s[1, 0]), float(s[1, 1])
        if not a > 0.0:
            return np.full((2, 2), math.nan)
        l00 = math.sqrt(a)
        l10 = b / l00
        rest = d - l10 * l10
        if not rest > 0.0:
            return np.full((2, 2), math.nan)
        l11 = math.sqrt(rest)
        return np.array([[1.0 / l00, 0.0], [-l10 / (l00 * l11), 1.0 / l11]])
    try:
        return np.linalg.inv(np.linalg.cholesky(s))
    except np.linalg.LinAlgError:
        return np.full_like(s, np.nan)


#: Landmarks up to which :meth:`JointGaussian.robot_frame_logdet` factors the whole 2N × 2N matrix.
_DIRECT_LOGDET_UP_TO = 32

#: Elements of ``W Wᵀ`` formed at a time by :func:`_subtract_outer` (512 KB).
_CHUNK = 1 << 16


def _subtract_outer(a: np.ndarray, w: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``out = a − w wᵀ`` for a (n, n) and w (n, k), a block of rows at a time, so no n × n
    temporary is made (``out`` may be ``a``). A fresh n × n array for each update would cost as much
    as the arithmetic: the allocator hands large blocks back to the system, and faulting them in
    again dominates at hundreds of landmarks."""
    n = len(a)
    rows = max(1, _CHUNK // n)
    wt = np.ascontiguousarray(w.T)
    scratch = np.empty((min(rows, n), n))
    for i in range(0, n, rows):
        block = scratch[:min(rows, n - i)]
        np.matmul(w[i:i + rows], wt, out=block)
        np.subtract(a[i:i + rows], block, out=out[i:i + rows])
    return out


def _columns(landmarks: Sequence[int] | np.ndarray) -> np.ndarray:
    """State rows of landmarks' (x, y): shape (2L,)."""
    return (POSE_DIM + 2 * np.asarray(landmarks, dtype=np.intp)[:, None] + np.arange(2)).reshape(-1)


def _robot_frame_jacobian_of(pose: np.ndarray, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``r = R(θ)ᵀ(l − p)`` of one landmark and its Jacobian in (x, y, θ, l_x, l_y): (2,), (2, 5)."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = point[0] - pose[0], point[1] - pose[1]
    rx, ry = c * dx + s * dy, -s * dx + c * dy
    return np.array([rx, ry]), np.array([[-c, -s, ry, c, s], [s, -c, -rx, -s, c]])


class JointBeliefBase(BeliefBase):
    """A belief held as a :class:`JointGaussian` (world frame). Subclasses return it from
    :meth:`_gaussian` and call :meth:`_changed` after every change of it.

    Everything the loop and the policy read is derived from it here: the robot-frame landmarks
    (O(N), cached until the next change — the loop, the navigator and the policy all ask each step),
    any landmarks' joint block (O(L²)), the joint entropy (O(N³), cached) and the joint MI on the
    landmarks a decision can involve.
    """

    #: Caches, read-only arrays shared by copies; None until asked for.
    _blocks_cache: tuple[np.ndarray, np.ndarray] | None = None
    _entropy_cache: float | None = None

    def _gaussian(self) -> JointGaussian:  # pragma: no cover - abstract
        """The joint world-frame Gaussian, as it stands."""
        raise NotImplementedError

    def _changed(self) -> None:
        """Forget the cached robot-frame belief (call after every change of the Gaussian)."""
        self._blocks_cache = None
        self._entropy_cache = None

    @property
    def n_landmarks(self) -> int:
        return self._gaussian().n_landmarks

    def _blocks(self) -> tuple[np.ndarray, np.ndarray]:
        if self._blocks_cache is None:
            means, covs = self._gaussian().robot_frame_blocks()
            means.setflags(write=False)  # shared by copies and callers: nobody may change it
            covs.setflags(write=False)
            self._blocks_cache = (means, covs)
        return self._blocks_cache

    def landmarks(self) -> tuple[np.ndarray, np.ndarray]:
        """Robot-frame means (N, 2) and per-landmark covariances (N, 2, 2), O(N)."""
        means, covs = self._blocks()
        return means.copy(), covs.copy()

    def marginal(self, landmarks: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """Robot-frame means (L, 2) and joint covariance (2L, 2L) of the given landmarks, O(L²)."""
        check_scored(landmarks, self.n_landmarks)
        return self._gaussian().robot_frame(landmarks)

    def robot_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """All landmarks in the current robot frame: means (N, 2), m, joint covariance (2N, 2N), m²,
        O(N²)."""
        return self._gaussian().robot_frame()

    def entropy(self) -> float:
        """Differential entropy of the *joint* landmark belief (2N-dimensional), nats; lower than
        the sum of the marginal entropies by the information the landmarks share through the pose.
        O(s³ + N) for the s landmarks observed so far (:meth:`JointGaussian.robot_frame_logdet`;
        cached until a change)."""
        if self._entropy_cache is None:
            gaussian = self._gaussian()
            dim = 2 * gaussian.n_landmarks
            self._entropy_cache = 0.5 * (dim * math.log(2.0 * math.pi * math.e) + gaussian.robot_frame_logdet())
        return self._entropy_cache

    def information_gains(
        self, landmarks: Sequence[int], rig: Rig, samples: int, rng: np.random.Generator
    ) -> np.ndarray:
        """The joint MI (:func:`~gazefg.reward.joint.joint_information_gains`) on the scored
        landmarks and those within reach of a camera (:data:`REACH_SIGMAS`; all of them up to
        :data:`DRAW_ALL_UP_TO`): O(N) to find those (vectorised, on the cached per-landmark
        blocks), then O(L²) for their joint block and the reward's cost on L landmarks, whatever N
        is."""
        means, covs = self._blocks()
        check_scored(landmarks, len(means))
        if len(means) <= DRAW_ALL_UP_TO:
            chosen = np.arange(len(means))
        else:
            reach = within_reach(means, covs, rig, REACH_SIGMAS)
            reach[list(landmarks)] = True
            chosen = np.flatnonzero(reach)  # in index order: all of them is exactly the dense reward
        block_means, block = self._gaussian().robot_frame(chosen)
        targets = np.searchsorted(chosen, landmarks)
        return joint_information_gains(block_means, block, targets.tolist(), rig, samples, rng, chosen)

    def copy(self):
        """O(1) (subclasses twin their Gaussian, also O(1))."""
        # The shallow copy shares the caches: immutable once computed, sharing them is safe.
        return _copy.copy(self)
