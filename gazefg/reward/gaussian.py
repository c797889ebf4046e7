"""Gaussian maths shared by every estimator's reward: linearised updates and KL divergences.

The functions broadcast over leading dimensions, so one call scores many samples, landmarks or
modes; 2 × 2 matrices (a landmark's position) take closed forms, because for the tiny batches of the
reward numpy's general LAPACK wrappers cost more in call overhead than in arithmetic. The KL terms
of one landmark's update and its Cholesky factor, which a decision needs for two landmarks and a few
observation sets, are written out on plain floats in :mod:`gazefg._fastpath` (``bearing_update_kl``,
``stereo_update_kl``, ``cholesky``), tested against :func:`kl_shift_terms` and numpy.
"""

from __future__ import annotations

import numpy as np

__all__ = ["inv", "logdet", "kl_shift_terms", "kl_of_shift"]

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
