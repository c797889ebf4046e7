"""Gaussian maths shared by every estimator's reward: linearised updates and KL divergences, batched.

All functions broadcast over leading dimensions, so one call scores many samples, landmarks or
modes. 2 × 2 matrices (a landmark's position) take closed forms: for the tiny batches of the reward,
numpy's general LAPACK wrappers cost more in call overhead than in arithmetic.
"""

from __future__ import annotations

import numpy as np

__all__ = ["inv", "logdet", "cholesky", "kl_shift_terms", "kl_of_shift", "information_update_kl_2d"]

_EYE2 = np.eye(2)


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


def kl_shift_terms(cov_q: np.ndarray, cov_p: np.ndarray, p_inv: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The parts of KL(q ‖ p) that do not depend on the means.

    Args:
        cov_q, cov_p: covariances (..., d, d), broadcasting.
        p_inv: ``Σp⁻¹`` if the caller has it already.
    Returns:
        ``c = ½·(tr(Σp⁻¹Σq) − d + ln det Σp − ln det Σq)`` shape (...), and ``Σp⁻¹`` (..., d, d),
        so that ``KL = c + ½·δᵀ Σp⁻¹ δ`` for a mean difference ``δ`` (see :func:`kl_of_shift`).
    """
    cov_q = np.asarray(cov_q, dtype=float)
    cov_p = np.asarray(cov_p, dtype=float)
    if p_inv is None:
        p_inv = inv(cov_p)
    trace = np.sum(p_inv * np.swapaxes(cov_q, -1, -2), axis=(-2, -1))
    return 0.5 * (trace - cov_p.shape[-1] + logdet(cov_p) - logdet(cov_q)), p_inv


def kl_of_shift(const: np.ndarray, p_inv: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """``const + ½·δᵀ Σp⁻¹ δ`` for mean shifts ``δ`` (..., d); ``const`` and ``p_inv`` broadcast."""
    shift = np.asarray(shift, dtype=float)
    return const + 0.5 * np.sum((shift[..., None, :] @ p_inv)[..., 0, :] * shift, axis=-1)


def information_update_kl_2d(cov: np.ndarray, info: np.ndarray) -> np.ndarray:
    """KL terms of 2-D Gaussian priors updated in information form, in closed form.

    For each prior Σ (..., 2, 2) and added information Λ (..., V, 2, 2): the posterior
    ``Σ_post = (Σ⁻¹ + Λ)⁻¹``, the mean-free part ``c`` of KL(post ‖ prior) (:func:`kl_shift_terms`)
    and ``B = Σ_post Σ⁻¹ Σ_post``, so that a draw whose information vector is η (the posterior mean
    moves by ``Σ_post η``) has ``KL = c + ½·ηᵀ B η``.

    With ``A = I + ΣΛ``: ``Σ_post = A⁻¹Σ``, ``ln det Σ − ln det Σ_post = ln det A``,
    ``tr(Σ⁻¹Σ_post) = tr A⁻¹ = tr A / det A`` and ``B = A⁻¹Σ_post`` — three tiny matmuls and one
    closed-form inverse, because the reward calls this on a handful of matrices, where numpy's
    per-call overhead is the whole cost.

    Returns:
        shape (..., V, 4): ``c, B₀₀, B₀₁, B₁₁``.
    """
    cov = np.asarray(cov, dtype=float)[..., None, :, :]
    A = cov @ info
    A += _EYE2
    a, b, c, d = A[..., 0, 0], A[..., 0, 1], A[..., 1, 0], A[..., 1, 1]
    det = a * d - b * c
    A_inv = np.empty_like(A)
    A_inv[..., 0, 0], A_inv[..., 0, 1], A_inv[..., 1, 0], A_inv[..., 1, 1] = d / det, -b / det, -c / det, a / det
    B = A_inv @ (A_inv @ cov)
    out = np.empty(det.shape + (4,))
    out[..., 0] = 0.5 * ((a + d) / det - 2.0 + np.log(det))
    out[..., 1], out[..., 2], out[..., 3] = B[..., 0, 0], B[..., 0, 1], B[..., 1, 1]
    return out
