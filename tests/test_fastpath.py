"""The float fast path (gazefg/_fastpath.py) against the readable functions it restates: filterpy's own
EKF, the models' vectorised functions, the plain sums."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter

from gazefg import _fastpath as fast
from gazefg.models import (
    BEARING_FLOOR_M2,
    angle_residual,
    bearing,
    bearing_jacobian,
    displacement,
    effective_control_cov,
    stereo,
    stereo_jacobian,
    transition,
    transition_jacobians,
)


def _covariance(rng, scale=1.0):
    a = rng.normal(size=(2, 2)) * scale
    return a @ a.T + 0.01 * scale**2 * np.eye(2)


def _filter(mean, cov) -> ExtendedKalmanFilter:
    kf = ExtendedKalmanFilter(dim_x=2, dim_z=2)
    kf.x, kf.P = np.array(mean, dtype=float), np.array(cov, dtype=float)
    return kf


def _state(kf) -> np.ndarray:
    return np.concatenate((kf.x, kf.P.ravel()))


def test_prediction_is_filterpys(rng):
    """x⁺ and P⁺ of several landmarks equal filterpy's predict fed by models.transition and the
    vectorised Jacobians (F = F_s, Q = F_u Q_c F_uᵀ)."""
    for _ in range(300):
        means, covs = rng.uniform(-4, 4, (3, 2)), np.array([_covariance(rng) for _ in range(3)])
        v, omega, dt = rng.uniform(-0.5, 0.5), rng.uniform(-1.5, 1.5), rng.choice([1.0, 0.5, 0.1])
        control_cov = _covariance(rng, 0.1)
        states = [(*m, *c.ravel()) for m, c in zip(means.tolist(), covs)]
        got = np.array(fast.predicted_landmarks(states, *displacement(v, omega, dt), dt,
                                                effective_control_cov(v, omega, control_cov).tolist()))
        moved = transition(means, v, omega, dt)
        F_s, F_u = transition_jacobians(means, v, omega, dt, moved)
        for j in range(3):
            kf = _filter(means[j], covs[j])
            kf.F, kf.Q = F_s, F_u[j] @ control_cov @ F_u[j].T
            kf.predict_x = lambda u: None  # the state prediction is f(x, û), not F x
            kf.x = moved[j]
            kf.predict()
            np.testing.assert_allclose(got[j], _state(kf), rtol=1e-12, atol=1e-12)


def test_updates_are_filterpys(rng):
    """One stereo or bearing update equals filterpy's ExtendedKalmanFilter.update on the same prior,
    measurement and noise (bearings from the origin and from an offset camera, innovations across ±π)."""
    for _ in range(300):
        mean, cov = rng.uniform(-4, 4, 2), _covariance(rng, rng.choice([0.05, 0.5, 2.0]))
        W = _covariance(rng, 0.1)
        z = mean + rng.normal(size=2)
        kf = _filter(mean, cov)
        kf.update(z, stereo_jacobian, stereo, R=W)
        got = fast.stereo_update((*mean, *cov.ravel()), z.tolist(), W.tolist())
        np.testing.assert_allclose(got, _state(kf), rtol=1e-12, atol=1e-12)

        origin, var = rng.choice([0.0, 0.15], size=2) * rng.choice([-1, 1], size=2), rng.uniform(1e-3, 0.2)
        measured = float(angle_residual(bearing(mean, origin) + rng.normal(scale=0.5), 0.0))
        kf = _filter(mean, cov)
        kf.update(np.array([measured]), lambda x, o=origin: bearing_jacobian(x, o),
                  lambda x, o=origin: np.atleast_1d(bearing(x, o)), R=np.array([[var]]), residual=angle_residual)
        got = fast.bearing_update((*mean, *cov.ravel()), measured, var, origin.tolist(), BEARING_FLOOR_M2)
        np.testing.assert_allclose(got, _state(kf), rtol=1e-12, atol=1e-12)


def test_a_bearing_across_the_back_is_wrapped():
    """Believed just under +π, measured just over −π: the innovation is 0.02 rad, not 2π − 0.02."""
    state = (-2.0, 0.01, 0.1, 0.0, 0.0, 0.1)
    kf = _filter(state[:2], np.reshape(state[2:], (2, 2)))
    measured = -np.pi + 0.01
    kf.update(np.array([measured]), bearing_jacobian, lambda x: np.atleast_1d(bearing(x)), R=np.array([[0.05]]),
              residual=angle_residual)
    got = fast.bearing_update(state, measured, 0.05, (0.0, 0.0), BEARING_FLOOR_M2)
    np.testing.assert_allclose(got, _state(kf), rtol=1e-12, atol=1e-12)
    assert abs(got[1] - state[1]) < 0.05


def test_bearing_linearisations_are_the_models(rng):
    means, origins = rng.uniform(-3, 3, (5, 2)), np.array([[0.0, 0.0], [0.0, 0.15], [0.1, -0.2]])
    means[0] = origins[1]  # on a camera: the floored Jacobian
    jacobians, predicted = fast.bearing_linearisations(means.tolist(), origins.tolist(), BEARING_FLOOR_M2)
    for i, (m, o) in enumerate((m, o) for m in means for o in origins):
        np.testing.assert_allclose(jacobians[i], bearing_jacobian(m, o)[0], rtol=1e-15)
        assert predicted[i] == pytest.approx(float(bearing(m, o)), abs=1e-15)


def test_draw_kl_is_the_sum(rng):
    c, q, e00, e01, e11, innovation, sx, sy = rng.normal(size=(8, 3, 4, 5))
    want = c + q * innovation**2 + e00 * sx**2 + e01 * sx * sy + e11 * sy**2
    np.testing.assert_allclose(fast.draw_kl(c, q, e00, e01, e11, innovation, sx, sy), want, rtol=1e-12, atol=1e-14)


def test_shallow_copy_is_copy_copy():
    class Thing:
        def __init__(self):
            self.items, self.n = [1, 2], 3

    thing = Thing()
    twin, reference = fast.shallow_copy(thing), copy.copy(thing)
    assert type(twin) is Thing and twin.__dict__ == reference.__dict__ and twin is not thing
    assert twin.items is thing.items  # shallow, as copy.copy


def test_combined_stereo_is_the_stacked_form():
    """n stereo points as one, against the same quantities in stacked numpy (numpy.linalg's inverses
    and determinants): ẑ = A⁻¹ Σ R_k⁻¹ z_k, A⁻¹, the scatter Σ z_kᵀR_k⁻¹z_k − ẑᵀAẑ, the log factor."""
    rng = np.random.default_rng(12)
    for n in (2, 3, 5):
        z = rng.normal([1.5, 0.3], 0.2, (n, 2))
        R = np.array([_covariance(rng, 0.1) for _ in range(n)])
        info = np.linalg.inv(R)
        A = info.sum(axis=0)
        noise = np.linalg.inv(A)
        value = noise @ np.einsum("kde,ke->d", info, z)
        scatter = np.einsum("kd,kde,ke->", z, info, z) - value @ A @ value
        log_factor = (-0.5 * scatter - (n - 1) * np.log(2 * np.pi)
                      - 0.5 * (np.log(np.linalg.det(A)) + np.log(np.linalg.det(R)).sum()))
        got_value, got_noise, got_scatter, got_log_factor = fast.combined_stereo(z.tolist(), R.tolist())
        np.testing.assert_allclose(got_value, value, rtol=1e-12)
        np.testing.assert_allclose(got_noise, noise, rtol=1e-12)
        assert got_scatter == pytest.approx(scatter, rel=1e-9, abs=1e-9)
        assert got_log_factor == pytest.approx(log_factor, rel=1e-9, abs=1e-9)
