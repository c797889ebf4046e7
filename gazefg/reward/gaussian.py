"""Gaussian maths shared by every estimator's reward: linearised updates and KL divergences, batched.

All functions broadcast over leading dimensions, so one call scores many samples, landmarks or
modes. 2 × 2 matrices (a landmark's position) take closed forms: for the tiny batches of the reward,
numpy's general LAPACK wrappers cost more in call overhead than in arithmetic.
"""

from __future__ import annotations

import numpy as np

__all__ = ["inv", "logdet", "cholesky", "kl_shift_terms", "kl_of_shift", "bearing_update_kl", "stereo_update_kl"]

_ADJUGATE_SIGNS = np.array([[1.0, -1.0], [-1.0, 1.0]])


def inv(A: np.ndarray) -> np.ndarray:
    """Inverse of (..., d, d) matrices (closed form for d = 2)."""
    A = np.asarray(A, dtype=float)
    if A.shape[-1] != 2:
        return np.linalg.inv(A)
    a, b, c, d = A[..., 0, 0], A[..., 0, 1], A[..., 1, 0], A[..., 1, 1]
    scale = 1.0 / (a * d - b * c)
    out = np.empty_like(A)
    out[..., 0, 0] = d * scale
    out[..., 0, 1] = -b * scale
    out[..., 1, 0] = -c * scale
    out[..., 1, 1] = a * scale
    return out


def logdet(A: np.ndarray) -> np.ndarray:
    """ln det of (..., d, d) positive-definite matrices (closed form for d = 2); NaN where det ≤ 0."""
    A = np.asarray(A, dtype=float)
    if A.shape[-1] != 2:
        sign, value = np.linalg.slogdet(A)
        return np.where(sign > 0, value, np.nan)
    det = A[..., 0, 0] * A[..., 1, 1] - A[..., 0, 1] * A[..., 1, 0]
    return np.log(np.where(det > 0, det, np.nan))


def cholesky(A: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor of (..., d, d) positive-definite matrices (closed form for d = 2)."""
    A = np.asarray(A, dtype=float)
    if A.shape[-1] != 2:
        return np.linalg.cholesky(A)
    out = np.zeros_like(A)
    l11 = np.sqrt(A[..., 0, 0])
    l21 = A[..., 1, 0] / l11
    out[..., 0, 0] = l11
    out[..., 1, 0] = l21
    out[..., 1, 1] = np.sqrt(A[..., 1, 1] - l21 * l21)
    return out


def kl_shift_terms(cov_q: np.ndarray, cov_p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The parts of KL(q ‖ p) that do not depend on the means.

    Args:
        cov_q, cov_p: covariances (..., d, d), broadcasting.
    Returns:
        ``c = ½·(tr(Σp⁻¹Σq) − d + ln det Σp − ln det Σq)`` shape (...), and ``Σp⁻¹`` (..., d, d),
        so that ``KL = c + ½·δᵀ Σp⁻¹ δ`` for a mean difference ``δ`` (see :func:`kl_of_shift`).
    """
    cov_q = np.asarray(cov_q, dtype=float)
    cov_p = np.asarray(cov_p, dtype=float)
    p_inv = inv(cov_p)
    trace = np.sum(p_inv * np.swapaxes(cov_q, -1, -2), axis=(-2, -1))
    return 0.5 * (trace - cov_p.shape[-1] + logdet(cov_p) - logdet(cov_q)), p_inv


def kl_of_shift(const: np.ndarray, p_inv: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """``const + ½·δᵀ Σp⁻¹ δ`` for mean shifts ``δ`` (..., d); ``const`` and ``p_inv`` broadcast."""
    shift = np.asarray(shift, dtype=float)
    return const + 0.5 * np.sum((shift[..., None, :] @ p_inv)[..., 0, :] * shift, axis=-1)


def bearing_update_kl(cov: np.ndarray, jacobian: np.ndarray, var: float) -> tuple[np.ndarray, np.ndarray]:
    """KL terms of 2-D Gaussian priors after one scalar observation (a bearing), in closed form.

    For a prior Σ (L, 2, 2) and an observation ``z = h(x) + noise`` linearised at the mean with
    Jacobian H (L, U, 2), noise variance σ²: let ``β = HΣHᵀ/σ²``. The update adds ``Λ = HᵀH/σ²`` and
    ``η = ι·Hᵀ/σ²`` for an innovation ι; then ``det(I + ΣΛ) = 1 + β``, ``Σ_post Hᵀ = ΣHᵀ/(1 + β)``,
    and KL(posterior ‖ prior) = ``c + q·ι²`` with

        c = ½·(ln(1 + β) − β/(1 + β)),    q = ½·β / (σ²·(1 + β)²).

    Returns:
        ``c`` (L, U), nats, and ``q`` (L, U), nats/rad².
    """
    beta = ((jacobian @ cov)[..., None, :] @ jacobian[..., :, None])[..., 0, 0]
    beta /= var
    grow = beta + 1.0
    ratio = beta / grow
    return 0.5 * (np.log(grow) - ratio), (0.5 / var) * ratio / grow


def stereo_update_kl(cov: np.ndarray, noise_cov: np.ndarray, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """KL terms of 2-D Gaussian priors after n direct looks at the point, in closed form.

    For a prior Σ (L, 2, 2) and n looks ``z_i = x + noise`` with noise W (2, 2): the update adds
    ``Λ = n·W⁻¹`` and ``η = W⁻¹ξ``, ξ the sum of the n innovations ``z_i − μ``. With
    ``D = W + nΣ``: ``det(I + ΣΛ) = det D / det W``, ``tr (I + ΣΛ)⁻¹ = tr(W D⁻¹)`` and the posterior
    mean moves by ``Σ D⁻¹ ξ``, so KL(posterior ‖ prior) = ``c + ξᵀ E ξ`` with

        c = ½·(tr(W D⁻¹) − 2 + ln(det D / det W)),    E = ½·D⁻¹ Σ D⁻¹.

    Args:
        counts: the numbers of looks n, shape (S,).
    Returns:
        ``c`` (L, S), nats, and ``E`` (L, S, 2, 2), nats/m².
    """
    cov = np.asarray(cov, dtype=float)[:, None]  # (L, 1, 2, 2)
    D = counts[:, None, None] * cov + noise_cov  # (L, S, 2, 2), symmetric
    det = D[..., 0, 0] * D[..., 1, 1] - D[..., 0, 1] * D[..., 1, 0]
    D_inv = D[..., ::-1, ::-1] * _ADJUGATE_SIGNS  # adj D = [[d, −b], [−c, a]] (transposed: D is symmetric)
    trace = D_inv.reshape(D.shape[:-2] + (4,)) @ noise_cov.reshape(4)  # tr(W adj D)
    D_inv /= det[..., None, None]
    trace /= det
    det /= noise_cov[0, 0] * noise_cov[1, 1] - noise_cov[0, 1] * noise_cov[1, 0]
    return 0.5 * (trace - 2.0 + np.log(det)), 0.5 * (D_inv @ cov @ D_inv)
