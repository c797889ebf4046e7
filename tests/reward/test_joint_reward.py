"""The joint MI (gazefg.reward.joint) against independent truths: the per-landmark reward, a dense
per-draw reference without Woodbury or pattern sharing, and the linear-Gaussian closed form."""

from __future__ import annotations

import numpy as np
import pytest

from gazefg.errors import EstimatorError
from gazefg.reward import landmark_information_gains
from gazefg.reward.joint import joint_information_gains, joint_kl_samples
from gazefg.reward.mi import hypothetical_observations
from gazefg.rig import Camera, Rig

RIG = Rig.paper()


def _correlated(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """n landmarks ahead of the robot, with cross covariances like a shared pose error gives."""
    rng = np.random.default_rng(seed)
    means = np.column_stack((rng.uniform(0.8, 2.2, n), rng.uniform(-1.0, 1.0, n)))
    shared = rng.normal(size=(2 * n, 3)) * 0.15
    cov = shared @ shared.T + np.kron(np.eye(n), np.diag([0.03, 0.05]))
    return means, cov


def _all_seeing_rig() -> Rig:
    """Three cameras that see everything, everywhere: every draw gives three stereo pairs."""
    cams = tuple(Camera(name, 2 * np.pi, 1000.0) for name in ("left", "middle", "right"))
    return Rig(cams, {"a": (0.0, 0.0, 0.0), "b": (0.5, 0.0, -0.5)})


@pytest.mark.parametrize("samples", [1, 10, 100])
def test_one_landmark_equals_the_per_landmark_reward(samples):
    # Same seed, same draws, same noise: the joint code must reduce to mi.py's 2-D computation.
    means = np.array([[1.6, 0.4]])
    cov = np.array([[0.2, 0.05], [0.05, 0.3]])
    joint = joint_information_gains(means, cov, [0], RIG, samples, np.random.default_rng(7))
    single = landmark_information_gains(means, cov[None], RIG, samples, np.random.default_rng(7))
    assert joint.shape == (1, len(RIG.mode_names))
    np.testing.assert_allclose(joint, single, rtol=1e-10, atol=1e-12)
    assert np.all(single > 0)  # the case is not trivially zero


def _dense_reference(means, cov, targets, rig, samples, rng, lift=None):
    """Per draw: the full joint information update (C⁻¹ + Λ)⁻¹ and KL of the target marginal,
    written out directly — no Woodbury, no sharing across patterns.

    With ``lift = (Σ, J)``, where ``cov = J Σ Jᵀ`` is the robot-frame image of a belief Σ over pose
    and world landmarks, the update is made in that joint state instead (information Jᵀ Λ J) and
    mapped back: posterior J (Σ⁻¹ + Jᵀ Λ J)⁻¹ Jᵀ, mean shift J (Σ⁻¹ + Jᵀ Λ J)⁻¹ Jᵀ η."""
    n, n_modes = len(means), len(rig.mode_names)
    normal = rng.standard_normal((samples * n_modes, 2 * n)) @ np.linalg.cholesky(cov).T
    draws = (means.reshape(-1) + normal).reshape(samples, n_modes, n, 2).transpose(2, 0, 1, 3)
    hyp = hypothetical_observations(rig, means, draws, rng)
    prior_info = np.linalg.inv(cov)
    info_matrix, info_vector = hyp.info_matrix, hyp.info_vector
    out = np.zeros((len(targets), samples, n_modes))
    for k in range(samples):
        for m in range(n_modes):
            lam = np.zeros((2 * n, 2 * n))
            eta = np.zeros(2 * n)
            for j in range(n):
                col = hyp.column[j, k, m]
                if col:
                    lam[2 * j:2 * j + 2, 2 * j:2 * j + 2] = info_matrix[j, col]
                    eta[2 * j:2 * j + 2] = info_vector[j, k, m]
            if not lam.any():
                continue
            if lift is None:
                post = np.linalg.inv(prior_info + lam)
            else:
                sigma, jac = lift
                post = jac @ np.linalg.inv(np.linalg.inv(sigma) + jac.T @ lam @ jac) @ jac.T
            shift = post @ eta
            for i, t in enumerate(targets):
                sl = slice(2 * t, 2 * t + 2)
                p, q, d = cov[sl, sl], post[sl, sl], shift[sl]
                p_inv = np.linalg.inv(p)
                out[i, k, m] = 0.5 * (np.trace(p_inv @ q) - 2 + d @ p_inv @ d
                                      + np.log(np.linalg.det(p) / np.linalg.det(q)))
    return out


@pytest.mark.parametrize("targets", [[0, 1], [2], [3, 0]])
def test_matches_a_dense_per_draw_reference(targets):
    means, cov = _correlated(4, seed=3)
    got = joint_kl_samples(means, cov, targets, RIG, 25, np.random.default_rng(11))
    want = _dense_reference(means, cov, targets, RIG, 25, np.random.default_rng(11))
    np.testing.assert_allclose(got, want, rtol=1e-8, atol=1e-12)
    assert np.count_nonzero(want) > 50  # many draws see something: the comparison has teeth


def test_linear_gaussian_closed_form():
    # Every landmark is seen in stereo by three pairs in every mode: the model is linear-Gaussian and
    # the MI about target t is ½·ln(det C_tt / det Σ_post,tt) exactly (the sanity anchor of docs/model.md,
    # for a joint update). Monte Carlo: the mean of 6000 × 2 draws within 4 standard errors.
    rig = _all_seeing_rig()
    means, cov = _correlated(3, seed=5)
    lam = np.kron(np.eye(3), 3 * np.linalg.inv(rig.stereo_cov))
    post = np.linalg.inv(np.linalg.inv(cov) + lam)
    kl = joint_kl_samples(means, cov, [0, 2], rig, 6000, np.random.default_rng(2))
    for i, t in enumerate([0, 2]):
        sl = slice(2 * t, 2 * t + 2)
        exact = 0.5 * np.log(np.linalg.det(cov[sl, sl]) / np.linalg.det(post[sl, sl]))
        draws = kl[i].ravel()
        stderr = draws.std() / np.sqrt(draws.size)
        assert abs(draws.mean() - exact) < 4 * stderr, (draws.mean(), exact, stderr)
        assert stderr < 0.01 * exact  # the check is tight


def test_another_landmark_informs_the_target_only_through_cross_covariance():
    # Landmark 0 is behind the robot (never in a cone), landmark 1 straight ahead, close and well
    # known (always seen by all three forward cameras in mode a).
    means = np.array([[-2.0, 0.0], [1.5, 0.0]])
    cov = np.diag([0.2, 0.2, 0.002, 0.002])
    cov[0, 2] = cov[2, 0] = 0.018  # x errors shared, as a shared pose error would
    block = cov.copy()
    block[0, 2] = block[2, 0] = 0.0
    a = RIG.mode_index("a")
    with_cross = joint_information_gains(means, cov, [0], RIG, 400, np.random.default_rng(1))
    without = joint_information_gains(means, block, [0], RIG, 400, np.random.default_rng(1))
    assert np.all(without == 0.0)
    # The closed form for mode a (three stereo pairs of landmark 1, linear-Gaussian):
    lam = np.zeros((4, 4))
    lam[2:, 2:] = 3 * np.linalg.inv(RIG.stereo_cov)
    post = np.linalg.inv(np.linalg.inv(cov) + lam)
    exact = 0.5 * np.log(np.linalg.det(cov[:2, :2]) / np.linalg.det(post[:2, :2]))
    assert exact > 0.1  # a sizeable gain, not rounding noise
    assert with_cross[0, a] == pytest.approx(exact, rel=0.1)


def test_nothing_visible_gives_exactly_zero():
    means = np.array([[-2.0, 0.5], [-1.0, -3.0]])
    cov = np.diag([0.01, 0.01, 0.02, 0.02])
    gains = joint_information_gains(means, cov, [0, 1], RIG, 50, np.random.default_rng(0))
    assert gains.shape == (2, len(RIG.mode_names))
    assert np.all(gains == 0.0)


def test_not_positive_definite_is_an_estimator_error():
    means = np.array([[1.0, 0.0], [2.0, 0.0]])
    cov = np.ones((4, 4))
    with pytest.raises(EstimatorError, match="not positive definite"):
        joint_information_gains(means, cov, [0], RIG, 10, np.random.default_rng(0))


@pytest.mark.parametrize("where", ["mean", "covariance"])
def test_a_non_finite_belief_is_an_estimator_error_naming_the_landmark(where):
    """Not NaN gains for the policy's argmax (np.linalg.cholesky does not reject NaN)."""
    means = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 1.0]])
    cov = np.eye(6) * 0.2
    if where == "mean":
        means[1, 0] = np.nan
    else:
        cov[2:4, :] = np.nan
    with pytest.raises(EstimatorError, match="not finite for landmark 2$"):
        joint_information_gains(means, cov, [0, 1], RIG, 10, np.random.default_rng(0))


def test_updating_in_robot_frame_equals_lifting_into_the_joint_state():
    """The design choice of reward/joint.py (its step 3): observations of robot-frame positions
    update the robot-frame joint Gaussian C = J Σ Jᵀ directly. For a belief over pose + world
    landmarks, joint_kl_samples on C gives, draw by draw, the KLs of lifting the same observations
    into the joint state (information Jᵀ Λ J), updating there and mapping back."""
    from gazefg.estimators.joint import robot_frame_jacobian

    rng = np.random.default_rng(9)
    pose = np.array([0.3, -0.2, 0.5])
    seen_from_robot, _ = _correlated(3, seed=4)  # ahead of the robot, so the cameras see them
    c, s = np.cos(pose[2]), np.sin(pose[2])
    world = pose[:2] + seen_from_robot @ np.array([[c, -s], [s, c]]).T
    state = np.concatenate((pose, world.reshape(-1)))
    a = rng.normal(size=(9, 9))
    sigma = a @ a.T * 0.003 + np.eye(9) * 0.01
    means, jac = robot_frame_jacobian(state)
    np.testing.assert_allclose(means, seen_from_robot, atol=1e-12)
    cov = jac @ sigma @ jac.T
    targets = [0, 2]
    got = joint_kl_samples(means, cov, targets, RIG, 25, np.random.default_rng(11))
    want = _dense_reference(means, cov, targets, RIG, 25, np.random.default_rng(11), lift=(sigma, jac))
    np.testing.assert_allclose(got, want, rtol=1e-8, atol=1e-12)
    assert np.count_nonzero(want) > 50  # many draws see something: the comparison has teeth
