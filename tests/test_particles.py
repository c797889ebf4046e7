"""The particle belief and its full mutual information (the detection event included)."""

import math
import warnings

import numpy as np
import pytest

from gazefg import Control
from gazefg.config import RigConfig
from gazefg.errors import ConfigError
from gazefg.estimators import make_estimator
from gazefg.models import pose_step, to_robot_frame
from gazefg.reward.particles import particle_information_gains
from gazefg.rig import DetectionModel, Look, Rig
from gazefg.estimators.particles import kernel_update, needs_kernel_update
from gazefg.testing import reference_particle_gains
from gazefg.types import Observation

OFFSET_RIG = RigConfig(offsets_m=[[0.0, 0.15], [0.0, 0.0], [0.0, -0.15]], p_detect=0.9, p_detect_at_range=0.4,
                       p_detect_falloff_m=1.0).build()


def particles(means, covs, seed=1, **params):
    return make_estimator("particles", np.asarray(means, float), np.asarray(covs, float),
                          control_cov=np.diag([0.01, 0.01]), rng=np.random.default_rng(seed), **params)


@pytest.mark.parametrize("rig", [Rig.paper(), OFFSET_RIG], ids=["paper", "offset-falloff"])
def test_full_mi_equals_the_per_draw_loop(rig):
    """The vectorised MI against gazefg.testing's one-draw-at-a-time loop on the same random numbers
    (which weighs each outcome with the estimator's own update likelihood): equal to rounding
    (10⁻¹⁰ relative; the compiled kernel's own exponential is good to 10⁻¹¹)."""
    rng = np.random.default_rng(0)
    pts = rng.normal([1.5, 0.5], 0.8, (2, 60, 2))
    lw = rng.normal(0.0, 1.0, (2, 60))
    fast = particle_information_gains(pts, lw, rig, 7, np.random.default_rng(5))
    slow = reference_particle_gains(pts, lw, rig, 7, np.random.default_rng(5))
    np.testing.assert_allclose(fast, slow, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("p_seen", [0.5, 0.1, 0.9])
def test_a_perfect_detector_on_two_points_gives_the_binary_entropy(p_seen):
    """Two hypotheses, one in view of all three forward cameras and one behind the robot: a look
    tells them apart for certain, so I = H(p) = −p ln p − (1 − p) ln(1 − p) whatever is measured."""
    rig = Rig.paper()
    pts = np.array([[[1.5, 0.0], [-2.0, 0.0]]])
    lw = np.log([[p_seen, 1.0 - p_seen]])
    gain = particle_information_gains(pts, lw, rig, 16, np.random.default_rng(1), gazes=rig.gaze("a")[None], floor=1e-12)
    h = -p_seen * math.log(p_seen) - (1 - p_seen) * math.log(1 - p_seen)
    assert gain[0, 0] == pytest.approx(h, abs=1e-8)


def test_a_gaussian_cloud_in_view_gives_the_ekfs_mi():
    """A cloud well inside the three forward cones: every look is 3 stereo pairs, linear-Gaussian, so
    the MI is ½ ln(det Σ / det Σ_post). The EKF's reward and the particles' estimate it by Monte Carlo:
    both within 4 standard errors of their K = 2000 draws (the particles' 10 000 points add a bias
    of O(1/M), negligible here)."""
    rig = Rig.paper()
    cov = np.diag([0.02, 0.01])
    post = np.linalg.inv(np.linalg.inv(cov) + 3 * np.linalg.inv(rig.stereo_cov))
    exact = 0.5 * math.log(np.linalg.det(cov) / np.linalg.det(post))
    ekf = make_estimator("ekf", np.array([[1.5, 0.0]]), cov[None])
    from gazefg.reward import landmark_kl_samples

    draws = landmark_kl_samples(np.array([[1.5, 0.0]]), cov[None], rig, 2000, np.random.default_rng(3))[0, :, 0]
    se = draws.std() / math.sqrt(len(draws))  # the KL of a draw has the same spread for both estimators
    assert ekf.information_gains([0], rig, 2000, np.random.default_rng(3))[0, 0] == pytest.approx(draws.mean())
    assert abs(draws.mean() - exact) < 4 * se
    sets = particles([[1.5, 0.0]], [cov], particles=10000).sets
    gain = particle_information_gains(sets.points, sets.log_weights, rig, 2000, np.random.default_rng(4),
                                      gazes=rig.gaze("a")[None])
    assert abs(gain[0, 0] - exact) < 4 * se


def test_a_non_detection_moves_the_mass_out_of_the_looked_at_cone():
    rig = Rig.paper()
    belief = particles([[1.5, 0.0]], [np.eye(2) * 0.8], particles=4000)
    look = Look(rig, rig.gaze("a"))
    pts, w = belief.sets.points[0], belief.sets.weights[0]
    inside_before = float(w @ (1.0 - look.miss_probability(pts)))
    belief.update([], look)
    pts, w = belief.sets.points[0], belief.sets.weights[0]
    inside_after = float(w @ (look.miss_probability(pts) < 0.5))
    assert inside_before > 0.25
    assert inside_after < 0.01
    # the mass left on either side of the cones (and beyond their range): a belief split in two,
    # whose mean may well lie inside the cones looked at — which is why navigation must not trust it
    left = float(w @ ((pts[:, 1] > 0) & (look.miss_probability(pts) > 0.5)))
    assert 0.3 < left < 0.7


def test_a_stereo_update_gives_the_kalman_posterior():
    """Linear-Gaussian stereo (a cloud deep inside the cones): the particle posterior's moments are
    the Kalman filter's within Monte-Carlo error (M = 20 000; 5 standard errors of a weighted mean)."""
    rig = Rig.paper()
    mean, cov = np.array([1.5, 0.0]), np.diag([0.02, 0.01])
    belief = particles([mean], [cov], particles=20000, resample_below=1e-9)
    z, R = np.array([1.6, 0.05]), rig.stereo_cov
    belief.update([Observation(0, "stereo", z, R, (0, 1))], Look(rig, rig.gaze("b")))  # only 0, 1 look forward
    gain = cov @ np.linalg.inv(cov + R)
    kf_mean, kf_cov = mean + gain @ (z - mean), (np.eye(2) - gain) @ cov
    got_mean, got_cov = belief.landmarks()
    n_eff = belief.sets.effective_size()[0]
    se = np.sqrt(np.diag(kf_cov) / n_eff)
    assert np.all(np.abs(got_mean[0] - kf_mean) < 5 * se)
    np.testing.assert_allclose(got_cov[0], kf_cov, atol=5 * np.sqrt(2.0 / n_eff) * kf_cov.max())


def test_the_prediction_is_the_exact_motion_of_every_particle():
    """Each particle moves with its own executed control: the robot's new pose (pose_step from the
    origin) and the particle seen from it (to_robot_frame) — the world's view, not the transition."""
    belief = particles([[2.0, 0.5], [1.0, -1.0]], [np.eye(2) * 0.1] * 2, particles=50)
    before = belief.sets.points.copy()
    twin = np.random.Generator(type(belief._rng.bit_generator)())
    twin.bit_generator.state = belief._rng.bit_generator.state
    belief.predict(Control(0.1, 0.3), 1.0)
    noise = twin.standard_normal(before.shape) @ np.linalg.cholesky(np.diag([0.01, 0.01])).T
    for j in range(2):
        for m in range(50):
            pose = pose_step(np.zeros(3), 0.1 + noise[j, m, 0], 0.3 + noise[j, m, 1], 1.0)
            np.testing.assert_allclose(belief.sets.points[j, m], to_robot_frame(before[j, m], pose), atol=1e-12)


def test_standing_still_moves_nothing():
    belief = particles([[2.0, 0.5]], [np.eye(2) * 0.1])
    before = belief.sets.points.copy()
    belief.predict(Control(0.0, 0.0), 1.0)
    np.testing.assert_array_equal(belief.sets.points, before)


def test_the_same_generator_gives_the_same_belief():
    def run(seed):
        rig = Rig.paper()
        b = particles([[2.0, 0.5], [3.0, 1.5]], [np.eye(2) * 0.3] * 2, seed=seed)
        for t in range(5):
            b.predict(Control(0.1, 0.1), 1.0)
            b.update([Observation(0, "stereo", np.array([1.9, 0.4]), rig.stereo_cov, (0, 1))] if t % 2 else [],
                     Look(rig, rig.gazes[t % 6]))
        return b.landmarks()

    a, b = run(4), run(4)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(run(5)[0], a[0])


@pytest.mark.filterwarnings("error")
def test_degenerate_weights_give_no_nan_and_no_warning():
    """A set collapsed onto one point, a non-detection the belief was sure could not happen, and an
    observation 50 σ from every particle: finite, positive-definite moments and no numpy warning."""
    rig = Rig.paper()
    b = particles([[1.5, 0.0]], [np.eye(2) * 1e-10], particles=64)
    for _ in range(3):
        b.update([], Look(rig, rig.gaze("a")))  # certain to be seen, not seen
    m, c = b.landmarks()
    assert np.all(np.isfinite(m)) and np.all(np.linalg.eigvalsh(c) > 0)
    b.update([Observation(0, "stereo", np.array([-3.0, 4.0]), rig.stereo_cov, (0, 1))], Look(rig, rig.gaze("b")))
    m, c = b.landmarks()
    assert np.all(np.isfinite(m)) and np.all(np.linalg.eigvalsh(c) > 0)
    gains = b.information_gains([0], rig, 8, np.random.default_rng(0))
    assert np.all(np.isfinite(gains)) and np.all(gains >= -1e-12)


def test_an_observation_far_from_every_particle_is_believed():
    """Recovery: the belief was wrong by 50 σ; after the stereo point it sits near the point."""
    rig = Rig.paper()
    b = particles([[1.5, 0.0]], [np.eye(2) * 0.01], particles=256)
    z = np.array([2.0, 1.2])
    b.update([Observation(0, "stereo", z, rig.stereo_cov, (0, 1))], Look(rig, rig.gaze("d")))
    assert np.hypot(*(b.landmarks()[0][0] - z)) < 0.2


@pytest.mark.parametrize("params, key", [({"particles": 0}, "particles"), ({"particles": 2.5}, "particles"),
                                         ({"resample_below": 0.0}, "resample_below"), ({"reward": "nope"}, "reward"),
                                         ({"recovery_sigma": -1.0}, "recovery_sigma"), ({"kernel_below": -0.1}, "kernel_below")])
def test_bad_parameters_name_their_key(params, key):
    with pytest.raises(ConfigError, match=key):
        particles([[1.0, 0.0]], [np.eye(2)], **params)


def test_a_bad_value_in_a_config_file_names_file_and_key(tmp_path):
    from gazefg.config import load_config

    text = (tmp_path / "s.toml")
    text.write_text('[study]\nscenarios = ["%s"]\nestimators = ["particles"]\n[estimators.particles]\nparticles = 0\n'
                    % str(__import__("pathlib").Path(__file__).parents[1] / "studies/scenarios/prior-off.toml"))
    with pytest.raises(ConfigError, match=r"s\.toml.*estimators\.particles\.particles"):
        load_config(text)


# --- the joint (pose-particle) belief -----------------------------------------------------------
def joint(means, covs, seed=1, **params):
    return make_estimator("particles-joint", np.asarray(means, float), np.asarray(covs, float),
                          control_cov=np.diag([0.01, 0.01]), rng=np.random.default_rng(seed), **params)


def test_the_joint_belief_predicts_like_monte_carlo_robots():
    """Ten blind steps: the robot-frame moments of the joint belief are those of 20 000 simulated
    robots (pose_step with N(û, Q) controls, to_robot_frame) about the same landmark draws, within
    Monte-Carlo error (4 standard errors of the means, 10 % of the covariances)."""
    mean, cov = np.array([[2.0, 1.0]]), np.array([np.eye(2) * 0.04])
    belief = joint(mean, cov, poses=4000, particles=16)
    rng = np.random.default_rng(9)
    n = 20000
    pose = np.zeros((n, 3))
    truth = mean[0] + rng.standard_normal((n, 2)) @ np.linalg.cholesky(cov[0]).T
    u = Control(0.1, 0.2)
    for _ in range(10):
        belief.predict(u, 1.0)
        noise = rng.standard_normal((n, 2)) * 0.1
        pose = np.array([pose_step(p, u.v + e[0], u.omega + e[1], 1.0) for p, e in zip(pose, noise)])
    seen = np.array([to_robot_frame(t, p) for t, p in zip(truth, pose)])
    m, c = belief.landmarks()
    want_cov = np.cov(seen.T)
    assert np.all(np.abs(m[0] - seen.mean(axis=0)) < 4 * np.sqrt(np.diag(want_cov) / 4000))
    np.testing.assert_allclose(c[0], want_cov, atol=0.1 * np.abs(want_cov).max())


def test_seeing_one_landmark_bounds_the_heading_error_of_another():
    """After blind driving, a stereo look at landmark 1 shrinks landmark 2's robot-frame spread too
    (through the pose particles), where the per-landmark particle belief leaves it as it was."""
    means, covs = [[1.5, 0.0], [3.0, 2.0]], [np.eye(2) * 0.01, np.eye(2) * 0.01]
    rig = Rig.paper()
    results = {}
    for name, make in (("joint", lambda: joint(means, covs, poses=256, particles=64)),
                       ("independent", lambda: particles(means, covs, particles=4096))):
        b = make()
        for _ in range(8):
            b.predict(Control(0.05, 0.0), 1.0)
        before = np.trace(b.landmarks()[1][1])
        truth = np.array([1.5 - 0.4, 0.0])
        for _ in range(3):
            b.update([Observation(0, "stereo", truth, rig.stereo_cov / 3, (0, 1))], None)
        results[name] = np.trace(b.landmarks()[1][1]) / before
    assert results["joint"] < 0.6
    assert results["independent"] == pytest.approx(1.0, abs=0.02)


def test_a_non_detection_moves_the_joint_marginal_out_of_the_cone():
    rig = Rig.paper()
    belief = joint([[1.5, 0.0]], [np.eye(2) * 0.8], poses=16, particles=256)
    look = Look(rig, rig.gaze("a"))
    pts, w = belief.weighted_points([0])
    before = float(w[0] @ (look.miss_probability(pts[0]) < 0.5))
    belief.update([], look)
    pts, w = belief.weighted_points([0])
    after = float(w[0] @ (look.miss_probability(pts[0]) < 0.5))
    assert before > 0.25 and after < 0.02


@pytest.mark.parametrize("params, key", [({"poses": 0}, "poses"), ({"particles": 0}, "particles"),
                                         ({"reward_points": 0}, "reward_points"), ({"resample_below": 2.0}, "resample_below"),
                                         ({"kernel_below": 1.5}, "kernel_below"), ({"pose_kernel": -0.5}, "pose_kernel"),
                                         ({"pose_kernel": 11.0}, "pose_kernel")])
def test_joint_bad_parameters_name_their_key(params, key):
    with pytest.raises(ConfigError, match=key):
        joint([[1.0, 0.0]], [np.eye(2)], **params)


def _weighted_pose_moments(poses, w):
    heading = math.atan2(w @ np.sin(poses[:, 2]), w @ np.cos(poses[:, 2]))
    d = poses - np.array([w @ poses[:, 0], w @ poses[:, 1], heading])
    d[:, 2] = (d[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return d, np.einsum("p,pd,pe->de", w, d, d)


@pytest.mark.parametrize("heading", [0.3, math.pi - 0.01], ids=["ahead", "across ±π"])
def test_the_pose_kernel_regularises_the_resampled_poses(heading):
    """Regularised pose resampling: the resampled poses keep the weighted mean and take the weighted
    covariance Σ plus the kernel's k·h²·Σ (h² Silverman's for three dimensions), within Monte-Carlo
    error (2 000 poses, k = 4: 4 standard errors of the mean, each covariance entry within
    0.1·σ_i·σ_j); headings that straddle ±π are a small spread, not a 2π one. Without the kernel the
    poses are copies of the old ones."""
    from gazefg.estimators.particles import silverman_h2

    P, k = 2000, 4.0
    rng = np.random.default_rng(3)
    poses = np.column_stack((rng.normal(1.0, 0.2, P), rng.normal(-0.5, 0.1, P), rng.normal(heading, 0.05, P)))
    log_w = rng.normal(0.0, 1.0, P)
    w = np.exp(log_w - log_w.max())
    w /= w.sum()
    _, want = _weighted_pose_moments(poses, w)
    want = (1.0 + k * silverman_h2(P, dim=3)) * want
    for kernel in (k, 0.0):
        belief = joint([[1.0, 0.0]], [np.eye(2) * 0.1], poses=P, particles=4, pose_kernel=kernel)
        belief._poses, belief._log_pose_w = poses.copy(), np.log(w)
        belief._resample_poses()
        after = belief._poses
        if kernel == 0.0:
            assert set(map(tuple, after)) <= set(map(tuple, poses))
            continue
        uniform = np.full(P, 1.0 / P)
        d, got = _weighted_pose_moments(after, uniform)
        mean_shift = np.mean(d, axis=0)
        assert np.all(np.abs(mean_shift) < 4 * np.sqrt(np.diag(want) / P))
        scale = np.sqrt(np.outer(np.diag(want), np.diag(want)))  # each entry against σ_i σ_j
        np.testing.assert_allclose(got / scale, want / scale, atol=0.1)
        assert len(np.unique(after[:, 0])) == P and np.all(np.isfinite(after))


def test_the_pose_kernel_changes_nothing_until_the_poses_are_resampled():
    """pose_kernel acts only in the pose resampling: a belief that never resamples its poses (one
    weak look) is the same with and without it, to the bit."""
    a, b = (joint([[1.5, 0.0]], [np.eye(2) * 0.04], poses=64, particles=32, pose_kernel=k) for k in (0.0, 1.0))
    for belief in (a, b):
        belief.predict(Control(0.1, 0.05), 1.0)
        belief.update([Observation(0, "stereo", np.array([1.4, 0.0]), np.eye(2) * 4.0, (0, 1))], None)
    assert np.array_equal(a._poses, b._poses) and np.array_equal(a.landmarks()[0], b.landmarks()[0])


def test_the_joint_marginal_is_the_mixtures_covariance():
    """marginal() of the joint belief against the covariance of its mixture written out over every
    pose and every pair of points (given a pose, the landmarks' points are independent)."""
    b = joint([[2.0, 0.5], [3.0, 1.5]], [np.eye(2) * 0.2] * 2, poses=6, particles=5)
    for _ in range(5):
        b.predict(Control(0.1, 0.2), 1.0)
    b.update([Observation(0, "stereo", np.array([1.8, 0.3]), np.diag([0.01, 0.02]), (0, 1))], Look(Rig.paper(), Rig.paper().gaze("a")))
    pts = b._robot_frame(slice(None))  # (P, N, M, 2)
    w_pose = np.exp(b._log_pose_w) / np.exp(b._log_pose_w).sum()
    w_in = np.exp(b._log_w)
    mu = [sum(w_pose[p] * w_in[p, j] @ pts[p, j] for p in range(6)) for j in range(2)]
    cross = np.zeros((2, 2))
    for p in range(6):
        for i in range(5):
            for k in range(5):
                cross += w_pose[p] * w_in[p, 0, i] * w_in[p, 1, k] * np.outer(pts[p, 0, i] - mu[0], pts[p, 1, k] - mu[1])
    means, cov = b.marginal([0, 1])
    np.testing.assert_allclose(means, mu, atol=1e-12)
    np.testing.assert_allclose(cov[0:2, 2:4], cross, atol=1e-12)
    assert np.abs(cross).max() > 1e-4  # the shared pose makes them covary


# --- the kernel update: measurements more precise than the sets' spacing --------------------------

def _gaussian_set(mean, cov, M, seed):
    rng = np.random.default_rng(seed)
    pts = rng.multivariate_normal(mean, cov, size=M)[None]
    return pts, np.full((1, M), -math.log(M))


def _weighted_moments(points, log_w):
    w = np.exp(log_w - log_w.max())
    w /= w.sum()
    mean = w @ points
    d = points - mean
    return mean, (w[:, None] * d).T @ d, 1.0 / (w @ w)


def test_the_kernel_update_of_a_precise_stereo_point_gives_the_kalman_posterior():
    """A stereo point 20× more precise than a Gaussian set (M = 256): plain reweighting leaves a handful
    of particles; the kernel update's weighted points have the Kalman posterior's mean (within 0.3 of
    its sd) and covariance (within 30 %), averaged over 20 seeds, and keep at least M/8 effective."""
    mean, cov = np.array([1.5, 0.2]), np.diag([0.04, 0.04])
    R, z = np.diag([1e-4, 1e-4]), np.array([1.6, 0.15])
    K = cov @ np.linalg.inv(cov + R)
    post_mean, post_cov = mean + K @ (z - mean), cov - K @ cov
    obs = [Observation(0, "stereo", z, R, (0, 1))]
    means, covs, ess, plain_ess = [], [], [], []
    for seed in range(20):
        pts, lw = _gaussian_set(mean, cov, 256, seed)
        plain = lw + np.array([-0.5 * np.einsum("md,de,me->m", z - pts[0], np.linalg.inv(R), z - pts[0])])
        assert needs_kernel_update(lw, plain, 0.1)
        plain_ess.append(_weighted_moments(pts[0], plain[0])[2])
        moved, ll = kernel_update(pts, lw, obs, np.random.default_rng(100 + seed))
        m, c, e = _weighted_moments(moved[0], lw[0] + ll[0])
        means.append(m), covs.append(c), ess.append(e)
    assert np.median(plain_ess) < 10
    assert min(ess) > 256 / 8
    sd = np.sqrt(np.diag(post_cov))
    assert np.all(np.abs(np.mean(means, axis=0) - post_mean) < 0.3 * sd)
    np.testing.assert_allclose(np.mean(covs, axis=0), post_cov, atol=0.3 * post_cov.max())


def test_the_kernel_update_of_a_precise_bearing_keeps_the_range_spread():
    """A 0.1° bearing through a set 5° wide and 0.07 m deep (M = 128, the joint belief's default): the
    posterior's range mean and sd match importance sampling from the Gaussian the set was drawn from
    (10⁶ draws) within 0.02 m and 30 %, and the bearings tighten to the measurement's; plain reweighting
    of the 128 points leaves fewer than 5 effective particles."""
    mean, cov = np.array([1.5, 0.0]), np.diag([0.07**2, 0.13**2])
    sigma = math.radians(0.1)
    obs = [Observation(0, "bearing", np.array([0.02]), np.array([[sigma**2]]), (1,), origin=np.zeros(2))]
    truth = np.random.default_rng(7).multivariate_normal(mean, cov, size=1_000_000)
    w = np.exp(-0.5 * (0.02 - np.arctan2(truth[:, 1], truth[:, 0])) ** 2 / sigma**2)
    w /= w.sum()
    r_true = np.hypot(*truth.T)
    r_mean = w @ r_true
    r_sd = math.sqrt(w @ (r_true - r_mean) ** 2)
    kernel_sd, plain_ess, kernel_mean = [], [], []
    for seed in range(20):
        pts, lw = _gaussian_set(mean, cov, 128, seed)
        ranges = np.hypot(*pts[0].T)
        plain = -0.5 * (0.02 - np.arctan2(pts[0, :, 1], pts[0, :, 0])) ** 2 / sigma**2
        pw = np.exp(plain - plain.max())
        pw /= pw.sum()
        plain_ess.append(1.0 / (pw @ pw))
        moved, ll = kernel_update(pts, lw, obs, np.random.default_rng(100 + seed))
        kw = np.exp(ll[0] - ll[0].max())
        kw /= kw.sum()
        r = np.hypot(*moved[0].T)
        kernel_mean.append(kw @ r)
        kernel_sd.append(math.sqrt(kw @ (r - kw @ r) ** 2))
        bearings = np.arctan2(moved[0, :, 1], moved[0, :, 0])
        assert math.sqrt(kw @ (bearings - 0.02) ** 2) < 3 * sigma
    assert abs(np.mean(kernel_mean) - r_mean) < 0.02
    assert abs(np.median(kernel_sd) / r_sd - 1) < 0.3
    assert np.median(plain_ess) < 5  # effective particles left by plain reweighting


def test_a_weak_measurement_takes_the_plain_update():
    """The paper's stereo noise against a set of its own size leaves most particles effective: the
    update is the plain reweighting — the same belief as with the kernel update switched off — while a
    stereo point ten times more precise changes it."""
    rig = Rig.paper()
    weak = Observation(0, "stereo", np.array([1.55, 0.18]), rig.stereo_cov, (0, 1))
    sharp = Observation(0, "stereo", np.array([1.55, 0.18]), rig.stereo_cov * 1e-2, (0, 1))
    for obs, same in ((weak, True), (sharp, False)):
        a, b = (particles([[1.5, 0.2]], [np.diag([0.04, 0.04])], particles=512, kernel_below=k) for k in (0.1, 0.0))
        for belief in (a, b):
            belief.update([obs], Look(rig, rig.gaze("b")))
        assert np.array_equal(a.sets.points, b.sets.points) == same


def test_the_joint_belief_keeps_a_precise_bearings_range_spread():
    """particles-joint under a 0.1° bearing through a landmark 5° wide: with the kernel update the range
    spread survives (sd within 30 % of the prior's, which a bearing hardly informs); without it, the
    sets collapse (the sd falls below half of it)."""
    rig = Rig.paper()
    obs = Observation(0, "bearing", np.array([0.0]), np.array([[math.radians(0.1) ** 2]]), (1,), origin=np.zeros(2))
    sds = {}
    for k in (0.1, 0.0):
        b = joint([[1.5, 0.0]], [np.diag([0.07**2, 0.13**2])], poses=8, particles=64, kernel_below=k)
        b.update([obs], None)
        pts, w = b._mixture(0)
        r = np.hypot(*pts.T)
        sds[k] = math.sqrt(w @ (r - w @ r) ** 2)
    assert abs(sds[0.1] / 0.07 - 1) < 0.3
    assert sds[0.0] < 0.5 * 0.07
