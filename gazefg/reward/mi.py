"""Monte-Carlo mutual information of a gaze mode, as SPEC.md describes it.

For each landmark and mode: draw K positions from the landmark's belief; the rig says which cameras
would contain each drawn position and so which observations it would yield (nothing, one bearing, or
one stereo point per camera pair); those observations (the drawn position through the sensor model
plus noise) update the belief hypothetically, and KL(posterior ‖ prior) is taken in closed form. The
gain of the mode is the average over its K draws; a draw inside no cone contributes 0.

Each mode gets its own K draws, as in the paper's estimator. (Sharing one set of draws across modes —
common random numbers — compares modes with less noise, but measurably explores less: it visited all
four landmarks of "prior-off" in 64 of 100 runs against 80 of 100 with independent draws; see README.)
All modes and landmarks are still scored in one vectorised pass.

The hypothetical observations are expressed in *information form* on the landmark's robot-frame
position, linearised at the belief mean as the EKF does: observation set v adds ``Λ_v`` (2, 2) to the
inverse covariance and, for a draw, ``η = Hᵀ R⁻¹ (z − h(μ))`` (2,) to the information vector. Every
observation set then has the same shapes, so all are scored in one batch, and a joint estimator can
lift ``Λ`` and ``η`` into its own state with its Jacobian.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..models import wrap_angle
from ..rig import Rig
from .gaussian import cholesky, inv, kl_of_shift, kl_shift_terms

__all__ = ["HypotheticalObservations", "hypothetical_observations", "draw_positions", "landmark_kl_samples",
           "landmark_information_gains"]


@dataclass(frozen=True, eq=False)
class HypotheticalObservations:
    """What each drawn landmark position would yield in its mode, in information form.

    With U distinct camera positions and S distinct numbers of stereo pairs there are V = U + S
    observation sets: set ``u < U`` is a bearing from position u, set ``U + s`` is
    ``pair_counts[s]`` stereo points. (The paper's cameras all sit at the origin: U = 1, S = 2.)

    Attributes:
        column: shape (L, K, M) int — 0 when the draw is in no cone of its mode, else ``1 + v``.
        info_matrix: Λ, shape (L, V, 2, 2), m⁻² — ``Hᵀ R⁻¹ H`` at the belief mean.
        info_vector: η, shape (L, K, M, V, 2), m⁻¹ — ``Hᵀ R⁻¹ (z − h(μ))`` for each draw.
        pair_counts: the distinct numbers of stereo pairs, ascending (the paper's rig: (1, 3)).
    """

    column: np.ndarray
    info_matrix: np.ndarray
    info_vector: np.ndarray
    pair_counts: tuple[int, ...]


@dataclass(frozen=True, eq=False)
class _RigConstants:
    """What the reward needs of a rig on every call, computed once per rig."""

    origins: np.ndarray  # (U, 2): the distinct camera positions bearings are measured from
    column_by_camera: np.ndarray  # (C,): observation column of a draw seen by that camera alone
    column_by_count: np.ndarray  # (C + 1,): observation column of a draw seen by n ≥ 2 cameras
    pair_counts: tuple[int, ...]
    pair_slots: list[int]  # index into the running sum of stereo looks: n pairs → n − 1
    stereo_chol_t: np.ndarray  # chol(W)ᵀ
    stereo_w_inv: np.ndarray
    stereo_info: np.ndarray  # (S, 2, 2): n·W⁻¹ for each pair count n


@lru_cache(maxsize=16)
def _constants(rig: Rig) -> _RigConstants:
    n_cam = len(rig.cameras)
    # Cameras at the same place measure the same bearing: score that observation set once.
    origins, camera_origin = np.unique(rig.camera_offsets, axis=0, return_inverse=True)
    pair_counts = tuple(sorted({k * (k - 1) // 2 for k in range(2, n_cam + 1)}))
    by_count = np.zeros(n_cam + 1, dtype=np.intp)
    for n in range(2, n_cam + 1):
        by_count[n] = 1 + len(origins) + pair_counts.index(n * (n - 1) // 2)
    w_inv = np.linalg.inv(rig.stereo_cov)
    return _RigConstants(
        origins,
        1 + np.asarray(camera_origin, dtype=np.intp).reshape(-1),
        by_count,
        pair_counts,
        [n - 1 for n in pair_counts],
        np.linalg.cholesky(rig.stereo_cov).T,
        w_inv,
        np.multiply.outer(np.array(pair_counts, dtype=float), w_inv),
    )


def draw_positions(means: np.ndarray, covs: np.ndarray, n_modes: int, samples: int,
                   rng: np.random.Generator) -> np.ndarray:
    """K independent draws per landmark and mode from N(μ, Σ): shape (L, K, M, 2)."""
    L = len(means)
    normal = rng.standard_normal((L, samples * n_modes, 2)) @ np.swapaxes(cholesky(covs), -1, -2)
    return (means[:, None, :] + normal).reshape(L, samples, n_modes, 2)


def hypothetical_observations(
    rig: Rig, means: np.ndarray, draws: np.ndarray, rng: np.random.Generator
) -> HypotheticalObservations:
    """Apply the rig's observation rule and sensor model to drawn positions, noise from ``rng``.

    Args:
        rig: cameras, modes and sensor noise.
        means: belief means (L, 2), robot frame, m — where the observations are linearised.
        draws: drawn true positions (L, K, M, 2), robot frame, m: the draws of mode m are tested
            against mode m's cones.
        rng: source of the observation noise (drawn after the caller's position draws).
    """
    L, K, M, _ = draws.shape
    const = _constants(rig)

    # Which cameras contain each draw in its mode, and so which observation set it yields.
    seen = rig.visible_per_mode(draws)  # (L, K, M, C)
    n_seen = seen.sum(axis=-1)
    column = np.where(n_seen == 1, const.column_by_camera[np.argmax(seen, axis=-1)], const.column_by_count[n_seen])

    # Bearings from each distinct origin: H (1, 2) at the mean (models.bearing_jacobian), the
    # innovation wrapped.
    d_mean = means[:, None, :] - const.origins  # (L, U, 2)
    H = np.stack((-d_mean[..., 1], d_mean[..., 0]), axis=-1) / np.maximum(
        np.sum(d_mean * d_mean, axis=-1, keepdims=True), 1e-12)  # (L, U, 2)
    inv_var = 1.0 / rig.bearing_var
    lam_b = inv_var * H[..., :, None] * H[..., None, :]  # (L, U, 2, 2)
    d_draw = draws[..., None, :] - const.origins  # (L, K, M, U, 2)
    innovation = wrap_angle(
        np.arctan2(d_draw[..., 1], d_draw[..., 0])
        + np.sqrt(rig.bearing_var) * rng.standard_normal((L, K, M, 1))
        - np.arctan2(d_mean[..., 1], d_mean[..., 0])[:, None, None]
    )  # (L, K, M, U)
    eta_b = (inv_var * innovation)[..., None] * H[:, None, None]  # (L, K, M, U, 2)

    # Stereo: n independent looks at the point; information adds up, so n pairs give n·W⁻¹.
    n_max = max(const.pair_counts, default=1)
    looks = (draws - means[:, None, None, :])[..., None, :] + rng.standard_normal((L, K, M, n_max, 2)) @ const.stereo_chol_t
    eta_s = np.cumsum(looks, axis=-2)[..., const.pair_slots, :] @ const.stereo_w_inv  # (L, K, M, S, 2)
    lam_s = np.broadcast_to(const.stereo_info, (L,) + const.stereo_info.shape)

    return HypotheticalObservations(
        column,
        np.concatenate((lam_b, lam_s), axis=1),
        np.concatenate((eta_b, eta_s), axis=-2),
        const.pair_counts,
    )


def landmark_kl_samples(
    means: np.ndarray, covs: np.ndarray, rig: Rig, samples: int, rng: np.random.Generator
) -> np.ndarray:
    """Per-draw KL(posterior ‖ prior) of independent 2-D landmark beliefs, for every mode.

    Args:
        means: belief means (L, 2), robot frame, m.
        covs: belief covariances (L, 2, 2), m².
        rig: cameras, modes and sensor noise.
        samples: K, the number of Monte-Carlo draws per landmark and mode.
        rng: the source of the draws (positions first, then observation noise).
    Returns:
        shape (L, K, M), nats: entry (l, k, m) is the KL of draw k of mode m; the gain of each mode
        is the mean over axis 1.
    """
    means = np.asarray(means, dtype=float)
    covs = np.asarray(covs, dtype=float)
    draws = draw_positions(means, covs, len(rig.mode_names), samples, rng)
    hyp = hypothetical_observations(rig, means, draws, rng)
    prior_info = inv(covs)[:, None]  # (L, 1, 2, 2)
    post = inv(prior_info + hyp.info_matrix)  # (L, V, 2, 2)
    const, _ = kl_shift_terms(post, covs[:, None], prior_info)
    shift = (post[:, None, None] @ hyp.info_vector[..., None])[..., 0]  # posterior − prior mean (L, K, M, V, 2)
    table = np.zeros(hyp.column.shape + (1 + post.shape[1],))
    table[..., 1:] = kl_of_shift(const[:, None, None], prior_info[:, None, None], shift)
    return np.take_along_axis(table, hyp.column[..., None], axis=-1)[..., 0]


def landmark_information_gains(
    means: np.ndarray, covs: np.ndarray, rig: Rig, samples: int, rng: np.random.Generator
) -> np.ndarray:
    """Monte-Carlo MI (nats) of every mode for independent 2-D landmark beliefs: shape (L, M)."""
    return landmark_kl_samples(means, covs, rig, samples, rng).mean(axis=1)
