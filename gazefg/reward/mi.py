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
from .gaussian import cholesky, inv, kl_shift_terms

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
    powers: np.ndarray  # (C,): 2**c, to turn "which cameras see it" into one integer code
    column_by_code: np.ndarray  # (2**C,): observation column of each code (0: nothing)
    pair_counts: tuple[int, ...]
    counts: np.ndarray  # (S,): the pair counts as floats, and their square roots
    root_counts: np.ndarray
    stereo_w_inv_chol: np.ndarray  # W⁻¹·chol(W)
    stereo_w_inv: np.ndarray
    stereo_info: np.ndarray  # (S, 2, 2): n·W⁻¹ for each pair count n


@lru_cache(maxsize=16)
def _constants(rig: Rig) -> _RigConstants:
    n_cam = len(rig.cameras)
    # Cameras at the same place measure the same bearing: score that observation set once.
    origins, camera_origin = np.unique(rig.camera_offsets, axis=0, return_inverse=True)
    camera_origin = np.asarray(camera_origin, dtype=np.intp).reshape(-1)
    pair_counts = tuple(sorted({k * (k - 1) // 2 for k in range(2, n_cam + 1)}))
    by_code = np.zeros(2**n_cam, dtype=np.intp)
    for code in range(1, 2**n_cam):
        seen = [c for c in range(n_cam) if code >> c & 1]
        n = len(seen)
        by_code[code] = 1 + camera_origin[seen[0]] if n == 1 else 1 + len(origins) + pair_counts.index(n * (n - 1) // 2)
    w_inv = np.linalg.inv(rig.stereo_cov)
    return _RigConstants(
        origins,
        2 ** np.arange(n_cam),
        by_code,
        pair_counts,
        np.array(pair_counts, dtype=float),
        np.sqrt(np.array(pair_counts, dtype=float)),
        w_inv @ np.linalg.cholesky(rig.stereo_cov),
        w_inv,
        np.multiply.outer(np.array(pair_counts, dtype=float), w_inv),
    )


def draw_positions(means: np.ndarray, covs: np.ndarray, n_modes: int, samples: int,
                   rng: np.random.Generator) -> np.ndarray:
    """K independent draws per landmark and mode from N(μ, Σ): shape (L, K, M, 2)."""
    L = len(means)
    n = rng.standard_normal((L, samples * n_modes, 2))
    chol = cholesky(covs)[:, None]  # (L, 1, 2, 2); components keep numpy off its slow tiny-matmul path
    x = means[:, None, 0] + chol[..., 0, 0] * n[..., 0]
    y = means[:, None, 1] + chol[..., 1, 0] * n[..., 0] + chol[..., 1, 1] * n[..., 1]
    return np.stack((x, y), axis=-1).reshape(L, samples, n_modes, 2)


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
    column = const.column_by_code[rig.visible_per_mode(draws) @ const.powers]  # (L, K, M)

    # Bearings from each distinct origin: H = [−dy, dx]/‖d‖² at the mean (models.bearing_jacobian),
    # the innovation wrapped. Written per component: numpy's batched matmul is slow on 2-vectors.
    U, S = len(const.origins), len(const.pair_counts)
    dx = means[:, None, 0] - const.origins[:, 0]  # (L, U)
    dy = means[:, None, 1] - const.origins[:, 1]
    r2 = np.maximum(dx * dx + dy * dy, 1e-12)
    h = np.stack((-dy / r2, dx / r2), axis=-1)  # (L, U, 2)
    inv_var = 1.0 / rig.bearing_var
    info = np.empty((L, U + S, 2, 2))
    info[:, :U] = inv_var * h[..., :, None] * h[..., None, :]
    info[:, U:] = const.stereo_info
    bx = draws[..., 0, None] - const.origins[:, 0]  # (L, K, M, U)
    by = draws[..., 1, None] - const.origins[:, 1]
    innovation = wrap_angle(np.arctan2(by, bx) + np.sqrt(rig.bearing_var) * rng.standard_normal((L, K, M, 1))
                            - np.arctan2(dy, dx)[:, None, None])
    eta = np.empty((L, K, M, U + S, 2))
    eta[..., :U, :] = (inv_var * innovation)[..., None] * h[:, None, None]

    # Stereo: n independent looks at the point with noise W each carry exactly the information of
    # their average, one look with noise W/n: Λ = n·W⁻¹ and η = n·W⁻¹(z̄ − μ), z̄ = x + chol(W/n)·ν.
    nu = rng.standard_normal((L, K, M, S, 2))
    ex, ey = draws[..., 0, None] - means[:, None, None, 0, None], draws[..., 1, None] - means[:, None, None, 1, None]
    w, a, n, root_n = const.stereo_w_inv, const.stereo_w_inv_chol, const.counts, const.root_counts
    eta[..., U:, 0] = n * (w[0, 0] * ex + w[0, 1] * ey) + root_n * (a[0, 0] * nu[..., 0] + a[0, 1] * nu[..., 1])
    eta[..., U:, 1] = n * (w[1, 0] * ex + w[1, 1] * ey) + root_n * (a[1, 0] * nu[..., 0] + a[1, 1] * nu[..., 1])
    return HypotheticalObservations(column, info, eta, const.pair_counts)


def landmark_kl_samples(
    means: np.ndarray, covs: np.ndarray, rig: Rig, samples: int, rng: np.random.Generator
) -> np.ndarray:
    """Per-draw KL(posterior ‖ prior) of independent 2-D landmark beliefs, for every mode.

    With the posterior mean shifted by ``δ = Σ_post η``, the KL of each draw is
    ``c_v + ½·ηᵀ (Σ_post Σ⁻¹ Σ_post) η`` with ``c_v`` the mean-free part: one small matrix per
    (landmark, observation set), then a quadratic form per draw.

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
    B = (post @ prior_info @ post)[:, None, None]  # (L, 1, 1, V, 2, 2)
    ex, ey = hyp.info_vector[..., 0], hyp.info_vector[..., 1]  # (L, K, M, V)
    kl = const[:, None, None] + 0.5 * (B[..., 0, 0] * ex * ex + 2.0 * B[..., 0, 1] * ex * ey + B[..., 1, 1] * ey * ey)
    chosen = hyp.column[..., None] == np.arange(1, kl.shape[-1] + 1)  # a draw yields one set, or none
    return np.sum(kl * chosen, axis=-1)


def landmark_information_gains(
    means: np.ndarray, covs: np.ndarray, rig: Rig, samples: int, rng: np.random.Generator
) -> np.ndarray:
    """Monte-Carlo MI (nats) of every mode for independent 2-D landmark beliefs: shape (L, M)."""
    return landmark_kl_samples(means, covs, rig, samples, rng).mean(axis=1)
