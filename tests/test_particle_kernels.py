"""The fast paths of the particle beliefs against their plain references: the MI's compiled kernel
against numpy, the rig's batched detection chances against its one-gaze cone test and detection
model, several stereo points taken as one against the stacked linear-Gaussian update, the kernel
update against each component's EKF updates one at a time."""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from gazefg.config import RigConfig
from gazefg.estimators.particles import kernel_update, silverman_h2, weighted_moments
from gazefg.reward._particle_kl import draw_kls
from gazefg.reward.particles import (
    draw_coefficients,
    draw_outcomes,
    particle_features,
    particle_information_gains,
)
from gazefg.rig import Look, Rig
from gazefg.sensing import combine_stereo, detection_probabilities, measurement_log_likelihood
from gazefg.testing import reference_draw_kls
from gazefg.types import Observation

OFFSET_RIG = RigConfig(offsets_m=[[0.0, 0.15], [0.0, 0.0], [0.0, -0.15]], p_detect=0.9,
                       p_detect_at_range=0.4, p_detect_falloff_m=1.0, p_detect_near_m=0.3).build()


def kernel_inputs(rig, seed, L=2, M=90, K=9, spread=0.8):
    """The kernel's arguments as particle_information_gains builds them, for random particle
    sets."""
    rng = np.random.default_rng(seed)
    points = rng.normal([1.5, 0.3], spread, (L, M, 2))
    log_w = rng.normal(0.0, 1.0, (L, M))
    log_w -= np.log(np.exp(log_w).sum(axis=1, keepdims=True))
    p = detection_probabilities(rig, points, rig.gazes)
    detected = 1.0 - np.prod(1.0 - p, axis=-1)
    draws = draw_outcomes(points, np.exp(log_w), p, rig, K, rng, detected)
    xfeat, bearings = particle_features(points, rig)
    base = np.log(detected) + log_w[:, None]
    return draw_coefficients(draws, rig, rig.gazes), xfeat, bearings, rig.gazes, base, log_w


@pytest.mark.parametrize("rig", [Rig.paper(), OFFSET_RIG], ids=["paper", "offset-falloff"])
@pytest.mark.parametrize("seed", [0, 1])
def test_the_compiled_kl_equals_the_numpy_reference(rig, seed):
    """Same inputs (real draws: stereo means and bearings from every camera), the same KL of every
    draw to 10⁻¹⁰ relative: the kernel's own exponential (< 10⁻¹¹ relative) and summation order are
    the only differences."""
    args = kernel_inputs(rig, seed)
    fast, slow = draw_kls(*args), reference_draw_kls(*args)
    assert np.any(args[0][..., 3:] != 0.0)  # bearings drawn
    assert np.any(args[0][..., 2] != 0.0)  # and stereo means
    np.testing.assert_allclose(fast, slow, rtol=1e-10, atol=1e-12)


def test_the_compiled_kl_on_sharp_likelihoods_and_empty_particles():
    """Log-likelihoods spanning 10⁴ nats (most exponentials underflow) and particles of weight
    zero (log w = −inf: they count for nothing, no −inf − −inf): still the reference."""
    coef, xfeat, bearings, gazes, base, log_w = kernel_inputs(Rig.paper(), 3)
    coef = coef * 50.0  # 50× sharper measurements
    log_w = log_w.copy()
    log_w[:, ::7] = -np.inf
    base = base.copy()
    base[:, :, ::7] = -np.inf
    fast = draw_kls(coef, xfeat, bearings, gazes, base, log_w)
    assert np.all(np.isfinite(fast))
    np.testing.assert_allclose(fast, reference_draw_kls(coef, xfeat, bearings, gazes, base, log_w),
                               rtol=1e-9, atol=1e-9)


def test_the_mi_is_a_function_of_the_generator():
    """Determinism: the same seed gives the same gains to the bit, another seed other draws."""
    rng = np.random.default_rng(7)
    pts = rng.normal([1.5, 0.5], 0.8, (2, 100, 2))
    lw = rng.normal(0.0, 1.0, (2, 100))
    rig = Rig.paper()
    a = particle_information_gains(pts, lw, rig, 16, np.random.default_rng(3))
    np.testing.assert_array_equal(particle_information_gains(pts, lw, rig, 16, np.random.default_rng(3)), a)
    assert not np.array_equal(particle_information_gains(pts, lw, rig, 16, np.random.default_rng(4)), a)


NO_CACHE_SCRIPT = """
import json
import numpy as np
from numba.core.caching import NullCache
from gazefg.reward import _particle_kl
from gazefg.rig import Rig
from gazefg.reward.particles import particle_information_gains
assert isinstance(_particle_kl._draw_kls._cache, NullCache)  # compiled in memory
rng = np.random.default_rng(0)
pts, lw = rng.normal([1.5, 0.5], 0.8, (2, 60, 2)), rng.normal(0.0, 1.0, (2, 60))
print(json.dumps(particle_information_gains(pts, lw, Rig.paper(), 7, np.random.default_rng(5)).tolist()))
"""


def test_the_kernel_works_without_a_writable_cache(tmp_path):
    """Where numba finds no writable cache location (a read-only install and home) it refuses
    ``cache=True``; the kernel is then compiled in memory and gives the same gains. The one
    location numba is told to try here (``NUMBA_CACHE_LOCATOR_CLASSES``) is a directory below a
    plain file, which cannot be made."""
    blocker = tmp_path / "file"
    blocker.write_text("")
    env = {**os.environ, "NUMBA_CACHE_LOCATOR_CLASSES": "UserProvidedCacheLocator",
           "NUMBA_CACHE_DIR": str(blocker / "cache")}
    run = subprocess.run([sys.executable, "-c", NO_CACHE_SCRIPT], env=env, capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr
    rng = np.random.default_rng(0)
    pts, lw = rng.normal([1.5, 0.5], 0.8, (2, 60, 2)), rng.normal(0.0, 1.0, (2, 60))
    here = particle_information_gains(pts, lw, Rig.paper(), 7, np.random.default_rng(5))
    np.testing.assert_array_equal(np.array(json.loads(run.stdout)), here)
    from gazefg.reward._particle_kl import _draw_kls
    from numba.core.caching import NullCache
    assert not isinstance(_draw_kls._cache, NullCache)  # and here, with a writable cache, it is cached


def test_particles_of_zero_weight_change_nothing():
    """A set with particles of weight zero (log w = −inf) appended has the MI of the set without
    them, on the same random numbers (they are never drawn and weigh nothing): finite, not NaN."""
    rng = np.random.default_rng(4)
    pts = rng.normal([1.5, 0.5], 0.8, (2, 60, 2))
    lw = rng.normal(0.0, 1.0, (2, 60))
    padded_pts = np.concatenate([pts, rng.normal([1.5, 0.5], 0.8, (2, 20, 2))], axis=1)
    padded_lw = np.concatenate([lw, np.full((2, 20), -np.inf)], axis=1)
    rig = Rig.paper()
    plain = particle_information_gains(pts, lw, rig, 11, np.random.default_rng(8))
    padded = particle_information_gains(padded_pts, padded_lw, rig, 11, np.random.default_rng(8))
    assert np.all(np.isfinite(padded))
    np.testing.assert_allclose(padded, plain, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("rig", [Rig.paper(), OFFSET_RIG], ids=["paper", "offset-falloff-near"])
def test_batched_detection_chances_are_the_cone_test_times_p_d(rig):
    """``Rig.detection_probabilities`` (points innermost) against the one-gaze cone test
    ``Rig.visible`` times the detection model at each camera's range, built point by point; and
    ``detection_probability`` for one point, a list of points and sets of points."""
    rng = np.random.default_rng(2)
    points = rng.uniform(-3.0, 3.0, (3, 40, 2))
    points[0, 0] = [0.1, 0.1]  # closer than the near limit of the offset rig
    got = rig.detection_probabilities(points, rig.gazes)
    assert got.shape == (3, len(rig.gazes), 40, len(rig.cameras))
    for g, gaze in enumerate(rig.gazes):
        for lane in range(3):
            inside = rig.visible(points[lane], gaze)  # (40, C)
            d = points[lane][:, None, :] - rig.camera_offsets[None]
            ranges = np.hypot(d[..., 0], d[..., 1])
            want = inside * rig.detection.probability(ranges, rig.cone_ranges)
            np.testing.assert_array_equal(got[lane, g], want)
            look = Look(rig, gaze)
            np.testing.assert_array_equal(look.detection_probability(points[lane]), want)
            np.testing.assert_array_equal(look.detection_probability(points[lane, 5]), want[5])
        np.testing.assert_array_equal(Look(rig, gaze).detection_probability(points), got[:, g])


def test_several_stereo_points_are_one_with_the_same_likelihood():
    """combine_stereo: Σ_k log N(z_k; x, R_k) = log N(ẑ; x, A⁻¹) + log_factor at any x (scipy's
    densities), and the measurement log-likelihood of the points together is the sum of each's."""
    rng = np.random.default_rng(5)
    covs = [np.diag([0.01, 0.02]), np.array([[0.02, 0.006], [0.006, 0.01]]), np.diag([0.03, 0.01])]
    obs = [Observation(0, "stereo", rng.normal([1.5, 0.2], 0.1), c, (0, 1)) for c in covs]
    one = combine_stereo(obs)
    x = rng.normal([1.5, 0.2], 0.3, (25, 2))
    want = sum(multivariate_normal(o.value, o.noise).logpdf(x) for o in obs)
    got = multivariate_normal(one.value, one.noise).logpdf(x) + one.log_factor
    np.testing.assert_allclose(got, want, rtol=1e-12)
    each = sum(measurement_log_likelihood(x, [o]) for o in obs)
    np.testing.assert_allclose(measurement_log_likelihood(x, obs), each, rtol=1e-12)
    assert combine_stereo(obs[:1]).value is obs[0].value  # one point is itself


def test_the_kernel_update_of_several_stereo_points_is_the_stacked_kalman_update():
    """Each kernel component N(m_i, h²Σ) updated by three stereo points at once must be the Kalman
    update with the stacked measurement (H = [I; I; I], R block-diagonal, numpy.linalg), its log
    predictive likelihood scipy's density of the stacked points, its new point the posterior mean
    plus the Cholesky factor times the generator's normals."""
    rng = np.random.default_rng(6)
    M = 30
    pts = rng.normal([1.5, 0.3], 0.4, (1, M, 2))
    lw = rng.normal(0.0, 0.5, (1, M))
    lw -= np.log(np.exp(lw).sum())
    covs = [np.diag([0.01, 0.02]), np.array([[0.02, 0.006], [0.006, 0.01]]), np.diag([0.03, 0.01])]
    obs = [Observation(0, "stereo", rng.normal([1.5, 0.3], 0.1), c, (0, 1)) for c in covs]
    new, ll = kernel_update(pts, lw, obs, np.random.default_rng(9))
    z = np.random.default_rng(9).standard_normal((1, M, 2))[0]
    h2 = silverman_h2(M)
    mean, cov = weighted_moments(np.exp(lw), pts)
    a = math.sqrt(1.0 - h2)
    H = np.vstack([np.eye(2)] * 3)
    R = np.zeros((6, 6))
    for k, c in enumerate(covs):
        R[2 * k:2 * k + 2, 2 * k:2 * k + 2] = c
    zs = np.concatenate([o.value for o in obs])
    C = h2 * cov[0]
    for i in range(M):
        m = a * pts[0, i] + (1.0 - a) * mean[0]
        S = H @ C @ H.T + R
        gain = C @ H.T @ np.linalg.inv(S)
        post_mean = m + gain @ (zs - H @ m)
        post_cov = C - gain @ H @ C + 1e-8 * np.eye(2)
        assert ll[0, i] == pytest.approx(multivariate_normal(H @ m, S).logpdf(zs), rel=1e-10)
        want = post_mean + np.linalg.cholesky(post_cov) @ z[i]
        np.testing.assert_allclose(new[0, i], want, rtol=1e-9, atol=1e-12)


def test_the_kernel_update_of_stereo_points_and_bearings_is_each_components_ekf_update():
    """Mixed observations in the order a rig reports them (two stereo points, a bearing from an
    offset camera, another stereo point): each component's update must be the observations' EKF
    updates one at a time (numpy.linalg, the bearing linearised at the component's current centre
    with models.bearing_jacobian), its log-likelihood the sum of their predictive densities."""
    from gazefg.models import bearing, bearing_jacobian, wrap_angle

    rng = np.random.default_rng(11)
    M = 25
    pts = rng.normal([1.6, 0.4], 0.3, (2, M, 2))
    lw = rng.normal(0.0, 0.5, (2, M))
    lw -= np.log(np.exp(lw).sum(axis=1, keepdims=True))
    origin = np.array([0.0, 0.15])
    stereo_covs = [np.diag([0.01, 0.02]), np.array([[0.02, 0.006], [0.006, 0.01]]), np.diag([0.03, 0.01])]
    obs = [Observation(0, "stereo", rng.normal([1.6, 0.4], 0.1), stereo_covs[0], (0, 1)),
           Observation(0, "stereo", rng.normal([1.6, 0.4], 0.1), stereo_covs[1], (1, 2)),
           Observation(0, "bearing", np.array([0.3]), np.array([[1e-4]]), (0,), origin),
           Observation(0, "stereo", rng.normal([1.6, 0.4], 0.1), stereo_covs[2], (0, 2))]
    new, ll = kernel_update(pts, lw, obs, np.random.default_rng(9))
    z = np.random.default_rng(9).standard_normal((2, M, 2))
    h2 = silverman_h2(M)
    mean, cov = weighted_moments(np.exp(lw), pts)
    a = math.sqrt(1.0 - h2)
    for b in range(2):
        for i in range(M):
            m, C, want_ll = a * pts[b, i] + (1.0 - a) * mean[b], h2 * cov[b], 0.0
            for o in obs:
                if o.kind == "stereo":
                    H, innovation = np.eye(2), o.value - m
                else:
                    H = bearing_jacobian(m, o.origin)  # (1, 2)
                    innovation = wrap_angle(o.value - bearing(m, o.origin))
                S = H @ C @ H.T + o.noise
                want_ll += multivariate_normal(np.zeros(len(innovation)), S).logpdf(innovation)
                gain = C @ H.T @ np.linalg.inv(S)
                m, C = m + gain @ innovation, C - gain @ H @ C
            assert ll[b, i] == pytest.approx(want_ll, rel=1e-9)
            want = m + np.linalg.cholesky(0.5 * (C + C.T) + 1e-8 * np.eye(2)) @ z[b, i]
            np.testing.assert_allclose(new[b, i], want, rtol=1e-9, atol=1e-11)
