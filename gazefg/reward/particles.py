"""The full mutual information of a look on a particle belief, the detection event included.

A landmark's belief is a weighted point set {x_i, w_i} (robot frame). A look (a gaze of the rig's
cameras) has an outcome — the landmark is not detected, or it is, with a measurement
(:mod:`gazefg.sensing`). The gain of the look is

    I(L; Z) = E_z[ KL(b(· | z) ‖ b) ],   b(x_i | z) ∝ w_i p(z | x_i),
    KL(b(· | z) ‖ b) = Σ_i b(x_i | z) log p(z | x_i) − log Σ_i w_i p(z | x_i).

Unlike the paper's reward, a look that may well *miss* the landmark is worth something: not seeing
it moves the belief out of the cones looked at. The expectation splits over the two kinds of outcome:

- *not detected* is one outcome, taken exactly: with π_i = P(not detected | x_i) and P∅ = Σ w_i π_i
  its share is ``Σ_i w_i π_i log π_i − P∅ log P∅``;
- *detected* outcomes are sampled: K hypotheses drawn from the particles in proportion to
  w_i (1 − π_i) (so every draw is one that detects; stratified over that distribution), the cameras
  that detect it from P(S | x, S ≠ ∅) (which decides between a bearing and stereo points), the
  measurement from the sensor model; the share is (1 − P∅) times the mean of the draws' KL, each
  weighed over the particles with the likelihood (1 − π_i)·p(z | x_i).

Both shares are exact functions of the particle set; the second is a Monte-Carlo estimate whose
draws all fall where something can be seen, so K stays small even when the landmark is unlikely to
be in view. Everything is vectorised over landmarks, gazes, draws and particles.
"""

from __future__ import annotations

import numpy as np

from ..models import wrap_angle
from ..rig import Rig
from ..sensing import DETECTION_FLOOR, camera_bearings, detection_probabilities

__all__ = ["ParticleDraws", "draw_outcomes", "particle_information_gains"]


def _patterns(n_cameras: int) -> np.ndarray:
    """Every non-empty detection pattern, in code order 1 … 2^C − 1, as bits (2^C − 1, C)."""
    codes = np.arange(1, 2**n_cameras)
    return (codes[:, None] >> np.arange(n_cameras)) & 1 == 1


class ParticleDraws:
    """The sampled detected outcomes of :func:`draw_outcomes`, for every landmark, gaze and draw.

    Attributes:
        index: the particle each draw was taken at, (L, G, K) int.
        pattern: the cameras that detect it, (L, G, K, C) bool (never all false).
        stereo: whether the outcome is stereo (two or more cameras), (L, G, K) bool.
        pairs: the number n of stereo pairs, (L, G, K) (0 for a bearing).
        camera: the detecting camera of a bearing outcome, (L, G, K) int (0 for stereo).
        bearing: the measured bearing of a bearing outcome, (L, G, K), rad.
        stereo_mean: the mean z̄ of the n stereo points, (L, G, K, 2), m (noise W/n).
    """

    def __init__(self, index, pattern, stereo, pairs, camera, bearing, stereo_mean):
        self.index, self.pattern, self.stereo, self.pairs = index, pattern, stereo, pairs
        self.camera, self.bearing, self.stereo_mean = camera, bearing, stereo_mean


def draw_outcomes(points: np.ndarray, weights: np.ndarray, p: np.ndarray, rig: Rig, samples: int,
                  rng: np.random.Generator, detected: np.ndarray | None = None) -> ParticleDraws:
    """Draw ``samples`` detected outcomes per landmark and gaze.

    Random numbers, in this order: K uniforms per (landmark, gaze) for the particle (stratified: draw
    k falls in the k-th K-quantile of the detectable mass w_i (1 − π_i)), K for the pattern, K
    standard normals for a bearing's noise and K pairs for a stereo point's noise (all drawn
    whatever the outcome, so the stream does not depend on it).

    Args:
        points: particles (L, M, 2), robot frame, m.
        weights: their normalised weights (L, M).
        p: per-camera detection chances (L, G, M, C) of :func:`gazefg.sensing.detection_probabilities`.
        rig: cameras and sensor noise.
        samples: K.
        rng: source of the draws.
        detected: 1 − π_i = 1 − ∏_c (1 − p_c) if the caller has it, (L, G, M).
    """
    L, G, M, C = p.shape
    K = samples
    if detected is None:
        detected = 1.0 - np.prod(1.0 - p, axis=-1)
    cdf = np.cumsum(weights[:, None, :] * detected, axis=-1)  # of w_i (1 − π_i), (L, G, M)
    cdf /= cdf[..., -1:]
    rows = np.arange(L * G).reshape(L, G, 1)
    u = (np.arange(K) + rng.random((L, G, K))) / K  # stratified: one draw in each K-th of the distribution
    index = np.searchsorted((cdf + rows).ravel(), (u + rows).ravel(), side="right").reshape(L, G, K) - rows * M
    np.minimum(index, M - 1, out=index)  # u at the very top of a row's cdf

    # The pattern S ≠ ∅ from P(S | x) ∝ ∏_{c ∈ S} p_c ∏_{c ∉ S} (1 − p_c), patterns first (P, L, G, K).
    lane = np.arange(L)[:, None, None]
    gaze = np.arange(G)[None, :, None]
    p_drawn = p[lane, gaze, index].transpose(3, 0, 1, 2)  # (C, L, G, K)
    bits = _patterns(C)  # (P, C)
    chance = np.where(bits[:, 0, None, None, None], p_drawn[0], 1.0 - p_drawn[0])
    for c in range(1, C):
        chance *= np.where(bits[:, c, None, None, None], p_drawn[c], 1.0 - p_drawn[c])
    pattern_cdf = np.cumsum(chance, axis=0)
    pattern_cdf /= pattern_cdf[-1]
    which = (pattern_cdf < rng.random((L, G, K))).sum(axis=0)
    np.minimum(which, len(bits) - 1, out=which)
    pattern = bits[which]  # (L, G, K, C)
    n_cams = pattern.sum(axis=-1)
    stereo = n_cams >= 2
    pairs = np.where(stereo, n_cams * (n_cams - 1) // 2, 0)
    camera = np.where(stereo, 0, pattern.argmax(axis=-1))

    x = points[lane, index]  # (L, G, K, 2)
    d = x - rig.camera_offsets[camera]
    bearing = np.arctan2(d[..., 1], d[..., 0]) + np.sqrt(rig.bearing_var) * rng.standard_normal((L, G, K))
    nu = rng.standard_normal((L, G, K, 2))
    stereo_mean = x + (nu @ np.linalg.cholesky(rig.stereo_cov).T) / np.sqrt(np.maximum(pairs, 1))[..., None]
    return ParticleDraws(index, pattern, stereo, pairs, camera, wrap_angle(bearing), stereo_mean)


def particle_information_gains(points: np.ndarray, log_weights: np.ndarray, rig: Rig, samples: int,
                               rng: np.random.Generator, gazes: np.ndarray | None = None,
                               floor: float = DETECTION_FLOOR) -> np.ndarray:
    """I(L; Z) of every gaze for particle beliefs of L landmarks, nats: shape (L, G).

    Args:
        points: particles (L, M, 2), robot frame, m.
        log_weights: their log-weights (L, M) (normalised or not; −inf allowed).
        rig: cameras, cones, detection model and sensor noise.
        samples: K, the detected outcomes drawn per landmark and gaze (≥ 1).
        rng: source of the draws (see :func:`draw_outcomes`).
        gazes: the gazes to score, (G, C), rad (default: the rig's modes, in their order).
        floor: ε of :func:`gazefg.sensing.detection_probabilities`.
    """
    if int(samples) != samples or samples < 1:
        raise ValueError(f"samples must be an integer >= 1, got {samples!r}")
    from ._particle_kl import draw_kls  # numba: imported (and compiled or loaded) on first use

    points = np.asarray(points, dtype=float)
    log_weights = np.asarray(log_weights, dtype=float)
    gazes = rig.gazes if gazes is None else np.atleast_2d(np.asarray(gazes, dtype=float))
    log_w = log_weights - _logsumexp(log_weights)[:, None]
    weights = np.exp(log_w)  # (L, M)
    p = detection_probabilities(rig, points, gazes, floor)  # (L, G, M, C)
    miss = np.prod(1.0 - p, axis=-1)  # π_i ≥ ε^C, (L, G, M)
    log_miss = np.log(miss)
    p_miss = np.einsum("lm,lgm->lg", weights, miss)
    miss_share = np.einsum("lm,lgm->lg", weights, miss * log_miss) - p_miss * np.log(p_miss)

    detected = 1.0 - miss
    draws = draw_outcomes(points, weights, p, rig, samples, rng, detected)
    # log p(z_k | x_i) + log w_i of every drawn outcome k and particle i, up to terms in k alone (they
    # cancel in the KL), as a product of per-draw coefficients and per-particle features plus
    # log(1 − π_i) + log w_i (detected): a stereo mean z̄ of n points
    # −(n/2)(z̄ − x)ᵀW⁻¹(z̄ − x) = n (z̄ᵀW⁻¹x − ½ xᵀW⁻¹x) + …; a bearing β from camera c
    # −(β − φ_c(x))²/(2σβ²) = (β φ − φ²/2)/σβ² + …, both angles taken from the camera's gaze so
    # that the seam at ±π lies behind the camera, where no bearing is measured (exact to within
    # terms far below the rounding of a likelihood that matters). The compiled kernel forms the
    # product, its exponential and the KL of each draw in one pass (gazefg.testing.reference_draw_kls
    # is the same in numpy).
    xfeat, bearings = particle_features(points, rig)
    with np.errstate(divide="ignore"):
        base = np.log(detected) + log_w[:, None]
    kl = draw_kls(draw_coefficients(draws, rig, gazes), xfeat, bearings, gazes, base, log_w)
    return miss_share + (1.0 - p_miss) * kl.mean(axis=-1)


def particle_features(points: np.ndarray, rig: Rig) -> tuple[np.ndarray, np.ndarray]:
    """The per-particle features of the draws' log-likelihoods: W⁻¹x and −½xᵀW⁻¹x, (L, 3, M), and
    the direction of each particle from each camera, (L, C, M), rad (rows contiguous)."""
    L, M, _ = points.shape
    x = points.transpose(0, 2, 1)  # (L, 2, M)
    xfeat = np.empty((L, 3, M))
    np.matmul(np.linalg.inv(rig.stereo_cov), x, out=xfeat[:, 0:2])  # W⁻¹x
    xfeat[:, 2] = -0.5 * np.einsum("ldm,ldm->lm", xfeat[:, 0:2], x)
    return xfeat, camera_bearings(rig, points)


def draw_coefficients(draws: ParticleDraws, rig: Rig, gazes: np.ndarray) -> np.ndarray:
    """Per-draw coefficients (L, G, K, 2C + 3) of :func:`particle_features`: n·z̄ and n of a stereo
    mean; (β/σβ², −1/(2σβ²)) in camera c's pair of columns for a bearing β (taken from the gaze)."""
    L, G, K, C = draws.pattern.shape
    out = np.zeros((L, G, K, 2 * C + 3))
    n = draws.pairs.astype(float)
    out[..., 0:2] = n[..., None] * draws.stereo_mean
    out[..., 2] = n
    lane, gaze, k = np.nonzero(~draws.stereo)
    cam = draws.camera[lane, gaze, k]
    beta = wrap_angle(draws.bearing[lane, gaze, k] - gazes[gaze, cam])
    out[lane, gaze, k, 3 + 2 * cam] = beta / rig.bearing_var
    out[lane, gaze, k, 4 + 2 * cam] = -0.5 / rig.bearing_var
    return out


def _logsumexp(a: np.ndarray) -> np.ndarray:
    """log Σ exp over the last axis, safe for −inf entries (not all)."""
    top = a.max(axis=-1)
    return top + np.log(np.exp(a - top[..., None]).sum(axis=-1))
