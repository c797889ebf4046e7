"""What the joint estimators share: a Gaussian over the robot pose and all landmarks, answered in the
current robot frame.

The joint state is ``s = (x, y, θ, l₁x, l₁y, …, l_Nx, l_Ny)`` (3 + 2N) in the *world* frame, which
is the robot frame at the start of the episode (the priors the estimators are built from are given
there, and the start pose is (0, 0, 0)). A landmark seen from the robot is

    r_j = R(θ)ᵀ (l_j − p),

so every robot-frame landmark position depends on the one shared pose: their joint covariance
``J Σ Jᵀ`` (2N × 2N) has cross terms, which is what the per-landmark EKF drops. The MI reward is
computed on that joint robot-frame Gaussian (:mod:`gazefg.reward.joint`).
"""

from __future__ import annotations

import copy as _copy
from collections.abc import Sequence

import numpy as np
from scipy.linalg import block_diag

from ..belief import BeliefBase, check_scored
from ..models import gaussian_entropy, to_robot_frame
from ..reward.joint import joint_information_gains
from ..rig import Rig

__all__ = ["POSE_DIM", "initial_moments", "robot_frame_jacobian", "robot_frame_joint", "JointBeliefBase"]

#: Length of the pose part of the joint state: (x, y, θ).
POSE_DIM = 3


def initial_moments(means: np.ndarray, covs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The joint world-frame Gaussian at the start of an episode: the pose (0, 0, 0), known exactly,
    then the landmark priors, independent of one another.

    Args:
        means: landmark prior means, shape (N, 2), m (the start robot frame is the world frame).
        covs: their covariances, shape (N, 2, 2), m².
    Returns:
        the mean (3 + 2N,) and the block-diagonal covariance (3 + 2N, 3 + 2N).
    """
    state = np.concatenate((np.zeros(POSE_DIM), np.asarray(means, dtype=float).reshape(-1)))
    return state, block_diag(np.zeros((POSE_DIM, POSE_DIM)), *np.asarray(covs, dtype=float))


def robot_frame_jacobian(state: np.ndarray, landmarks: Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Robot-frame positions of landmarks and their Jacobian with respect to the joint state.

    Args:
        state: joint world-frame state (3 + 2N,): pose (m, m, rad), then landmarks (m).
        landmarks: which landmarks (default: all N), L of them.
    Returns:
        ``r`` shape (L, 2), m, and ``J = ∂r/∂s`` shape (2L, 3 + 2N): ``−Rᵀ`` on the position,
        ``(r_y, −r_x)`` on the heading and ``Rᵀ`` on the landmark's own coordinates.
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
    """The joint belief in the current robot frame, linearised at the mean.

    Args:
        state: joint world-frame mean (3 + 2N,).
        cov: its covariance (3 + 2N, 3 + 2N).
    Returns:
        landmark means (N, 2), m, and their joint covariance ``J Σ Jᵀ`` (2N, 2N), m².
    """
    r, jac = robot_frame_jacobian(state)
    joint = jac @ cov @ jac.T
    return r, 0.5 * (joint + joint.T)


class JointBeliefBase(BeliefBase):
    """A belief held as a joint world-frame Gaussian. Subclasses return its mean and covariance from
    :meth:`_joint_moments` and call :meth:`_changed` after every change of them.

    Everything the loop and the policy read is derived from those moments here: the robot-frame
    landmarks (cached until the next change — the loop, the navigator and the policy all ask each
    step), the joint entropy and the joint MI.
    """

    #: The robot-frame belief (means, joint covariance), read-only arrays; None until asked for.
    _robot_cache: tuple[np.ndarray, np.ndarray] | None = None

    def _joint_moments(self) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - abstract
        """The joint world-frame mean (3 + 2N,) and covariance (3 + 2N, 3 + 2N)."""
        raise NotImplementedError

    def _changed(self) -> None:
        """Forget the cached robot-frame belief (call after every change of the joint moments)."""
        self._robot_cache = None

    def robot_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """All landmarks in the current robot frame: means (N, 2), m, joint covariance (2N, 2N), m²."""
        if self._robot_cache is None:
            means, joint = robot_frame_joint(*self._joint_moments())
            means.setflags(write=False)  # shared by copies and callers: nobody may change it
            joint.setflags(write=False)
            self._robot_cache = (means, joint)
        return self._robot_cache

    @property
    def n_landmarks(self) -> int:
        return (len(self._joint_moments()[0]) - POSE_DIM) // 2  # the state: the pose, then 2 per landmark

    def landmarks(self) -> tuple[np.ndarray, np.ndarray]:
        means, joint = self.robot_frame()
        n = len(means)
        blocks = joint.reshape(n, 2, n, 2)[np.arange(n), :, np.arange(n), :]
        return means.copy(), blocks

    def entropy(self) -> float:
        """Differential entropy of the *joint* landmark belief (2N-dimensional), nats; lower than
        the sum of the marginal entropies by the information the landmarks share through the pose."""
        return float(gaussian_entropy(self.robot_frame()[1]))

    def information_gains(
        self, landmarks: Sequence[int], rig: Rig, samples: int, rng: np.random.Generator
    ) -> np.ndarray:
        means, joint = self.robot_frame()
        check_scored(landmarks, len(means))
        return joint_information_gains(means, joint, list(landmarks), rig, samples, rng)

    def copy(self):
        # The shallow copy shares the robot-frame cache: immutable once computed, sharing it is safe.
        return _copy.copy(self)
