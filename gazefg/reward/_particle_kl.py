"""The compiled kernel of the particle MI: the KL of every drawn outcome over every particle.

:func:`gazefg.reward.particles.particle_information_gains` writes the log-likelihood of drawn
outcome k at particle i as a product of per-draw coefficients and per-particle features,
``a_ki = c_k · f_i + b_i`` (b_i = log(1 − π_i) + log w_i), and needs per draw

    KL_k = Σ_i e_ki (a_ki − top_k − log w_i) / Σ_i e_ki − log Σ_i e_ki,   e_ki = exp(a_ki − top_k),

top_k = max_i a_ki. In numpy that is a (L, G, K, M) product, its exponential and two reductions —
four arrays of draws × particles written and read again; here it is one pass per draw over a row of
M values that stays in the cache. The exponential is written out (Cody–Waite range reduction and a
degree-9 Taylor polynomial, relative error < 10⁻¹¹ on [−708, 0]) so that the loop vectorises; libm's
``exp`` is a call per element. :func:`gazefg.testing.reference_draw_kls` is the same computation in
plain numpy, and the tests hold the two equal on the same inputs.

Compiled by numba when this module is first imported (the MI imports it on first use) and cached
on disk: a fresh checkout pays the compilation once (see docs/search.md#speed), every later process
loads it; without a writable cache location it is compiled in memory (:func:`_compiled`).
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["draw_kls"]

_LOG2E = 1.4426950408889634
_LN2_HI = 0.6931471803691238  # ln 2 split so that n·ln2_hi is exact for |n| < 2^11
_LN2_LO = 1.9082149292705877e-10
#: below this, exp(d) is taken as 0 (e^−700 ≈ 1e−304 against a row sum ≥ 1: nothing is lost)
_EXP_FLOOR = -700.0
#: 2^52: n + 2^52 + 1023 holds the biased exponent n + 1023 in its low bits (no float → int64
#: conversion, which AVX2 has no vector instruction for)
_TWO_52 = 4503599627370496.0

_SIGNATURE = ("void(f8[:, :, :, ::1], f8[:, :, ::1], f8[:, :, ::1], f8[:, ::1], f8[:, :, ::1], "
              "f8[:, ::1], f8[:, :, ::1])")
#: reassociation lets the sums vectorise; no NaN is made (−inf is: no "ninf")
_FASTMATH = {"contract", "reassoc", "nsz", "arcp", "nnan"}


def _compiled(fn):
    """``fn`` compiled for :data:`_SIGNATURE` at import, cached on disk where numba finds a writable
    place (the package's ``__pycache__``, else ``NUMBA_CACHE_DIR`` or the user's cache directory);
    where it finds none (a read-only install and home) numba refuses ``cache=True``, and the kernel
    is compiled in memory by every process instead."""
    options = {"nogil": True, "fastmath": _FASTMATH, "error_model": "numpy"}
    try:
        return numba.njit(_SIGNATURE, cache=True, **options)(fn)
    except RuntimeError as error:  # numba.core.caching: "cannot cache function …: no locator available"
        if "cannot cache" not in str(error):
            raise
        return numba.njit(_SIGNATURE, cache=False, **options)(fn)


@_compiled
def _draw_kls(coef, xfeat, bearings, gazes, base, log_w, out):  # pragma: no cover - compiled
    L, G, K, _ = coef.shape
    C = bearings.shape[1]
    M = log_w.shape[1]
    two_pi = 2.0 * math.pi
    phi = np.empty((C, M))
    a = np.empty(M)
    e = np.empty(M)
    biased = np.empty(M)
    scale = np.empty(M, dtype=np.int64)
    biased_bits, powers = biased.view(np.int64), scale.view(np.float64)
    for lane in range(L):
        x0, x1, x2, lw = xfeat[lane, 0], xfeat[lane, 1], xfeat[lane, 2], log_w[lane]
        for g in range(G):
            for c in range(C):  # φ_c(x_i), taken from camera c's gaze and wrapped to [−π, π)
                for i in range(M):
                    v = bearings[lane, c, i] - gazes[g, c]
                    phi[c, i] = v - two_pi * np.floor((v + math.pi) / two_pi)
            b = base[lane, g]
            for k in range(K):
                c0, c1, c2 = coef[lane, g, k, 0], coef[lane, g, k, 1], coef[lane, g, k, 2]
                for i in range(M):
                    a[i] = b[i] + c0 * x0[i] + c1 * x1[i] + c2 * x2[i]
                for c in range(C):
                    b1, b2 = coef[lane, g, k, 3 + 2 * c], coef[lane, g, k, 4 + 2 * c]
                    if b1 != 0.0 or b2 != 0.0:  # a bearing from camera c
                        pc = phi[c]
                        for i in range(M):
                            a[i] += (b1 + b2 * pc[i]) * pc[i]
                top = -np.inf
                for i in range(M):
                    top = max(top, a[i])
                # e_i = exp(a_i − top) = 2^n · exp(r), r = d − n ln 2 in [−ln2/2, ln2/2]
                for i in range(M):
                    d = max(a[i] - top, _EXP_FLOOR)
                    n = np.floor(d * _LOG2E + 0.5)
                    r = (d - n * _LN2_HI) - n * _LN2_LO
                    e[i] = 1.0 + r * (1.0 + r * (1.0 / 2 + r * (1.0 / 6 + r * (1.0 / 24 + r * (
                        1.0 / 120 + r * (1.0 / 720 + r * (1.0 / 5040 + r * (
                            1.0 / 40320 + r / 362880))))))))
                    biased[i] = n + (_TWO_52 + 1023.0)
                for i in range(M):
                    scale[i] = biased_bits[i] << 52  # the float 2^n
                total = 0.0
                spread = 0.0
                for i in range(M):
                    d = a[i] - top
                    keep = d > _EXP_FLOOR  # else e_i = 0 (and d − log w_i may be −inf − −inf)
                    w = e[i] * powers[i] if keep else 0.0
                    total += w
                    spread += w * (d - lw[i]) if keep else 0.0
                out[lane, g, k] = spread / total - math.log(total)


def draw_kls(coef: np.ndarray, xfeat: np.ndarray, bearings: np.ndarray, gazes: np.ndarray,
             base: np.ndarray, log_w: np.ndarray) -> np.ndarray:
    """KL(b(· | z_k) ‖ b) of every drawn outcome, nats: shape (L, G, K).

    Args:
        coef: per-draw coefficients (L, G, K, 2C + 3): n·z̄ (2) and n of a stereo mean of n points,
            then (β/σβ², −1/(2σβ²)) for the camera c that measured a bearing β (zeros elsewhere).
        xfeat: per-particle features (L, 3, M): W⁻¹x (2) and −½xᵀW⁻¹x.
        bearings: the direction of every particle from every camera, (L, C, M), rad.
        gazes: (G, C), rad (φ_c is taken from camera c's gaze).
        base: log(1 − π_i) + log w_i, (L, G, M) (−inf allowed: that particle does not count).
        log_w: normalised log-weights (L, M) (−inf allowed).
    """
    L, G, K, _ = coef.shape
    out = np.empty((L, G, K))
    args = (coef, xfeat, bearings, gazes, base, log_w)
    _draw_kls(*(np.ascontiguousarray(x, dtype=np.float64) for x in args), out)
    return out
