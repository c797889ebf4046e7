"""The paper's per-landmark EKF against the EKF equations written out by hand."""

import numpy as np
import pytest

from gazefg import Control, Observation, make_estimator
from gazefg.errors import ConfigError, EstimatorError
from gazefg.models import bearing, gaussian_entropy, transition, transition_jacobians
from gazefg.testing import LandmarkFilters

Q = np.diag([0.01, 0.02])
MEANS = np.array([[2.0, 0.2], [-1.0, 1.0]])
COVS = np.array([[[0.25, 0.05], [0.05, 0.2]], np.eye(2) * 0.36])


def ekf():
    return make_estimator("ekf", MEANS, COVS, control_cov=Q)


def test_predict_is_the_paper_prediction():
    b = ekf()
    b.predict(Control(0.1, 0.3), 1.0)
    means, covs = b.landmarks()
    for j in range(2):
        F_s, F_u = transition_jacobians(MEANS[j], 0.1, 0.3, 1.0)
        np.testing.assert_allclose(means[j], transition(MEANS[j], 0.1, 0.3, 1.0), atol=1e-12)
        np.testing.assert_allclose(covs[j], F_s @ COVS[j] @ F_s.T + F_u @ Q @ F_u.T, atol=1e-12)


def test_stereo_update_is_the_kalman_update():
    b = ekf()
    W = np.diag([0.01, 0.02])
    z = np.array([2.1, 0.1])
    b.update([Observation(0, "stereo", z, W, (0, 1))])
    P = COVS[0]
    K = P @ np.linalg.inv(P + W)
    means, covs = b.landmarks()
    np.testing.assert_allclose(means[0], MEANS[0] + K @ (z - MEANS[0]), atol=1e-12)
    np.testing.assert_allclose(covs[0], P - K @ (P + W) @ K.T, atol=1e-12)
    np.testing.assert_array_equal(means[1], MEANS[1])  # independent landmarks stay untouched


def test_bearing_innovation_is_wrapped():
    """A landmark straight behind: believed bearing just under +π, measured just over −π. The update
    must see a small innovation, not a 2π jump."""
    b = make_estimator("ekf", np.array([[-2.0, 0.01]]), np.eye(2)[None] * 0.1)
    measured = -np.pi + 0.01
    b.update([Observation(0, "bearing", np.array([measured]), np.array([[0.05]]), (0,))])
    mean = b.landmarks()[0][0]
    assert np.hypot(*(mean - [-2.0, 0.01])) < 0.1
    assert mean[1] < 0.01  # moved toward the measured ray (slightly below the −x axis)


def test_copy_is_independent_and_empty_update_is_a_no_op():
    b = ekf()
    c = b.copy()
    c.predict(Control(0.2, -0.5), 1.0)
    c.update([Observation(1, "stereo", np.array([-0.8, 1.1]), np.eye(2) * 0.01, (1, 2))])
    np.testing.assert_array_equal(b.landmarks()[0], MEANS)
    before = [x.copy() for x in b.landmarks()]
    b.update([])
    np.testing.assert_array_equal(b.landmarks()[1], before[1])


@pytest.mark.parametrize("control,dt", [((0.1, 0.4), 1.0), ((-0.2, -1.3), 0.5), ((0.0, 0.0), 1.0)])
@pytest.mark.parametrize("control_cov", [Q, np.array([[0.01, 0.004], [0.004, 0.02]])], ids=["diagonal", "correlated"])
def test_what_if_moments_equal_filterpys_prediction(control, dt, control_cov):
    """The policy scores modes on a copy just predicted: the predicted moments it reads for a few
    landmarks equal the prediction applied to every landmark, and the original does not move."""
    b = make_estimator("ekf", MEANS, COVS, control_cov=control_cov)
    b.update([Observation(0, "stereo", np.array([2.1, 0.1]), np.eye(2) * 0.01, (0, 1))])
    before = b.landmarks()
    what_if = b.copy()
    what_if.predict(Control(*control), dt)
    m, c = what_if.moments([1, 0])
    settled = what_if.landmarks()  # applies filterpy's predict
    np.testing.assert_allclose(m, settled[0][[1, 0]], rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(c, settled[1][[1, 0]], rtol=1e-15, atol=1e-15)
    for kept, was in zip(b.landmarks(), before):  # the original did not move
        np.testing.assert_array_equal(kept, was)


def test_a_nearly_symmetric_prior_is_kept_as_its_symmetric_part():
    """Within numpy.allclose a prior counts as symmetric; the belief keeps its symmetric part, so the
    reward (which treats a covariance asymmetric beyond rounding as not one) scores it."""
    from gazefg import Rig

    cov = np.array([[0.25, 0.05 + 1e-7], [0.05, 0.2]])
    b = make_estimator("ekf", MEANS[:1], cov[None])
    P = b.landmarks()[1][0]
    assert P[0, 1] == P[1, 0] == pytest.approx(0.05 + 5e-8, rel=1e-12)
    assert np.isfinite(b.information_gains([0], Rig.paper(), 10, np.random.default_rng(0))).all()


def test_copies_share_nothing_observable():
    b = ekf()
    c = b.copy()
    d = c.copy()
    c.update([Observation(0, "stereo", np.array([2.5, 0.5]), np.eye(2) * 0.01, (0, 1))])
    d.predict(Control(0.3, 0.0), 1.0)
    d.update([Observation(1, "stereo", np.array([-1.2, 1.0]), np.eye(2) * 0.01, (0, 1))])
    np.testing.assert_array_equal(b.landmarks()[0], MEANS)
    np.testing.assert_array_equal(b.landmarks()[1], COVS)
    assert not np.allclose(c.landmarks()[0][0], d.landmarks()[0][0])
    b.predict(Control(0.1, 0.0), 1.0)
    np.testing.assert_allclose(c.landmarks()[0][1], MEANS[1])  # c never predicted


def test_stopped_robot_keeps_its_belief():
    b = ekf()
    b.predict(Control(0.0, 0.0), 1.0)
    np.testing.assert_allclose(b.landmarks()[1], COVS)


def test_entropy_is_the_sum_over_landmarks():
    expected = sum(0.5 * np.log((2 * np.pi * np.e) ** 2 * np.linalg.det(c)) for c in COVS)
    assert ekf().entropy() == pytest.approx(expected)


def test_bad_priors_and_observations_are_clear_errors():
    with pytest.raises(EstimatorError, match="landmark 2 must be symmetric positive definite"):
        make_estimator("ekf", MEANS, np.array([np.eye(2), -np.eye(2)]))
    with pytest.raises(EstimatorError, match="non-finite"):
        make_estimator("ekf", np.array([[np.nan, 0.0]]), np.eye(2)[None])
    with pytest.raises(EstimatorError, match="non-finite"):
        Observation(0, "stereo", np.array([np.nan, 1.0]), np.eye(2), (0, 1))
    with pytest.raises(EstimatorError, match="tracks 2"):
        ekf().update([Observation(5, "stereo", np.zeros(2), np.eye(2), (0, 1))])
    with pytest.raises(ConfigError, match="has no parameter 'contrl_cov'.*did you mean 'control_cov'"):
        make_estimator("ekf", MEANS, COVS, contrl_cov=Q)
    with pytest.raises(ConfigError, match="unknown estimator 'EKF'.*did you mean 'ekf'"):
        make_estimator("EKF", MEANS, COVS)


def test_an_episode_equals_one_filterpy_ekf_per_landmark(rng):
    """150 steps of predictions and stereo and bearing updates (from the origin and from offset
    cameras, several a step) leave the belief where filterpy's own EKF per landmark
    (gazefg.testing.LandmarkFilters) is, to 1e-10; the entropy follows."""
    W = np.array([[0.01, 0.002], [0.002, 0.02]])
    means = rng.uniform(-3, 3, (4, 2))
    covs = np.array([np.diag(rng.uniform(0.05, 0.5, 2)) for _ in range(4)])
    belief = make_estimator("ekf", means, covs, control_cov=Q)
    reference = LandmarkFilters(means, covs, Q)
    truth = means + rng.normal(scale=0.3, size=(4, 2))
    for _ in range(150):
        control = Control(rng.uniform(0.0, 0.3), rng.uniform(-0.6, 0.6))
        belief.predict(control, 1.0)
        reference.predict(control, 1.0)
        truth = transition(truth, control.v, control.omega, 1.0)
        observations = []
        for j in rng.choice(4, size=rng.integers(0, 4), replace=False).tolist():
            if rng.random() < 0.5:
                observations.append(Observation(j, "stereo", truth[j] + rng.normal(scale=0.1, size=2), W, (0, 1)))
            else:
                origin = rng.choice([0.0, 0.15]) * np.array([0.0, 1.0])
                measured = bearing(truth[j], origin) + rng.normal(scale=0.2)
                observations.append(Observation(j, "bearing", np.array([measured]), np.array([[0.05]]), (0,), origin))
        belief.update(observations)
        reference.update(observations)
        for got, want in zip(belief.landmarks(), reference.landmarks()):
            np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)
    assert belief.entropy() == pytest.approx(float(np.sum(gaussian_entropy(reference.landmarks()[1]))), rel=1e-10)
