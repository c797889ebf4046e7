"""Monte-Carlo mutual information of a gaze mode on a *joint* Gaussian belief over landmarks.

A joint estimator (robot pose + landmarks) answers in the current robot frame with one Gaussian over
the landmark positions, mean (L, 2) and covariance (2L, 2L): the cross covariances come from the
shared robot pose. The MI of a mode about target landmark t is then

    I(L_t; Z | mode) = E_z[ KL( p(l_t | z) ‖ p(l_t) ) ],

where z holds what *every* landmark the mode would see yields — seeing landmark j ≠ t informs t
through the cross covariance. Monte-Carlo, as :mod:`gazefg.reward.mi` does it for one landmark:

1. K joint draws of the L landmark positions per mode (independent across modes);
2. the rig's observation rule and sensor model turn each landmark's draw into observations, in
   information form at the belief mean (:func:`~gazefg.reward.mi.hypothetical_observations`: Λ per
   observation set, η per draw) — the same code the per-landmark EKF's reward uses;
3. the joint Gaussian is updated hypothetically. The observations are on robot-frame landmark
   positions, which are this belief's own coordinates, so Λ and η enter the joint information as
   block-diagonal terms (the lift into the state is the identity; for a belief over pose and world
   landmarks it would be the Jacobian of the robot-frame position, with the same result — see
   ``tests/reward/test_joint_reward.py``);
4. the KL of the target's 2-D marginal is taken in closed form (:mod:`gazefg.reward.gaussian`).

Only the landmarks some draw actually sees take part, and the posterior covariance depends only on
*which* observation set each of them yields, so it is computed once per distinct pattern:
with S the seen landmarks and Λ_S their block-diagonal information,

    G = C_tS (I + Λ_S C_SS)⁻¹,   Σ_t,post = C_tt − G Λ_S C_St,   μ_t,post − μ_t = G η_S

(Woodbury with Λ_S possibly singular: a bearing adds rank one).

Which landmarks need to take part at all: the targets, and those a draw could see. A landmark whose
k-σ ellipse misses every camera's cone in every mode is seen by a draw with probability below
exp(−k²/2) (the tail of a χ² with 2 degrees of freedom), so the belief passes the reward only the
landmarks :func:`within_reach` (and the targets): the marginal of those is exact, and the
decision's cost depends on them alone, not on the size of the map. With all landmarks within reach
the draws are exactly those of the whole belief.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import numpy as np

from ..errors import EstimatorError
from ..models import wrap_angle
from ..rig import Rig
from .gaussian import kl_of_shift, kl_shift_terms
from .mi import hypothetical_observations

__all__ = ["joint_kl_samples", "joint_information_gains", "block_indices", "within_reach"]


def block_indices(landmarks: np.ndarray) -> np.ndarray:
    """Rows of landmarks' (x, y) coordinates in a stacked (2N,) vector: shape (len(landmarks), 2)."""
    return 2 * np.asarray(landmarks, dtype=np.intp)[:, None] + np.arange(2)


def within_reach(means: np.ndarray, covs: np.ndarray, rig: Rig, sigmas: float) -> np.ndarray:
    """Which landmarks a draw could put inside some camera's cone in some mode of ``rig``: those
    whose k-σ ellipse ``{x: (x − μ)ᵀ Σ⁻¹ (x − μ) ≤ k²}`` (k = ``sigmas``) may meet a cone. A draw
    outside that ellipse has probability exp(−k²/2) (2 degrees of freedom), so a landmark left out
    is seen by a draw with at most that probability. Two lower bounds on the Mahalanobis distance
    from μ to the cones decide, either one above k leaving the landmark out:

    - to the disc of each camera's range: ``‖o − μ‖_Σ − r/√λ_min(Σ)`` (elongated ellipses — far
      landmarks, uncertain along the line of sight's normal — are judged by their narrow side);
    - to the cones themselves: the Euclidean distance over ``√λ_max(Σ)``.

    O(N), vectorised; the cone distances only for landmarks the first bound keeps.

    Args:
        means: robot-frame means (N, 2), m; covs: their covariances (N, 2, 2), m².
        rig: the cameras (positions, ranges, angles of view) and the modes' gazes.
        sigmas: k.
    Returns:
        (N,) bool; True also where a mean or covariance is not finite or not positive definite (the
        reward then reports it).
    """
    means = np.asarray(means, dtype=float)
    covs = np.asarray(covs, dtype=float)
    a, b, d = covs[:, 0, 0], 0.5 * (covs[:, 0, 1] + covs[:, 1, 0]), covs[:, 1, 1]
    spread = np.sqrt(0.25 * (a - d) ** 2 + b * b)
    largest, smallest = 0.5 * (a + d) + spread, 0.5 * (a + d) - spread  # λ of each 2 × 2
    det = a * d - b * b
    out = np.zeros(len(means), dtype=bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        for (cx, cy), reach in _discs(rig):  # each camera position with the longest range there
            ox, oy = cx - means[:, 0], cy - means[:, 1]
            whitened = np.sqrt((d * ox * ox - 2.0 * b * ox * oy + a * oy * oy) / det)
            out |= ~(whitened - reach / np.sqrt(smallest) > sigmas)  # True for NaN
    margin = sigmas * np.sqrt(largest)
    close = np.flatnonzero(out & (smallest > 0.0) & np.isfinite(margin) & np.isfinite(means).all(axis=1))
    if close.size:
        out[close] = (_cone_distance(means[close], rig) <= margin[close, None]).any(axis=1)
    return out


@lru_cache(maxsize=16)
def _discs(rig: Rig) -> tuple[tuple[tuple[float, float], float], ...]:
    """The distinct camera positions of ``rig`` (m) and the longest range of a camera at each (m)."""
    reach: dict[tuple[float, float], float] = {}
    for camera, offset in zip(rig.cameras, rig.camera_offsets.tolist()):
        reach[tuple(offset)] = max(reach.get(tuple(offset), 0.0), camera.range_m)
    return tuple(reach.items())


def _cone_distance(points: np.ndarray, rig: Rig) -> np.ndarray:
    """Distance (m) from robot-frame points (P, 2) to each camera's cone in each mode: (P, M·C).
    The cone of a camera at o with gaze g, half-angle h and range r is the sector
    ``{o + ρ(cos φ, sin φ): ρ ≤ r, |φ − g| ≤ h}``; outside its angle the nearest point is on an edge."""
    half = np.array([c.fov_rad / 2.0 for c in rig.cameras])  # (C,)
    ranges = np.array([c.range_m for c in rig.cameras])
    gaze = rig.gazes  # (M, C)
    d = points[:, None, None, :] - rig.camera_offsets[None, None, :, :]  # (P, 1, C, 2)
    rho = np.hypot(d[..., 0], d[..., 1])  # (P, 1, C)
    phi = np.abs(wrap_angle(np.arctan2(d[..., 1], d[..., 0]) - gaze))  # (P, M, C)
    inside = np.maximum(rho - ranges, 0.0)
    edges = []
    for side in (-1.0, 1.0):
        angle = gaze + side * half
        ux, uy = np.cos(angle), np.sin(angle)
        t = np.clip(d[..., 0] * ux + d[..., 1] * uy, 0.0, ranges)
        edges.append(np.hypot(d[..., 0] - t * ux, d[..., 1] - t * uy))
    dist = np.where((phi <= half) | (half >= np.pi), inside, np.minimum(*edges))
    return dist.reshape(len(points), -1)


def joint_kl_samples(
    means: np.ndarray, cov: np.ndarray, targets: Sequence[int], rig: Rig, samples: int, rng: np.random.Generator,
    landmarks: Sequence[int] | None = None,
) -> np.ndarray:
    """Per-draw KL(posterior ‖ prior) of each target landmark's marginal, for every mode.

    Args:
        means: belief means of the L landmarks taking part, robot frame, shape (L, 2), m.
        cov: their joint covariance, shape (2L, 2L), m², rows ordered (x₁, y₁, x₂, y₂, …).
        targets: positions (in ``means``) of the landmarks whose information is scored, T of them.
        rig: cameras, modes and sensor noise.
        samples: K, the number of joint draws per mode.
        rng: the source of the draws (positions first, then observation noise), consumed in the
            same order as :func:`~gazefg.reward.mi.landmark_kl_samples`: with L = 1 and a
            positive-definite ``cov`` both give the same numbers (a singular one, which that function
            scores as a degenerate Gaussian, is an error here).
        landmarks: the indices of these L landmarks in the caller's belief, for error messages
            (default 0 … L − 1).
    Returns:
        shape (T, K, M), nats: entry (t, k, m) is the KL of target t after draw k of mode m; the
        gain of each mode is the mean over axis 1. A draw in which no landmark is seen gives 0.
    Raises:
        EstimatorError: if a mean or covariance entry is not finite, or ``cov`` is not positive definite.

    Cost: the Cholesky factor of ``cov`` (O(L³)), K·M joint draws (O(K·M·L²)), the observation
    rule on each (O(K·M·L)) and a 2s × 2s solve per distinct pattern of the s seen landmarks —
    nothing that depends on landmarks not passed in.
    """
    means = np.asarray(means, dtype=float)
    cov = np.asarray(cov, dtype=float)
    targets = np.asarray(targets, dtype=np.intp)
    n, n_modes, n_targets = len(means), len(rig.mode_names), len(targets)
    finite = np.isfinite(means).all(axis=1) & np.isfinite(cov).reshape(n, 2, -1).all(axis=(1, 2))
    if not finite.all():
        ids = np.arange(n) if landmarks is None else np.asarray(landmarks)
        raise EstimatorError(f"the joint landmark belief is not finite for landmark "
                             f"{', '.join(str(int(j) + 1) for j in ids[~finite])}")
    try:
        chol = np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        raise EstimatorError(f"the joint landmark covariance ({2 * n}×{2 * n}) is not positive definite") from None

    # 1. Joint draws, K per mode: row k·M + m is draw k of mode m (the layout of mi.draw_positions).
    normal = rng.standard_normal((samples * n_modes, 2 * n)) @ chol.T
    draws = (means.reshape(-1) + normal).reshape(samples, n_modes, n, 2).transpose(2, 0, 1, 3)  # (N, K, M, 2)
    # 2. What each landmark's draw would yield.
    hyp = hypothetical_observations(rig, means, draws, rng)
    out = np.zeros((n_targets, samples, n_modes))
    seen = np.flatnonzero(hyp.column.any(axis=(1, 2)))
    if seen.size == 0:
        return out
    s = len(seen)

    # 3. One posterior covariance per distinct pattern of observation sets over the seen landmarks.
    pattern = np.ascontiguousarray(hyp.column[seen].reshape(s, -1).T, dtype=np.int8)  # (K·M, s); 0 = nothing
    # Rows as opaque byte strings, so np.unique compares whole rows at once.
    _, first, which = np.unique(pattern.view(np.dtype((np.void, s))).reshape(-1), return_index=True,
                                return_inverse=True)
    patterns, which = pattern[first].astype(np.intp), which.reshape(-1)
    n_patterns = len(patterns)
    lam_blocks = hyp.info_matrix[seen][np.arange(s), patterns]  # (P, s, 2, 2); column 0 is zero

    rows_s = block_indices(seen).reshape(-1)
    rows_t = block_indices(targets)
    c_ss = cov[np.ix_(rows_s, rows_s)]
    c_st = cov[rows_s][:, rows_t.reshape(-1)]  # (2s, 2T): the targets side by side
    c_tt = cov[rows_t[:, :, None], rows_t[:, None, :]]  # (T, 2, 2)
    # Λ_S is block-diagonal, so Λ_S C_SS and Λ_S C_St are s products of a 2 × 2 block with two rows.
    a = np.eye(2 * s) + (lam_blocks @ c_ss.reshape(s, 2, 2 * s)[None]).reshape(n_patterns, 2 * s, 2 * s)
    lam_c_st = (lam_blocks @ c_st.reshape(s, 2, 2 * n_targets)[None]).reshape(n_patterns, 2 * s, 2 * n_targets)
    # G = C_tS A⁻¹, solved as Aᵀ Gᵀ = C_St: one factorisation per pattern for all targets at once.
    gain_t = np.linalg.solve(np.swapaxes(a, -1, -2), np.broadcast_to(c_st, (n_patterns, 2 * s, 2 * n_targets)))
    # Split the columns by target: G (P, T, 2, 2s) and Λ_S C_St (P, T, 2s, 2).
    gain = np.swapaxes(gain_t.reshape(n_patterns, 2 * s, n_targets, 2), 1, 2).swapaxes(-1, -2)
    lam_c_st = np.swapaxes(lam_c_st.reshape(n_patterns, 2 * s, n_targets, 2), 1, 2)  # (P, T, 2s, 2)
    post = c_tt - gain @ lam_c_st
    post = 0.5 * (post + np.swapaxes(post, -1, -2))

    # 4. Per draw: the target's mean shift G η_S and the closed-form KL.
    eta = hyp.info_vector[seen].transpose(1, 2, 0, 3).reshape(samples * n_modes, 2 * s)  # zero where unseen
    shift = np.einsum("dtij,dj->dti", gain[which], eta)  # (K·M, T, 2)
    const, p_inv = kl_shift_terms(post, c_tt)  # (P, T), (T, 2, 2)
    kl = kl_of_shift(const[which], p_inv, shift)  # (K·M, T)
    kl[~pattern.any(axis=1)] = 0.0  # nothing seen: exactly no information (not rounding noise)
    return kl.reshape(samples, n_modes, n_targets).transpose(2, 0, 1)


def joint_information_gains(
    means: np.ndarray, cov: np.ndarray, targets: Sequence[int], rig: Rig, samples: int, rng: np.random.Generator,
    landmarks: Sequence[int] | None = None,
) -> np.ndarray:
    """Monte-Carlo MI (nats) of every mode about each target on a joint belief: shape (T, M).

    Arguments as :func:`joint_kl_samples`; ``samples`` ≥ 1 (checked where it is configured,
    :class:`~gazefg.policy.ActivePolicy`).
    """
    return joint_kl_samples(means, cov, targets, rig, samples, rng, landmarks).mean(axis=1)
