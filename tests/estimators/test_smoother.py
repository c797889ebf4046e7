"""The GTSAM smoother: its factors against numerical derivatives, its beliefs against gtsam's own
batch solution and marginals, the fixed-lag window, copies and configuration errors."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import L, X
from gtsam.utils.numerical_derivative import numericalDerivative21, numericalDerivative22

from gazefg.errors import ConfigError, EstimatorError
from gazefg.estimators import make_estimator
from gazefg.estimators.smoother import _bearing_residual, _point_residual, _robot_frame_factor
from gazefg.models import pose_step, to_robot_frame
from gazefg.types import Control, Observation

W = np.diag([0.01, 0.02])
Q = np.diag([0.01, 0.01])
POSE = gtsam.Pose2(0.4, -0.2, 0.9)
POINT = np.array([1.5, 1.2])


@pytest.mark.parametrize("residual", [_point_residual(np.array([0.7, 0.9])),
                                      _bearing_residual(0.3, np.array([0.05, -0.1]))])
def test_custom_factor_jacobians_match_numerical_derivatives(residual):
    def error(pose, point):
        return residual(pose.transformTo(point))[0]

    factor = _robot_frame_factor(gtsam.noiseModel.Unit.Create(len(error(POSE, POINT))), X(0), L(0), residual)
    values = gtsam.Values()
    values.insert(X(0), POSE)
    values.insert(L(0), POINT)
    np.testing.assert_allclose(factor.unwhitenedError(values), error(POSE, POINT), atol=1e-12)
    jac, _ = factor.linearize(values).jacobian()  # unit noise: the raw derivatives, columns (pose, point)
    np.testing.assert_allclose(jac[:, :3], numericalDerivative21(error, POSE, POINT), atol=1e-7)
    np.testing.assert_allclose(jac[:, 3:], numericalDerivative22(error, POSE, POINT), atol=1e-7)


def _bearings(pose_world, landmarks_world, rng, sigma):
    r = to_robot_frame(landmarks_world, pose_world)
    return [Observation(j, "bearing", [np.arctan2(p[1], p[0]) + sigma * rng.standard_normal()], [[sigma**2]], (1,))
            for j, p in enumerate(r)]


def _batch_reference(prior_means, prior_covs, controls, observations):
    """The smoother's problem rebuilt from gtsam's stock factors and solved in batch.

    ``observations`` are the bearings made at poses 0…K and ``controls`` the K steps between them,
    as the smoother got them. The graph is solved with Levenberg–Marquardt and its marginals taken
    with gtsam.Marginals. Returns the graph, the solution, and the landmark means (N, 2) and
    covariances (N, 2, 2) in the robot frame of the last pose."""
    from gazefg.estimators.smoother import ODOMETRY_FLOOR, START_SIGMA

    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    graph.add(gtsam.PriorFactorPose2(X(0), gtsam.Pose2(), gtsam.noiseModel.Isotropic.Sigma(3, START_SIGMA)))
    pose = np.zeros(3)
    values.insert(X(0), gtsam.Pose2())
    for j, (m, c) in enumerate(zip(prior_means, prior_covs)):
        graph.add(gtsam.PriorFactorPoint2(L(j), m, gtsam.noiseModel.Gaussian.Covariance(c)))
        values.insert(L(j), m)
    for k, obs in enumerate(observations):
        for o in obs:
            graph.add(gtsam.BearingFactor2D(X(k), L(o.landmark), gtsam.Rot2(o.value[0]),
                                            gtsam.noiseModel.Isotropic.Sigma(1, np.sqrt(o.noise[0, 0]))))
    for k, u in enumerate(controls):
        jac = np.array([[np.cos(u.omega), 0], [-np.sin(u.omega), 0], [0, 1]])
        cov = jac @ Q @ jac.T
        cov += ODOMETRY_FLOOR * np.trace(cov) * np.eye(3)
        graph.add(gtsam.BetweenFactorPose2(X(k), X(k + 1), gtsam.Pose2(u.v, 0, u.omega),
                                           gtsam.noiseModel.Gaussian.Covariance(cov)))
        pose = pose_step(pose, u.v, u.omega, 1.0)
        values.insert(X(k + 1), gtsam.Pose2(*pose))
    result = gtsam.LevenbergMarquardtOptimizer(graph, values).optimize()
    marginals = gtsam.Marginals(graph, result)
    k = len(controls)
    x = result.atPose2(X(k))
    means, covs = [], []
    for j in range(len(prior_means)):
        h_pose, h_point = np.zeros((2, 3), order="F"), np.zeros((2, 2), order="F")
        means.append(x.transformTo(result.atPoint2(L(j)), h_pose, h_point))
        joint = marginals.jointMarginalCovariance([X(k), L(j)]).fullMatrix()
        h = np.hstack((h_pose, h_point))
        covs.append(h @ joint @ h.T)
    return graph, result, np.array(means), np.array(covs)


@pytest.mark.parametrize("lag", [None, 30])
def test_agrees_with_gtsams_batch_solution_and_marginals(lag):
    # Bearings only (stock gtsam factors on both sides), 25 steps of noisy odometry, observations
    # at every step. The fixed lag (30 > 25 steps) marginalises nothing yet.
    rng = np.random.default_rng(4)
    true_world = np.array([[2.5, 0.5], [1.5, -1.0], [3.0, 2.0]])
    prior_means = true_world + rng.normal(0, 0.2, true_world.shape)
    prior_covs = np.array([np.eye(2) * 0.05] * 3)
    belief = make_estimator("smoother", prior_means, prior_covs, control_cov=Q, lag=lag)
    pose = np.zeros(3)
    controls, observations = [], []
    for k in range(25):
        obs = _bearings(pose, true_world, rng, 0.05)
        u = Control(0.1, 0.08 * np.cos(k / 4))
        belief.update(obs)
        belief.predict(u, 1.0)
        controls.append(u)
        observations.append(obs)
        pose = pose_step(pose, u.v + 0.1 * rng.standard_normal(), u.omega + 0.1 * rng.standard_normal(), 1.0)
    # The last prediction enters the graph with the next (non-empty) update.
    obs = _bearings(pose, true_world, rng, 0.05)
    belief.update(obs)
    observations.append(obs)
    graph, optimum, want_means, want_covs = _batch_reference(prior_means, prior_covs, controls, observations)

    # 1. The smoother built exactly this graph: the same error at the optimum and at a perturbed point.
    smoother = belief._graph.smoother
    built = smoother.getFactorsUnsafe() if lag is None else smoother.getFactors()
    perturbed = gtsam.Values()
    for key in optimum.keys():
        perturbed.insert(key, optimum.atPose2(key).retract(rng.normal(0, 0.05, 3)) if gtsam.Symbol(key).chr() == ord("x")
                         else optimum.atPoint2(key) + rng.normal(0, 0.05, 2))
    for values in (optimum, perturbed):
        assert built.error(values) == pytest.approx(graph.error(values), rel=1e-9)
    # 2. Its incremental solution (two Gauss-Newton steps per update) is the batch optimum to a
    # fiftieth of a standard deviation, and the robot-frame covariances from its joint marginals are
    # gtsam.Marginals' to 2 % of their largest entry.
    means, covs = belief.landmarks()
    for m, w, c in zip(means, want_means, want_covs):
        assert np.sqrt((m - w) @ np.linalg.solve(c, m - w)) < 0.02
    scale = np.abs(want_covs).max(axis=(1, 2))
    assert np.all(np.abs(covs - want_covs).max(axis=(1, 2)) < 0.02 * scale)


def test_fixed_lag_survives_long_gaps_and_tracks_full_smoothing():
    # Landmarks seen only now and then, with gaps longer than the window: each must stay in the
    # window (fresh timestamps) and the belief must stay close to full ISAM2's.
    rng = np.random.default_rng(8)
    true_world = np.array([[2.0, 0.5], [-1.0, 1.5]])
    prior = (true_world + 0.1, np.array([np.eye(2) * 0.04] * 2))
    full = make_estimator("smoother", *prior, control_cov=Q)
    windowed = make_estimator("smoother", *prior, control_cov=Q, lag=5)
    pose = np.zeros(3)
    for k in range(150):
        obs = _bearings(pose, true_world, rng, 0.03) if k % 37 in (0, 1) else []
        u = Control(0.05, 0.04)
        for b in (full, windowed):
            b.update(obs)
            b.predict(u, 1.0)
        pose = pose_step(pose, u.v, u.omega, 1.0)
    final = _bearings(pose, true_world, rng, 0.03)
    full.update(final)
    windowed.update(final)
    (m_full, c_full), (m_lag, c_lag) = full.landmarks(), windowed.landmarks()
    np.testing.assert_allclose(m_lag, m_full, atol=0.02)
    np.testing.assert_allclose(c_lag, c_full, rtol=0.05, atol=1e-4)
    assert len(windowed._graph.smoother.timestamps()) == 5 + 1 + 2  # poses in the window + landmarks


def test_updates_between_predictions_and_standing_still():
    belief = make_estimator("smoother", np.array([[2.0, 0.0]]), np.array([np.eye(2) * 0.1]), control_cov=Q)
    obs = [Observation(0, "stereo", [2.05, 0.02], W, (0, 1))]
    belief.update(obs)
    before = [a.copy() for a in belief.landmarks()]
    belief.update([])  # nothing seen: exactly nothing changes
    belief.predict(Control(0.0, 0.0), 1.0)  # standing still: no motion, no noise, no new pose
    for a, b in zip(before, belief.landmarks()):
        np.testing.assert_array_equal(a, b)
    assert belief._pose == 0
    belief.update(obs)  # a second look at the same pose
    assert np.all(np.linalg.eigvalsh(belief.landmarks()[1][0]) < np.linalg.eigvalsh(before[1][0]))


@pytest.mark.parametrize("lag", [None, 4])
def test_copy_on_write(lag):
    rng = np.random.default_rng(1)
    belief = make_estimator("smoother", np.array([[2.0, 0.3], [1.0, -1.0]]), np.array([np.eye(2) * 0.1] * 2),
                            control_cov=Q, lag=lag)
    for k in range(8):
        belief.update([Observation(0, "stereo", [2.0 - 0.1 * k, 0.3] + 0.05 * rng.standard_normal(2), W, (0, 1))])
        belief.predict(Control(0.1, 0.02), 1.0)
    # The policy's use: copy, predict, score, drop. The live smoother is never cloned.
    graph = belief._graph
    twin = belief.copy()
    twin.predict(Control(0.1, 0.3), 1.0)
    del twin
    obs = [Observation(1, "bearing", [-0.8], [[0.01]], (2,))]
    belief.update(obs)
    assert belief._graph is graph
    # A copy that is updated gets its own smoother; the original does not see its update, and the
    # same update applied to both gives the same belief.
    before = [a.copy() for a in belief.landmarks()]
    twin = belief.copy()
    more = [Observation(0, "stereo", [1.2, 0.25], W, (0, 1))]
    twin.update(more)
    for a, b in zip(before, belief.landmarks()):
        np.testing.assert_array_equal(a, b)
    belief.update(more)
    for a, b in zip(twin.landmarks(), belief.landmarks()):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)
    assert twin._graph is not belief._graph


@pytest.mark.parametrize("lag", [0, -3, 2.5, True, "10"])
def test_bad_lag_is_a_config_error(lag):
    with pytest.raises(ConfigError, match=r"lag: must be an integer >= 1"):
        make_estimator("smoother", np.array([[1.0, 0.0]]), np.array([np.eye(2)]), lag=lag)


def test_typo_in_a_parameter_names_the_right_one():
    with pytest.raises(ConfigError, match=r"did you mean 'lag'"):
        make_estimator("smoother", np.array([[1.0, 0.0]]), np.array([np.eye(2)]), lagg=10)


def test_observation_of_an_unknown_landmark():
    belief = make_estimator("smoother", np.array([[1.0, 0.0]]), np.array([np.eye(2)]))
    with pytest.raises(EstimatorError, match="landmark index 2, but the belief tracks 1"):
        belief.update([Observation(2, "stereo", [1.0, 0.0], W, (0, 1))])
