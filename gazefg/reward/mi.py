"""Monte-Carlo mutual information of a gaze mode, as docs/model.md describes it.

For each landmark and mode: draw K positions from the landmark's belief; the rig says which cameras
would contain each drawn position and so which observations it would yield (nothing, one bearing, or
one stereo point per camera pair); those observations (the drawn position through the sensor model
plus noise) update the belief hypothetically, and KL(posterior ‖ prior) is taken in closed form. The
gain of the mode is the average over its K draws; a draw inside no cone contributes 0.

Each mode gets its own K draws, as in the paper's estimator. (Sharing one set of draws across modes —
common random numbers — compares modes with less noise, but explores less and completes the
course less often: docs/studies.md.)
All modes and landmarks are still scored in one vectorised pass.

The hypothetical observations are expressed in *information form* on the landmark's robot-frame
position, linearised at the belief mean as the EKF does: observation set v adds ``Λ_v`` (2, 2) to the
inverse covariance and, for a draw, ``η = Hᵀ R⁻¹ (z − h(μ))`` (2,) to the information vector. Every
observation set then has the same shapes, so all are scored in one batch, and a joint estimator can
lift ``Λ`` and ``η`` into its own state with its Jacobian. For a landmark's own 2-D belief the KL
needs only a few numbers per observation set and one quadratic form per draw
(:func:`landmark_kl_samples`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from .._fastpath import bearing_linearisations, cholesky, draw_kl, index_grids, kl_tables
from ..errors import EstimatorError
from ..models import BEARING_FLOOR_M2, wrap_angle
from ..rig import Rig

__all__ = ["HypotheticalObservations", "hypothetical_observations", "draw_positions", "landmark_kl_samples",
           "landmark_information_gains"]


class HypotheticalObservations(NamedTuple):
    """What each drawn landmark position would yield in its mode.

    Every draw yields one *observation set* — its column: 0 = nothing; ``1 + u`` = a bearing from
    the u-th distinct camera position (U of them; the paper's cameras all sit at the origin: U = 1);
    ``1 + U + s`` = ``pair_counts[s]`` stereo points. Linearised at the belief mean as the EKF does,
    a set adds ``Λ`` to the inverse covariance and ``η = Hᵀ R⁻¹ (z − h(μ))`` to the information
    vector (:attr:`info_matrix`, :attr:`info_vector`); the posterior mean moves by ``Σ_post η``.
    A draw's η is kept in factors: a bearing's ``ι·Hᵀ/σβ²`` with ι its innovation, or n stereo points'
    ``W⁻¹ξ`` with ξ the sum of their n innovations ``z_i − μ``.

    Attributes:
        column: shape (L, K, M) int — each draw's observation set.
        bearing_jacobian: H of a bearing from each camera position at the belief mean, shape
            (L, U, 2), rad/m.
        innovation: each draw's wrapped bearing innovation ι, shape (L, K, M), rad; it counts only
            where the draw's column is a bearing.
        stereo_sum: ξ of each draw, components first: shape (2, L, K, M), m; zero off stereo columns.
        pairs: the stereo pair count n of every column, shape (1 + U + S,); 0 off stereo columns.
        stereo_info: W⁻¹, shape (2, 2), m⁻².
        bearing_var: σβ², rad².
    """

    column: np.ndarray
    bearing_jacobian: np.ndarray
    innovation: np.ndarray
    stereo_sum: np.ndarray
    pairs: np.ndarray
    stereo_info: np.ndarray
    bearing_var: float

    def _bearing_info(self) -> np.ndarray:
        """``Hᵀ/σβ²`` of every column, (L, 1 + U + S, 2); zero off the bearing columns."""
        L, U, _ = self.bearing_jacobian.shape
        out = np.zeros((L, len(self.pairs), 2))
        out[:, 1 : 1 + U] = self.bearing_jacobian / self.bearing_var
        return out

    @property
    def info_matrix(self) -> np.ndarray:
        """Λ of every column, shape (L, 1 + U + S, 2, 2), m⁻²; column 0 is zero."""
        L, U, _ = self.bearing_jacobian.shape
        out = np.repeat((self.pairs[:, None, None] * self.stereo_info)[None], L, axis=0)  # n·W⁻¹
        h = self.bearing_jacobian
        out[:, 1 : 1 + U] = h[..., :, None] * h[..., None, :] / self.bearing_var
        return out

    @property
    def info_vector(self) -> np.ndarray:
        """η of each draw's own set, shape (L, K, M, 2), m⁻¹; zero where nothing is seen."""
        lane = np.arange(len(self.column))[:, None, None]
        return (self.innovation[..., None] * self._bearing_info()[lane, self.column]
                + np.moveaxis(self.stereo_sum, 0, -1) @ self.stereo_info.T)


_MODE_SHIFT = 4.0 * np.pi  # separates the modes' runs of cone edges (see _RigConstants)


@dataclass(frozen=True, eq=False)
class _RigConstants:
    """What the reward needs of a rig on every call, computed once per rig."""

    origins: np.ndarray  # (U, 2): the distinct camera positions bearings are measured from
    centred: bool  # one camera position, the robot's origin
    powers: np.ndarray  # (C,): 2**c, to turn "which cameras see it" into one integer code
    column_by_code: np.ndarray  # (2**C,): observation set of each code
    origin_of: np.ndarray  # (1 + U + S,) int: the origin of a bearing column (0 elsewhere)
    pairs_of: np.ndarray  # (1 + U + S,) float: the stereo pair count n of a column (0 elsewhere)
    root_pairs_chol: np.ndarray  # (2, 2, 1 + U + S): √n·C, C = chol(W), for every column
    stereo_info: np.ndarray  # (2, 2): W⁻¹
    correlated: bool  # C₁₀ ≠ 0
    bearing_std: float  # σβ, rad
    # A centred rig whose cameras share one range sees by direction alone: between consecutive cone
    # edges every mode's observation set is fixed, so one arctan2 and one search replace a cone test
    # per camera and mode. With B sorted edges, sector i of mode m holds directions in (edge[i−1],
    # edge[i]] (sectors 0 and B: across ±π); its observation set is ``sector_columns[m·(B + 1) + i]``,
    # and that index is where ``direction + 4π·m`` falls among ``breaks``: the edges of every mode
    # shifted by 4π·m, each mode's run closed by a sentinel at 2π + 4π·m.
    breaks: np.ndarray | None
    sector_columns: np.ndarray | None
    range_sq: float  # r_max², m² (used with ``breaks`` only)


def _constants(rig: Rig) -> _RigConstants:
    """The rig's constants: cached for a rig of modes; built afresh (without the cone lookup, whose
    tables grow with the number of gazes) for a rig of candidate gazes, made once per decision."""
    return _rig_constants(rig, lookup=False) if rig.shared_draws else _cached_constants(rig)


@lru_cache(maxsize=16)
def _cached_constants(rig: Rig) -> _RigConstants:
    return _rig_constants(rig, lookup=True)


def _rig_constants(rig: Rig, lookup: bool) -> _RigConstants:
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
    origin_of = np.zeros(columns, dtype=np.intp)
    origin_of[1 : 1 + U] = np.arange(U)
    pairs_of = np.zeros(columns)
    pairs_of[1 + U :] = pair_counts
    chol = np.linalg.cholesky(rig.stereo_cov)
    centred = bool(U == 1 and not origins.any())
    ranges = {c.range_m for c in rig.cameras}
    breaks = sectors = None
    if lookup and centred and len(ranges) == 1:
        half = np.array([c.fov_rad / 2.0 for c in rig.cameras])
        breaks = np.unique(wrap_angle(rig.gazes[..., None] + np.multiply.outer(half, [-1.0, 1.0])))
        across = wrap_angle(breaks[-1] + (2.0 * np.pi - (breaks[-1] - breaks[0])) / 2.0)  # inside the ±π sector
        middle = np.concatenate(([across], (breaks[:-1] + breaks[1:]) / 2.0, [across]))
        probe = 0.5 * min(ranges) * np.column_stack((np.cos(middle), np.sin(middle)))[:, None, :]
        sectors = by_code[rig.visible_per_mode(probe) @ powers].T.reshape(-1)  # the rig's own cone test
        sectors = np.append(sectors, 0)  # a NaN direction searches past every edge: it sees nothing
        runs = np.append(breaks, 2.0 * np.pi)
        breaks = np.concatenate([runs + _MODE_SHIFT * m for m in range(len(rig.mode_names))])
    return _RigConstants(
        origins, centred, powers, by_code, origin_of, pairs_of, np.multiply.outer(chol, np.sqrt(pairs_of)),
        np.linalg.inv(rig.stereo_cov), bool(chol[1, 0]), float(np.sqrt(rig.bearing_var)), breaks, sectors,
        min(ranges) ** 2,
    )


def draw_positions(means: np.ndarray, covs: np.ndarray, n_modes: int, samples: int,
                   rng: np.random.Generator, shared: bool = False) -> np.ndarray:
    """K independent draws per landmark and mode from N(μ, Σ): shape (L, K, M, 2); ``shared``: K draws
    per landmark, the same for every mode (common random numbers)."""
    L = len(means)
    factors = np.array([cholesky(c) for c in covs.tolist()]).swapaxes(-1, -2).copy()  # Lᵀ, contiguous
    draws = rng.standard_normal((L, samples * (1 if shared else n_modes), 2)) @ factors
    draws += means[:, None, :]
    if shared:
        return np.repeat(draws[:, :, None, :], n_modes, axis=2)
    return draws.reshape(L, samples, n_modes, 2)


def _normal(rng: np.random.Generator, shape: tuple[int, ...], shared: bool) -> np.ndarray:
    """Standard normal draws of ``shape`` (L, K, M, ...); ``shared``: the same for every mode m."""
    if not shared:
        return rng.standard_normal(shape)
    one = rng.standard_normal(shape[:2] + (1,) + shape[3:])
    return np.repeat(one, shape[2], axis=2)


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
    # Written per component on contiguous (L, K, M) arrays: on arrays this small numpy's per-call
    # overhead is the whole cost, and strided or broadcast operands cost two to three times more.
    L, K, M, _ = draws.shape
    const = _constants(rig)
    U = len(const.origins)
    lane, shift, _ = index_grids(L, K, M, len(const.pairs_of), _MODE_SHIFT)
    xy = draws.transpose(3, 0, 1, 2).copy()  # (2, L, K, M)
    x, y = xy[0], xy[1]
    if const.breaks is not None:
        direction = np.arctan2(y, x)  # (L, K, M), also each draw's bearing
        column = const.sector_columns[const.breaks.searchsorted(direction + shift)]
        r2 = x * x
        r2 += y * y
        column[r2 > const.range_sq] = 0
    else:
        column = const.column_by_code[rig.visible_per_mode(draws) @ const.powers]  # (L, K, M)

    # Bearings: models.bearing_jacobian and models.bearing at the mean, per landmark and camera position
    jacobian_rows, predicted_rows = bearing_linearisations(means.tolist(), const.origins.tolist(), BEARING_FLOOR_M2)
    jacobian = np.array(jacobian_rows).reshape(L, U, 2)
    predicted = np.array(predicted_rows).reshape(L, U)
    noise = _normal(rng, (L, K, M), rig.shared_draws)
    noise *= const.bearing_std
    if U == 1:
        if const.breaks is None:
            direction = np.arctan2(y - const.origins[0, 1], x - const.origins[0, 0])
        noise -= predicted[:, 0][lane]
    else:
        origin = const.origin_of[column]  # (L, K, M): each draw's bearing origin
        direction = np.arctan2(y - const.origins[origin, 1], x - const.origins[origin, 0])
        noise -= predicted.reshape(-1)[U * lane + origin]
    noise += direction
    innovation = wrap_angle(noise, out=noise)

    # Stereo: n looks z_i = x + C·ν_i (C = chol(W)) sum to ξ = n·(x − μ) + √n·C·ν (ν standard normal),
    # exactly the information of n separate looks: Λ = n·W⁻¹, η = W⁻¹ξ. n = 0 off stereo columns.
    nu = _normal(rng, (L, K, M, 2), rig.shared_draws)
    nu_x, nu_y = nu[..., 0], nu[..., 1]
    n = const.pairs_of[column]
    stereo_sum = np.empty_like(xy)
    sx, sy = stereo_sum[0], stereo_sum[1]
    np.subtract(x, means[:, 0][lane], out=sx)
    sx *= n
    sx += nu_x * const.root_pairs_chol[0, 0][column]
    np.subtract(y, means[:, 1][lane], out=sy)
    sy *= n
    sy += nu_y * const.root_pairs_chol[1, 1][column]
    if const.correlated:
        sy += nu_x * const.root_pairs_chol[1, 0][column]
    return HypotheticalObservations(column, jacobian, innovation, stereo_sum, const.pairs_of, const.stereo_info,
                                    rig.bearing_var)


def _kl_tables(covs: np.ndarray, hyp: HypotheticalObservations, rig: Rig) -> np.ndarray:
    """c, q, E₀₀, E₀₁ + E₁₀, E₁₁ of every (landmark l, observation set v) at index l·V + v, shape
    (5, L·V), V = 1 + U + S the observation sets (:class:`HypotheticalObservations`); set 0 (nothing
    seen) is zero."""
    U = hyp.bearing_jacobian.shape[1]
    return np.array(kl_tables(covs.tolist(), hyp.bearing_jacobian.tolist(), hyp.bearing_var, rig.stereo_cov.tolist(),
                              hyp.pairs[1 + U :].tolist()))


def landmark_kl_samples(
    means: np.ndarray, covs: np.ndarray, rig: Rig, samples: int, rng: np.random.Generator
) -> np.ndarray:
    """Per-draw KL(posterior ‖ prior) of independent 2-D landmark beliefs, for every mode.

    Each draw's KL is ``c + q·ι²`` if it yields a bearing with innovation ι, ``c + ξᵀEξ`` if it
    yields stereo points summing to ξ, and 0 if nothing (:func:`~gazefg._fastpath.bearing_update_kl`,
    :func:`~gazefg._fastpath.stereo_update_kl`): a few numbers per (landmark, observation set),
    then a quadratic form per draw.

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
    L, M = len(means), len(rig.mode_names)
    if means.shape != (L, 2) or covs.shape != (L, 2, 2):
        raise ValueError(f"landmark beliefs need means (L, 2) and covariances (L, 2, 2), got {means.shape} and "
                         f"{covs.shape}")
    draws = draw_positions(means, covs, M, samples, rng, rig.shared_draws)
    hyp = hypothetical_observations(rig, means, draws, rng)
    # Read at each draw's flat index l·V + column: one gather per table, contiguous results.
    at = hyp.column + index_grids(L, samples, M, len(hyp.pairs), _MODE_SHIFT)[2]
    c, q, e00, e01, e11 = _kl_tables(covs, hyp, rig).take(at, axis=1)
    return draw_kl(c, q, e00, e01, e11, hyp.innovation, hyp.stereo_sum[0], hyp.stereo_sum[1])


def landmark_information_gains(
    means: np.ndarray, covs: np.ndarray, rig: Rig, samples: int, rng: np.random.Generator,
    landmarks: Sequence[int] | None = None,
) -> np.ndarray:
    """Monte-Carlo MI (nats) of every mode for independent 2-D landmark beliefs: shape (L, M).

    Args:
        means, covs, rig, samples, rng: as for :func:`landmark_kl_samples`; ``samples`` ≥ 1 (checked
            where it is configured, :class:`~gazefg.policy.ActivePolicy`).
        landmarks: the indices of these L landmarks in the caller's belief, for error messages
            (default 0 … L − 1).
    Raises:
        EstimatorError: if a gain is not finite — a landmark's mean or covariance is not finite, or
            its covariance is not positive semi-definite (its draws come out NaN).
    """
    gains = landmark_kl_samples(means, covs, rig, samples, rng).sum(axis=1) / samples  # = mean, without its overhead
    if not np.isfinite(gains).all():
        bad = np.flatnonzero(~np.isfinite(gains).all(axis=1))
        ids = [int(landmarks[b]) + 1 if landmarks is not None else int(b) + 1 for b in bad]
        raise EstimatorError(
            f"the MI reward of landmark {', '.join(map(str, ids))} is not finite: its belief is not a Gaussian "
            f"(mean {np.asarray(means)[bad].tolist()}, covariance {np.asarray(covs)[bad].tolist()})"
        )
    return gains
