"""The structured algebra that keeps the estimators cheap at hundreds of landmarks, against the dense
computations it replaces: filterpy's EKF over the whole joint state, the dense robot-frame product
``J Σ Jᵀ``, gtsam's joint marginal of every key, and the joint reward on every landmark. And copy
semantics: a live what-if copy never makes the live belief clone its state."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import L, X

from gazefg import Rig
from gazefg.estimators import joint as joint_module
from gazefg.estimators import make_estimator
from gazefg.estimators import smoother as smoother_module
from gazefg.estimators.joint import JointGaussian, initial_moments, robot_frame_joint
from gazefg.policy import make_policy
from gazefg.reward.joint import _cone_distance, joint_information_gains, within_reach
from gazefg.testing import DenseSlamFilter
from gazefg.types import Control, Observation

W = np.diag([0.01, 0.02])
Q = np.array([[0.01, 0.002], [0.002, 0.02]])


def _random_prior(rng, n):
    means = rng.uniform(-3.0, 4.0, (n, 2))
    a = rng.normal(0.0, 0.3, (n, 2, 2))
    return means, a @ a.transpose(0, 2, 1) + 0.02 * np.eye(2)


def _observations(rng, state, landmarks):
    """Noisy observations of the given landmarks from the state's pose: stereo, a bearing from the
    origin and one from an offset camera, by turns; a landmark may appear twice."""
    out = []
    for i, j in enumerate(landmarks):
        p, th = state[:2], state[2]
        c, s = np.cos(th), np.sin(th)
        r = np.array([[c, s], [-s, c]]) @ (state[3 + 2 * j:5 + 2 * j] - p)
        kind = ("stereo", "bearing", "offset")[i % 3]
        if kind == "stereo":
            out.append(Observation(j, "stereo", r + rng.normal(0, 0.1, 2), W, (0, 1)))
        else:
            origin = np.zeros(2) if kind == "bearing" else np.array([0.05, -0.1])
            beta = np.arctan2(r[1] - origin[1], r[0] - origin[0]) + rng.normal(0, 0.05)
            out.append(Observation(j, "bearing", [beta], [[0.0025]], (0,), origin=origin))
    return out


def _assert_gaussians_equal(mean, cov, want_mean, want_cov, tol=1e-12):
    scale = np.abs(want_cov).max()
    assert np.abs(cov - want_cov).max() <= tol * scale, np.abs(cov - want_cov).max() / scale
    assert np.abs(mean - want_mean).max() <= tol * (1.0 + np.abs(want_mean).max())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_joint_gaussian_is_filterpys_dense_ekf(seed):
    """Predictions (one, two or three before an update, so the lazy cross covariance composes) and
    sequential updates of several observations each (relinearised in between) give filterpy's dense
    joint EKF to 1e-12 — also while a copy is alive, which keeps its own state."""
    rng = np.random.default_rng(seed)
    n = 6
    state, cov = initial_moments(*_random_prior(rng, n))
    fast, dense = JointGaussian(state, cov), DenseSlamFilter(state, cov)
    for step in range(12):
        for _ in range(1 + step % 3):
            v, omega = rng.uniform(-0.3, 0.3), rng.uniform(-0.5, 0.5)
            fast.predict_control(v, omega, 0.7, Q)
            dense.predict_control(v, omega, 0.7, Q)
        _assert_gaussians_equal(fast.mean, fast.cov, dense.x, dense.P)
        twin = fast.twin() if step % 2 else None
        kept = None if twin is None else (twin.mean, twin.cov)
        observations = _observations(rng, dense.x, rng.choice(n, size=1 + step % 4))
        fast.update(observations)
        for obs in observations:
            dense.update_observation(obs)
        _assert_gaussians_equal(fast.mean, fast.cov, dense.x, dense.P)
        if twin is not None:
            np.testing.assert_array_equal(twin.mean, kept[0])
            np.testing.assert_array_equal(twin.cov, kept[1])


def test_robot_frame_blocks_are_the_dense_product():
    """Any landmarks' robot-frame block (in any order), every landmark's 2 × 2 block and the joint
    log-determinant equal the dense ``J Σ Jᵀ`` of the whole state, a pending prediction included."""
    rng = np.random.default_rng(5)
    a = rng.normal(size=(3 + 2 * 7, 3 + 2 * 7))
    g = JointGaussian(rng.normal(size=3 + 2 * 7), a @ a.T)
    g.predict_control(0.2, 0.3, 1.0, Q)
    g.predict_control(-0.1, 0.2, 1.0, Q)
    means, joint = robot_frame_joint(g.mean, g.cov)
    rows = np.array([[8, 9], [2, 3], [12, 13]]).reshape(-1)
    m, c = g.robot_frame([4, 1, 6])
    _assert_gaussians_equal(m, c, means[[4, 1, 6]], joint[np.ix_(rows, rows)])
    m, blocks = g.robot_frame_blocks()
    want = np.array([joint[2 * i:2 * i + 2, 2 * i:2 * i + 2] for i in range(7)])
    _assert_gaussians_equal(m, blocks, means, want)
    assert g.robot_frame_logdet() == pytest.approx(np.linalg.slogdet(joint)[1], rel=1e-12)


@pytest.mark.parametrize("name", ["ekf-slam", "smoother"])
@pytest.mark.parametrize("direct", [True, False], ids=["direct", "lemma"])
def test_joint_entropy_is_the_dense_log_determinant(name, direct, monkeypatch):
    """The entropy from the observed landmarks' block and the others' 2 × 2 blocks (the matrix
    determinant lemma) is the dense 2N-dimensional Gaussian entropy of J Σ Jᵀ: at the start, with
    some landmarks observed, and predicted."""
    from gazefg.models import gaussian_entropy

    monkeypatch.setattr(joint_module, "_DIRECT_LOGDET_UP_TO", 100 if direct else 0)
    rng = np.random.default_rng(8)
    belief = make_estimator(name, *_random_prior(rng, 9), control_cov=Q)

    def dense() -> float:
        g = belief._gaussian()
        return float(gaussian_entropy(robot_frame_joint(g.mean, g.cov)[1]))

    assert belief.entropy() == pytest.approx(dense(), rel=1e-12)
    for step in range(6):
        belief.update(_observations(rng, belief._gaussian().mean, [step % 3, 5]))
        belief.predict(Control(0.1, 0.2), 1.0)
        assert belief.entropy() == pytest.approx(dense(), rel=1e-10)


def test_ekf_slam_updates_in_place_unless_a_copy_is_alive():
    """The policy's what-if copy is gone when the next update comes: that update writes the
    covariance in place. A copy still alive keeps its arrays, and the update writes a new one in
    the same single pass (no clone first)."""
    rng = np.random.default_rng(3)
    belief = make_estimator("ekf-slam", *_random_prior(rng, 20), control_cov=Q)
    policy = make_policy("active", Rig.paper(), samples=10)
    policy.reset(np.random.default_rng(0))
    for step in range(3):
        policy.choose(belief, Control(0.1, 0.05), 0)
        belief.predict(Control(0.1, 0.05), 1.0)
        base = belief.gaussian.base
        belief.update(_observations(rng, belief.gaussian.mean, [step, step + 1]))
        assert belief.gaussian.base is base  # written in place
    twin = belief.copy()
    before = (twin.gaussian.mean, twin.gaussian.cov, *twin.landmarks())
    belief.update(_observations(rng, belief.gaussian.mean, [4]))
    assert belief.gaussian.base is not twin.gaussian.base
    for a, b in zip(before, (twin.gaussian.mean, twin.gaussian.cov, *twin.landmarks())):
        np.testing.assert_array_equal(a, b)
    del twin
    base = belief.gaussian.base
    belief.update(_observations(rng, belief.gaussian.mean, [5]))
    assert belief.gaussian.base is base


def _gtsam_robot_frame(belief):
    """The robot-frame means (N, 2) and joint covariance (2N, 2N) from gtsam's joint marginal of the
    current pose and *every* landmark (the dense computation the smoother no longer does)."""
    graph = belief._graph
    isam = graph.smoother if graph.lag is None else graph.smoother.getISAM2()
    n = belief.n_landmarks
    keys = [X(belief._pose)] + [L(j) for j in range(n)]
    cov = isam.jointMarginalCovariance(keys).fullMatrix()
    pose = graph.smoother.calculateEstimatePose2(keys[0])
    state = np.concatenate(([pose.x(), pose.y(), pose.theta()],
                            np.ravel([graph.smoother.calculateEstimatePoint2(k) for k in keys[1:]])))
    rot = np.eye(len(cov))
    c, s = np.cos(pose.theta()), np.sin(pose.theta())
    rot[:2, :2] = [[c, -s], [s, c]]  # gtsam's body-frame pose tangent to (x, y, θ)
    return state, rot @ cov @ rot.T


@pytest.mark.parametrize("lag", [None, 4])
def test_smoother_marginals_are_gtsams_joint_marginal_of_every_key(lag):
    """Only the pose and the observed landmarks are asked of gtsam; the belief still equals
    gtsam's joint marginal of the pose and every landmark (the never-observed ones are their
    priors), and a prediction of it equals filterpy's dense prediction of that marginal."""
    rng = np.random.default_rng(11)
    prior = _random_prior(rng, 7)
    belief = make_estimator("smoother", *prior, control_cov=Q, lag=lag)
    for step in range(10):
        belief.update(_observations(rng, belief.summary.mean, [step % 3, 1 + step % 4]))  # landmarks 0-4
        belief.predict(Control(0.1, 0.1 * np.sin(step)), 1.0)
    belief.update(_observations(rng, belief.summary.mean, [2, 3]))
    state, cov = _gtsam_robot_frame(belief)
    assert belief._observed == {0, 1, 2, 3, 4}
    means, joint = robot_frame_joint(state, cov)
    got_means, got_covs = belief.landmarks()
    want = np.array([joint[2 * i:2 * i + 2, 2 * i:2 * i + 2] for i in range(7)])
    _assert_gaussians_equal(got_means, got_covs, means, want, tol=1e-9)
    rows = np.array([[12, 13], [0, 1], [6, 7]]).reshape(-1)
    _assert_gaussians_equal(*belief.marginal([6, 0, 3]), means[[6, 0, 3]], joint[np.ix_(rows, rows)], tol=1e-9)

    dense = DenseSlamFilter(state, cov)
    dense.predict_control(0.1, -0.2, 1.0, Q)
    belief.predict(Control(0.1, -0.2), 1.0)
    means, joint = robot_frame_joint(dense.x, dense.P)
    _assert_gaussians_equal(*belief.marginal(range(7)), means, joint, tol=1e-9)


@pytest.mark.parametrize("lag", [None, 4])
def test_smoother_copy_never_needs_the_graph(lag, monkeypatch):
    """A what-if copy holds no graph: the live belief goes on updating its own smoother while the
    copy is alive, nothing is rebuilt, and the copy is unchanged. Only a copy that is updated
    itself rebuilds a smoother (by replaying the updates), and then agrees with the original."""
    rng = np.random.default_rng(2)
    belief = make_estimator("smoother", *_random_prior(rng, 4), control_cov=Q, lag=lag)
    for step in range(6):
        belief.update(_observations(rng, belief.summary.mean, [step % 4]))
        belief.predict(Control(0.1, 0.05), 1.0)
    rebuilt = []
    original = smoother_module._Graph.replayed.__func__
    monkeypatch.setattr(smoother_module._Graph, "replayed",
                        classmethod(lambda cls, *a: rebuilt.append(a) or original(cls, *a)))
    graph = belief._graph
    twin = belief.copy()
    twin.predict(Control(0.1, 0.3), 1.0)
    twin.information_gains([0, 1], Rig.paper(), 10, np.random.default_rng(0))
    kept = [a.copy() for a in twin.landmarks()]
    assert twin._graph is None
    more = _observations(rng, belief.summary.mean, [1, 2])
    belief.update(more)
    belief.landmarks()
    assert belief._graph is graph and not rebuilt
    for a, b in zip(kept, twin.landmarks()):
        np.testing.assert_array_equal(a, b)
    other = belief.copy()
    after = _observations(rng, belief.summary.mean, [3])
    other.update(after)
    belief.update(after)
    assert len(rebuilt) == 1 and other._graph is not belief._graph
    for a, b in zip(other.landmarks(), belief.landmarks()):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("pending", [1, 2, 3])
def test_ekf_what_if_reads_only_the_scored_landmarks(pending):
    """On a copy predicted once or more, the decision reads the scored landmarks' predicted moments
    (equal to the prediction applied to every landmark later) without predicting the others, and the
    live belief's states are never touched."""
    rng = np.random.default_rng(4)
    belief = make_estimator("ekf", *_random_prior(rng, 30), control_cov=Q)
    belief.update([Observation(0, "stereo", np.array([1.0, 0.5]), W, (0, 1))])
    states = belief._states
    kept = list(states)
    twin = belief.copy()
    for k in range(pending):
        twin.predict(Control(0.1 + 0.05 * k, -0.2), 1.0)
    twin.information_gains([3, 7], Rig.paper(), 10, np.random.default_rng(1))
    m, c = twin.moments([7, 3])
    assert twin._states is states and len(twin._pending) == pending  # no landmark was predicted
    settled = twin.landmarks()
    np.testing.assert_allclose(m, settled[0][[7, 3]], rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(c, settled[1][[7, 3]], rtol=1e-14, atol=1e-15)
    assert belief._states is states and states == kept  # the live belief's states, unchanged


def test_cone_distance_is_zero_exactly_where_the_rig_sees():
    """The distance to the union of the cones is 0 for points some camera sees in some mode, > 0
    elsewhere, and a lower bound on the distance to any visible point (checked on a fine grid)."""
    rig = Rig(Rig.paper().cameras[:2] + (Rig.paper().cameras[2].__class__("off", np.deg2rad(60), 2.0, (0.1, -0.2)),),
              {"a": (0.0, 0.3, -0.4), "b": (1.0, -1.2, 2.5)})
    rng = np.random.default_rng(0)
    points = rng.uniform(-4, 4, (4000, 2))
    dist = _cone_distance(points, rig).min(axis=1)
    seen = rig.visible_per_mode(points[:, None, :]).any(axis=(1, 2))
    assert np.all(dist[seen] == 0.0) and np.all(dist[~seen] > 0.0)
    grid = np.stack(np.meshgrid(np.linspace(-4, 4, 401), np.linspace(-4, 4, 401)), -1).reshape(-1, 2)
    visible = grid[rig.visible_per_mode(grid[:, None, :]).any(axis=(1, 2))]
    nearest = np.sqrt(((points[:200, None, :] - visible[None]) ** 2).sum(-1)).min(axis=1)
    assert np.all(dist[:200] <= nearest + 1e-12) and np.all(nearest - dist[:200] < 0.03)  # grid step 0.02


def test_landmarks_out_of_reach_are_not_seen_by_draws():
    """Landmarks judged out of reach at k = 4 (probability < exp(−8) ≈ 3·10⁻⁴ per draw) are inside
    no cone for any of 2000 of their draws; those within reach at k = 1 often are."""
    rig = Rig.paper()
    rng = np.random.default_rng(1)
    means = rng.uniform(-8, 8, (300, 2))
    a = rng.normal(0, 1, (300, 2, 2)) * rng.uniform(0.05, 1.5, (300, 1, 1))
    covs = a @ a.transpose(0, 2, 1) + 1e-4 * np.eye(2)
    draws = means[:, None, :] + np.einsum("nij,nkj->nki", np.linalg.cholesky(covs), rng.standard_normal((300, 2000, 2)))
    hit = rig.visible_per_mode(draws[..., None, :]).any(axis=(2, 3)).mean(axis=1)  # fraction of draws seen
    out = ~within_reach(means, covs, rig, 4.0)
    assert out.sum() > 100 and np.all(hit[out] == 0.0)
    near = within_reach(means, covs, rig, 1.0)
    assert np.mean(hit[near] > 0) > 0.5
    bad = within_reach(np.array([[np.nan, 0.0], [50.0, 0.0]]), np.array([np.eye(2)] * 2), rig, 4.0)
    assert bad.tolist() == [True, False]  # a non-finite belief is passed on (the reward reports it)


def test_small_maps_draw_every_landmark_exactly_as_the_dense_reward():
    rng = np.random.default_rng(6)
    belief = make_estimator("ekf-slam", *_random_prior(rng, joint_module.DRAW_ALL_UP_TO), control_cov=Q)
    belief.update(_observations(rng, belief.gaussian.mean, [0, 3]))
    belief.predict(Control(0.1, 0.1), 1.0)
    rig = Rig.paper()
    got = belief.information_gains([2, 5], rig, 20, np.random.default_rng(9))
    want = joint_information_gains(*belief.robot_frame(), [2, 5], rig, 20, np.random.default_rng(9))
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)


def _far_map(rng, far):
    """Eight landmarks around the robot and ``far`` more 40-60 m away, all well localised."""
    near = np.column_stack((rng.uniform(0.5, 2.5, 8), rng.uniform(-1.5, 1.5, 8)))
    angle = rng.uniform(0, 2 * np.pi, far)
    distant = np.column_stack(np.array([np.cos(angle), np.sin(angle)]) * rng.uniform(40, 60, far))
    return np.vstack((near, distant)), np.array([np.eye(2) * 0.04] * (8 + far))


@pytest.mark.parametrize("name", ["ekf-slam", "smoother"])
def test_a_decision_involves_only_the_landmarks_within_reach(name, monkeypatch):
    """With 200 landmarks far out of view the reward gets the scored ones and those near the robot;
    its gains are the joint reward on exactly their joint block, and within Monte-Carlo error the
    reward on the whole belief (the far landmarks are never seen)."""
    rng = np.random.default_rng(7)
    belief = make_estimator(name, *_far_map(rng, 200), control_cov=Q)
    belief.update([Observation(1, "stereo", belief.landmarks()[0][1] + 0.05, W, (0, 1))])
    belief.predict(Control(0.1, 0.05), 1.0)
    targets = [2, 150]  # one near, one far
    passed = []
    monkeypatch.setattr(joint_module, "joint_information_gains",
                        lambda means, *a, **k: passed.append(k.get("landmarks", a[-1])) or joint_information_gains(means, *a, **k))
    rig = Rig.paper()
    got = belief.information_gains(targets, rig, 4000, np.random.default_rng(3))
    chosen = np.asarray(passed[0])
    assert set(chosen) >= {2, 150} and set(chosen) <= set(range(8)) | {150}
    block = belief.marginal(chosen)
    positions = np.searchsorted(chosen, targets)
    np.testing.assert_array_equal(got, joint_information_gains(*block, positions, rig, 4000, np.random.default_rng(3)))
    dense = joint_information_gains(*belief.robot_frame(), targets, rig, 4000, np.random.default_rng(4))
    assert np.all(np.abs(got - dense) < 0.05 * np.abs(dense).max() + 1e-9)
