"""Motion, transition and sensor models against finite differences and first principles."""

import numpy as np
import pytest

from gazefg import models
from gazefg.types import Control

from conftest import central_difference


@pytest.mark.parametrize("v,omega,dt", [(0.1, 0.0, 1.0), (0.1, 0.3, 1.0), (-0.2, -0.7, 0.5), (0.0, 1.2, 2.0)])
@pytest.mark.parametrize("point", [(2.0, 0.2), (-1.0, 3.0), (0.3, -0.4)])
def test_transition_jacobians_match_finite_differences(point, v, omega, dt):
    F_s, F_u = models.transition_jacobians(np.array(point), v, omega, dt)
    num_s = central_difference(lambda p: models.transition(p, v, omega, dt), point)
    num_u = central_difference(lambda u: models.transition(np.array(point), u[0], u[1], dt), [v, omega])
    np.testing.assert_allclose(F_s, num_s, atol=1e-8)
    np.testing.assert_allclose(F_u, num_u, atol=1e-8)


def test_transition_jacobian_vectorised_over_points():
    pts = np.random.default_rng(0).normal(size=(5, 4, 2))
    _, F_u = models.transition_jacobians(pts, 0.1, 0.2, 1.0)
    assert F_u.shape == (5, 4, 2, 2)
    for idx in np.ndindex(5, 4):
        np.testing.assert_allclose(F_u[idx], models.transition_jacobians(pts[idx], 0.1, 0.2, 1.0)[1])


def test_transition_and_its_jacobians_take_one_control_per_point():
    """Arrays of controls broadcast against the points: each row as if moved with its own control."""
    points = np.array([[2.0, 0.5], [-1.0, 3.0], [0.3, -0.2]])
    v, omega = np.array([0.1, 0.0, 0.3]), np.array([0.05, -0.4, 0.0])
    moved = models.transition(points, v, omega, 1.0)
    _, F_u = models.transition_jacobians(points, v, omega, 1.0, moved)
    for j in range(3):
        np.testing.assert_allclose(moved[j], models.transition(points[j], float(v[j]), float(omega[j]), 1.0), atol=1e-15)
        _, F_u_j = models.transition_jacobians(points[j], float(v[j]), float(omega[j]), 1.0)
        np.testing.assert_allclose(F_u[j], F_u_j, atol=1e-15)


@pytest.mark.parametrize("point,origin", [((2.0, 0.3), (0.0, 0.0)), ((-1.0, 2.0), (0.1, 0.05)), ((0.5, -3.0), (0.0, -0.15))])
def test_measurement_jacobians_match_finite_differences(point, origin):
    num_b = central_difference(lambda p: np.atleast_1d(models.bearing(p, origin)), point)
    np.testing.assert_allclose(models.bearing_jacobian(np.array(point), origin), num_b, atol=1e-8)
    num_s = central_difference(models.stereo, point)
    np.testing.assert_allclose(models.stereo_jacobian(np.array(point)), num_s, atol=1e-8)


def test_displacement_sign_convention():
    # Forward 1 m, then a 90° left turn. The old origin is 1 m behind along the old x axis, which the
    # turned robot sees on its left, at (0, +1) = −(Δx, Δy): so Δ = (0, −1), SPEC's minus sign.
    dx, dy, dth = models.displacement(1.0, np.pi / 2, 1.0)
    np.testing.assert_allclose([dx, dy, dth], [0.0, -1.0, np.pi / 2], atol=1e-12)
    np.testing.assert_allclose(models.transition(np.zeros(2), 1.0, np.pi / 2, 1.0), [0.0, 1.0], atol=1e-12)
    # A point 2 m ahead at the start is 1 m ahead then rotated 90° left: it appears on the right (−y).
    np.testing.assert_allclose(models.transition(np.array([2.0, 0.0]), 1.0, np.pi / 2, 1.0), [0.0, -1.0], atol=1e-12)


@pytest.mark.parametrize("v,omega", [(0.1, 0.0), (0.3, 0.5), (0.2, -1.0)])
def test_transition_agrees_with_the_world_frame_pose_step(v, omega):
    pose = np.array([1.0, -2.0, 0.7])
    landmarks = np.array([[3.0, 1.0], [-1.0, 0.5]])
    before = models.to_robot_frame(landmarks, pose)
    after = models.to_robot_frame(landmarks, models.pose_step(pose, v, omega, 1.0))
    np.testing.assert_allclose(models.transition(before, v, omega, 1.0), after, atol=1e-12)


def test_robot_frame_and_wrap():
    # A robot at (1, 1) facing +y sees the world point (1, 3) 2 m ahead and (0, 1) 1 m to its left.
    got = models.to_robot_frame(np.array([[1.0, 3.0], [0.0, 1.0]]), np.array([1.0, 1.0, np.pi / 2]))
    np.testing.assert_allclose(got, [[2.0, 0.0], [0.0, 1.0]], atol=1e-12)
    np.testing.assert_allclose(models.wrap_angle(np.array([np.pi + 0.1, -np.pi - 0.1, 0.2])), [-np.pi + 0.1, np.pi - 0.1, 0.2])


def test_gaussian_entropy_closed_form():
    cov = np.array([[0.3, 0.1], [0.1, 0.2]])
    expected = 0.5 * np.log((2 * np.pi * np.e) ** 2 * np.linalg.det(cov))
    assert models.gaussian_entropy(cov) == pytest.approx(expected)
    # Monte Carlo: −E[log p(x)] over draws from the same Gaussian (tolerance: 5 standard errors)
    from scipy.stats import multivariate_normal
    x = np.random.default_rng(1).multivariate_normal([0, 0], cov, size=200_000)
    logp = multivariate_normal([0, 0], cov).logpdf(x)
    assert -logp.mean() == pytest.approx(expected, abs=5 * logp.std() / np.sqrt(len(x)))


def test_stopped_robot_has_no_control_noise():
    Q = np.diag([0.01, 0.02])
    assert not models.effective_control_cov(0.0, 0.0, Q).any()
    np.testing.assert_array_equal(models.effective_control_cov(0.1, 0.0, Q), Q)


def test_executed_control_is_the_command_plus_cholesky_of_Q_times_the_draw():
    Q = np.array([[0.04, 0.01], [0.01, 0.02]])
    u = Control(0.1, -0.2)
    draw = np.array([0.5, -1.5])
    L = np.linalg.cholesky(Q)
    np.testing.assert_allclose(models.executed_control(u, Q, draw), np.array(u) + L @ draw, atol=1e-15)
    assert models.executed_control(Control(0.0, 0.0), Q, draw) == Control(0.0, 0.0)  # told to stand still
    assert models.executed_control(u, np.zeros((2, 2)), draw) == u


@pytest.mark.parametrize("Q", [np.diag([0.0, 0.02]), np.diag([0.01, 0.0]), np.array([[0.01, 0.01], [0.01, 0.01]])],
                         ids=["no-v-noise", "no-omega-noise", "rank-one"])
def test_executed_control_with_a_semi_definite_Q_has_exactly_that_covariance(Q):
    """A singular Q (accepted by check_control_cov) has no Cholesky factor; the draws still have
    covariance Q (Monte Carlo, 20 000 draws, tolerance 5 % of the largest variance)."""
    draws = np.random.default_rng(0).standard_normal((20_000, 2))
    got = np.array([models.executed_control(Control(0.1, 0.1), Q, d) for d in draws]) - (0.1, 0.1)
    np.testing.assert_allclose(np.cov(got.T), Q, atol=0.05 * Q.max())


@pytest.mark.parametrize("v,omega,dt", [(0.1, 0.0, 1.0), (0.2, 0.6, 1.0), (-0.15, -0.4, 0.5)])
def test_control_between_inverts_the_motion_model(v, omega, dt):
    start = np.array([1.0, -2.0, 2.8])
    u = models.control_between(start, models.pose_step(start, v, omega, dt), dt)
    assert u == pytest.approx((v, omega), abs=1e-12)


def test_control_between_puts_the_model_end_nearest_an_arc_end():
    """An arc of 0.2 m turning 0.6 rad: v·dt = s·sin φ/φ, and no other v brings the model's end closer."""
    s, phi = 0.2, 0.6
    start = np.array([0.5, 0.3, -1.0])
    c, si = np.cos(start[2]), np.sin(start[2])
    local = np.array([s * np.sin(phi) / phi, s * (1 - np.cos(phi)) / phi])  # the arc's end, start frame
    end = np.array([*(start[:2] + [c * local[0] - si * local[1], si * local[0] + c * local[1]]), start[2] + phi])
    u = models.control_between(start, end, 1.0)
    assert u.v == pytest.approx(s * np.sin(phi) / phi) and u.omega == pytest.approx(phi)

    def miss(v):
        return np.linalg.norm(models.pose_step(start, v, u.omega, 1.0)[:2] - end[:2])

    chord = np.linalg.norm(end[:2] - start[:2])
    assert miss(u.v) == pytest.approx(s * (1 - np.cos(phi)) / phi)
    assert all(miss(u.v) < miss(other) for other in (chord, s, u.v - 1e-3, u.v + 1e-3))
