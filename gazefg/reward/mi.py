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
from .gaussian import cholesky, information_update_kl_2d

__all__ = ["HypotheticalObservations", "hypothetical_observations", "draw_positions", "landmark_kl_samples",
           "landmark_information_gains"]


@dataclass(frozen=True, eq=False)
class HypotheticalObservations:
    """What each drawn landmark position would yield in its mode, in information form.

    Every draw yields one *observation set* — its column: 0 = nothing; ``1 + u`` = a bearing from
    the u-th distinct camera position (U of them; the paper's cameras all sit at the origin: U = 1);
    ``1 + U + s`` = ``pair_counts[s]`` stereo points. Linearised at the belief mean as the EKF does,
    a set adds ``Λ`` to the inverse covariance and ``η = Hᵀ R⁻¹ (z − h(μ))`` to the information
    vector; the posterior mean moves by ``Σ_post η``.

    Attributes:
        column: shape (L, K, M) int — each draw's observation set.
        info_matrix: Λ of every column, shape (L, 1 + U + S, 2, 2), m⁻²; column 0 is zero.
        info_vector: η of each draw's own set, shape (L, K, M, 2), m⁻¹; zero where nothing is seen.
    """

    column: np.ndarray
    info_matrix: np.ndarray
    info_vector: np.ndarray


_TURN = np.array([-1.0, 1.0])  # (dy, dx) · _TURN = (−dy, dx)


@dataclass(frozen=True, eq=False)
class _RigConstants:
    """What the reward needs of a rig on every call, computed once per rig."""

    origins: np.ndarray  # (U, 2): the distinct camera positions bearings are measured from
    powers: np.ndarray  # (C,): 2**c, to turn "which cameras see it" into one integer code
    column_by_code: np.ndarray  # (2**C,): observation set of each code
    bearing_scale: np.ndarray  # (1 + U + S,) float: 1/σβ² for bearing columns, 0 elsewhere
    origin_of: np.ndarray  # (1 + U + S,) int: the origin of a bearing column (0 elsewhere)
    pairs_of: np.ndarray  # (1 + U + S,) float: the stereo pair count of a column (0 elsewhere)
    stereo_w_inv: np.ndarray  # (2, 2): W⁻¹
    stereo_w_inv_chol: np.ndarray  # (2, 2): W⁻¹·chol(W)
    stereo_diag: tuple[np.ndarray, np.ndarray] | None  # the diagonals (2,) of both when W is diagonal
    info_template: np.ndarray  # (1, 1 + U + S, 2, 2): n·W⁻¹ in the stereo columns, zero elsewhere
    # A centred rig whose cameras share one range sees by direction alone: between consecutive cone
    # edges (``breaks``, sorted, rad) every mode's observation set is fixed (``sector_columns``,
    # (len(breaks) + 1, M); row i holds for directions in (breaks[i−1], breaks[i]], rows 0 and last for
    # the sector across ±π), so one arctan2 and one search replace a cone test per camera and mode.
    breaks: np.ndarray | None
    sector_columns: np.ndarray | None
    range_sq: float  # r_max², m² (used with ``breaks`` only)
    mode_order: np.ndarray  # (M,): 0 … M − 1


@lru_cache(maxsize=16)
def _constants(rig: Rig) -> _RigConstants:
    n_cam = len(rig.cameras)
    powers = 2 ** np.arange(n_cam)
    # Cameras at the same place measure the same bearing: one observation set for them.
    origins, camera_origin = np.unique(rig.camera_offsets, axis=0, return_inverse=True)
    camera_origin = np.asarray(camera_origin, dtype=np.intp).reshape(-1)
    U = len(origins)
    pair_counts = tuple(sorted({k * (k - 1) // 2 for k in range(2, n_cam + 1)}))
    by_code = np.zeros(2**n_cam, dtype=np.intp)
    for code in range(1, 2**n_cam):
        seen = [c for c in range(n_cam) if code >> c & 1]
        n = len(seen)
        by_code[code] = 1 + camera_origin[seen[0]] if n == 1 else 1 + U + pair_counts.index(n * (n - 1) // 2)
    columns = 1 + U + len(pair_counts)
    bearing_scale = np.zeros(columns)
    bearing_scale[1 : 1 + U] = 1.0 / rig.bearing_var
    origin_of = np.zeros(columns, dtype=np.intp)
    origin_of[1 : 1 + U] = np.arange(U)
    pairs_of = np.zeros(columns)
    pairs_of[1 + U :] = pair_counts
    w_inv = np.linalg.inv(rig.stereo_cov)
    w_inv_chol = w_inv @ np.linalg.cholesky(rig.stereo_cov)
    template = np.zeros((1, columns, 2, 2))
    template[0, 1 + U :] = np.multiply.outer(np.array(pair_counts, dtype=float), w_inv)
    centred = bool(U == 1 and not origins.any())
    ranges = {c.range_m for c in rig.cameras}
    breaks = sectors = None
    if centred and len(ranges) == 1:
        half = np.array([c.fov_rad / 2.0 for c in rig.cameras])
        breaks = np.unique(wrap_angle(rig.gazes[..., None] + np.multiply.outer(half, [-1.0, 1.0])))
        across = wrap_angle(breaks[-1] + (2.0 * np.pi - (breaks[-1] - breaks[0])) / 2.0)  # inside the ±π sector
        middle = np.concatenate(([across], (breaks[:-1] + breaks[1:]) / 2.0, [across]))
        probe = 0.5 * min(ranges) * np.column_stack((np.cos(middle), np.sin(middle)))[:, None, :]
        sectors = by_code[rig.visible_per_mode(probe) @ powers]  # the rig's own cone test
    diagonal = rig.stereo_cov[0, 1] == 0 and rig.stereo_cov[1, 0] == 0
    return _RigConstants(
        origins, powers, by_code, bearing_scale, origin_of, pairs_of, w_inv, w_inv_chol,
        (np.diag(w_inv).copy(), np.diag(w_inv_chol).copy()) if diagonal else None, template, breaks, sectors,
        min(ranges) ** 2, np.arange(len(rig.mode_names)),
    )


def draw_positions(means: np.ndarray, covs: np.ndarray, n_modes: int, samples: int,
                   rng: np.random.Generator) -> np.ndarray:
    """K independent draws per landmark and mode from N(μ, Σ): shape (L, K, M, 2)."""
    L = len(means)
    n = rng.standard_normal((L, samples * n_modes, 2))
    chol = cholesky(covs)[:, None]  # (L, 1, 2, 2); by columns: numpy's matmul is slow on tiny matrices
    out = means[:, None, :] + n[..., :1] * chol[..., 0] + n[..., 1:] * chol[..., 1]
    return out.reshape(L, samples, n_modes, 2)


def hypothetical_observations(
    rig: Rig, means: np.ndarray, draws: np.ndarray, rng: np.random.Generator
) -> HypotheticalObservations:
    """Apply the rig's observation rule and sensor model to drawn positions, noise from ``rng``.

    Args:
        rig: cameras, modes and sensor noise.
        means: belief means (L, 2), robot frame, m — where the observations are linearised.
        draws: drawn true positions (L, K, M, 2), robot frame, m: the draws of mode m are tested
            against mode m's cones.
        rng: source of the observation noise (drawn after the caller's position draws): a bearing
            noise (L, K, M) and a stereo noise (L, K, M, 2) per draw, whatever it yields.
    """
    L, K, M, _ = draws.shape
    const = _constants(rig)
    U = len(const.origins)
    x, y = draws[..., 0], draws[..., 1]
    if const.breaks is not None:
        direction = np.arctan2(y, x)  # (L, K, M), also each draw's bearing
        column = const.sector_columns[np.searchsorted(const.breaks, direction), const.mode_order]
        column = np.where(x * x + y * y <= const.range_sq, column, 0)
    else:
        column = const.column_by_code[rig.visible_per_mode(draws) @ const.powers]  # (L, K, M)

    # Bearings: H = [−dy, dx]/‖d‖² at the mean (models.bearing_jacobian), the innovation wrapped.
    # Written per component, and gathered per draw only when the cameras sit at several places:
    # numpy's batched matmul and fancy indexing cost more than the arithmetic on these tiny arrays.
    d = means[:, None, :] - const.origins  # (L, U, 2)
    r2 = np.maximum(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1], 1e-12)
    h = d[..., ::-1] * (_TURN / r2[..., None])  # (L, U, 2): [−dy, dx]/‖d‖²
    info = const.info_template.repeat(L, axis=0)  # (L, 1 + U + S, 2, 2): stereo columns filled
    info[:, 1 : 1 + U] = h[..., :, None] * (h[..., None, :] / rig.bearing_var)
    predicted = np.arctan2(d[..., 1], d[..., 0])  # (L, U)
    noise = np.sqrt(rig.bearing_var) * rng.standard_normal((L, K, M))
    if U == 1:  # broadcast the one origin's prediction and H over the draws
        at_mean, h_of = predicted[:, :1, None], h[:, None]
        if const.breaks is None:
            direction = np.arctan2(y - const.origins[0, 1], x - const.origins[0, 0])
    else:
        lane = np.arange(L)[:, None, None]
        origin = const.origin_of[column]  # (L, K, M): each draw's bearing origin
        at_mean, h_of = predicted[lane, origin], h[lane, origin]
        direction = np.arctan2(y - const.origins[origin, 1], x - const.origins[origin, 0])
    innovation = wrap_angle(direction + noise - at_mean)
    along = (const.bearing_scale[column] * innovation)[..., None] * h_of  # (L, K, M, 2)

    # Stereo: n looks with noise W each carry exactly the information of their average, one look with
    # noise W/n: Λ = n·W⁻¹ and η = n·W⁻¹(z̄ − μ) with z̄ = x + chol(W/n)·ν. n = 0 off stereo columns.
    nu = rng.standard_normal((L, K, M, 2))
    n = const.pairs_of[column][..., None]
    error = draws - means[:, None, None, :]
    if const.stereo_diag is not None:  # the usual W = diag(σx², σy²): elementwise, no matmul
        w_inv, w_inv_chol = const.stereo_diag
        along += n * (w_inv * error) + np.sqrt(n) * (w_inv_chol * nu)
    else:
        along += n * (error @ const.stereo_w_inv.T) + np.sqrt(n) * (nu @ const.stereo_w_inv_chol.T)
    return HypotheticalObservations(column, info, along)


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
    table = information_update_kl_2d(covs, hyp.info_matrix)  # (L, 1 + V, 4): c, B₀₀, B₀₁, B₁₁
    table[:, 0] = 0.0  # column 0, nothing seen: exactly no information, not the closed form's rounding
    g = table[np.arange(len(means))[:, None, None], hyp.column]  # (L, K, M, 4); column 0 gives 0
    ex, ey = hyp.info_vector[..., 0], hyp.info_vector[..., 1]
    return g[..., 0] + 0.5 * (g[..., 1] * ex * ex + 2.0 * g[..., 2] * ex * ey + g[..., 3] * ey * ey)


def landmark_information_gains(
    means: np.ndarray, covs: np.ndarray, rig: Rig, samples: int, rng: np.random.Generator
) -> np.ndarray:
    """Monte-Carlo MI (nats) of every mode for independent 2-D landmark beliefs: shape (L, M)."""
    return landmark_kl_samples(means, covs, rig, samples, rng).sum(axis=1) / samples  # = mean, without its overhead
