"""The MI reward: Gaussian helpers, the vectorised hypothetical update against filterpy, the closed
form of the linear-Gaussian case, and the total reward."""

import warnings

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from gazefg import Rig
from gazefg.errors import EstimatorError
from gazefg.reward import RewardWeights, landmark_information_gains, landmark_kl_samples, total_reward
from gazefg import _fastpath as fast
from gazefg.reward import gaussian
from gazefg.rig import Camera
from gazefg.testing import reference_kl_samples

SPD = np.array([[[0.5, 0.1], [0.1, 0.3]], [[0.04, -0.01], [-0.01, 0.09]], [[2.0, 0.0], [0.0, 0.2]]])


def test_two_by_two_closed_forms_match_numpy():
    np.testing.assert_allclose(gaussian.inv(SPD), np.linalg.inv(SPD))
    np.testing.assert_allclose(gaussian.logdet(SPD), np.linalg.slogdet(SPD)[1])
    for cov in SPD:
        np.testing.assert_allclose(fast.cholesky(cov.tolist()), np.linalg.cholesky(cov), rtol=1e-15)
    big = np.eye(3) * 2.0
    np.testing.assert_allclose(gaussian.inv(big), np.eye(3) / 2)
    assert np.isnan(gaussian.logdet(np.array([[1.0, 2.0], [2.0, 1.0]])))


def test_cholesky_of_a_degenerate_or_invalid_covariance():
    """A singular covariance gets the (exact) factor of its degenerate Gaussian, also when rounding
    puts it a hair below singular in any orientation; one that is not a covariance (not symmetric
    included) gets NaN — which the reward reports — rather than a ValueError from math.sqrt."""
    rng = np.random.default_rng(8)
    turns = [np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]]) for t in rng.uniform(-np.pi, np.pi, 2000)]
    singular = ([np.outer(v, v) for v in rng.normal(size=(2000, 2))]
                + [R @ np.diag([s, 0.0]) @ R.T for R, s in zip(turns, rng.uniform(1e-3, 10.0, 2000))]  # as a prediction turns it
                + [np.diag([0.0, 0.3]), np.diag([0.3, 0.0]), np.zeros((2, 2))])
    for cov in singular:
        factor = np.array(fast.cholesky(cov.tolist()))
        assert np.isfinite(factor).all() and factor[0, 1] == 0.0
        np.testing.assert_allclose(factor @ factor.T, cov, rtol=1e-12, atol=1e-14 * np.trace(cov))
    for bad in ([[1.0, 2.0], [2.0, 1.0]], [[0.0, 0.5], [0.5, 1.0]], [[-1.0, 0.0], [0.0, 1.0]], [[1.0, 0.0], [0.0, -1e-3]],
                [[np.nan, 0.0], [0.0, 1.0]], [[1.0, 0.0], [0.0, np.nan]], [[1.0, 5.0], [0.0, 1.0]],
                [[1.0, 0.2 + 1e-6], [0.2, 1.0]]):  # the last two not symmetric
        assert np.isnan(fast.cholesky(bad)).any(), bad
    assert np.isinf(fast.cholesky([[np.inf, 0.0], [0.0, 1.0]])).any()


def _general_update_kl(prior: np.ndarray, info: np.ndarray, info_vector: np.ndarray) -> np.ndarray:
    """KL(posterior ‖ prior) of the information-form update (Λ, η), written out with inverses."""
    post = np.linalg.inv(np.linalg.inv(prior) + info)
    const, p_inv = gaussian.kl_shift_terms(post, prior)
    return gaussian.kl_of_shift(const, p_inv, (post @ info_vector[..., None])[..., 0])


def test_closed_form_bearing_kl_matches_the_general_update():
    """c + q·ι² against the update with Λ = HᵀH/σ², η = ι·Hᵀ/σ², for several Jacobians and ι."""
    H = np.array([[[-0.1, 0.5], [0.3, 0.2]], [[2.0, -1.0], [0.0, 0.4]], [[0.05, 0.0], [-0.7, -0.7]]])  # (L, U, 2)
    var = 0.05
    for cov, jacobians in zip(SPD, H):
        for h in jacobians:
            c, q = fast.bearing_update_kl(cov.tolist(), h.tolist(), var)
            assert c > 0 and q > 0
            for iota in (0.0, 0.3, -1.2):
                want = _general_update_kl(cov, np.outer(h, h) / var, iota * h / var)
                assert c + q * iota**2 == pytest.approx(want, rel=1e-10, abs=1e-14)


@pytest.mark.parametrize("W", [np.diag([0.01, 0.02]), np.array([[0.02, 0.006], [0.006, 0.01]])])
def test_closed_form_stereo_kl_matches_the_general_update(W):
    """c + ξᵀEξ against the update with Λ = n·W⁻¹, η = W⁻¹ξ, for one and three looks."""
    for cov in SPD:
        for n in (1.0, 3.0):
            c, E = fast.stereo_update_kl(cov.tolist(), W.tolist(), n)
            assert c > 0
            np.testing.assert_allclose(E, np.transpose(E), rtol=1e-12)
            for xi in (np.zeros(2), np.array([0.05, -0.1]), np.array([-0.4, 0.3])):
                want = _general_update_kl(cov, n * np.linalg.inv(W), np.linalg.solve(W, xi))
                assert c + xi @ np.array(E) @ xi == pytest.approx(want, rel=1e-10, abs=1e-14)


def test_closed_form_kl_terms_of_a_non_covariance_are_nan():
    """Not a ValueError from math.log or a ZeroDivisionError: NaN, which the reward reports as an
    EstimatorError naming the landmark."""
    not_psd = [[1.0, 2.0], [2.0, 1.0]]
    assert np.isnan(fast.bearing_update_kl(not_psd, [1.0, -1.0], 0.05)).all()
    assert np.isnan(fast.bearing_update_kl([[np.nan, 0.0], [0.0, 1.0]], [1.0, 0.0], 0.05)).all()
    c, E = fast.stereo_update_kl(not_psd, [[0.01, 0.0], [0.0, 0.01]], 3.0)
    assert np.isnan(c) and np.isnan(E).all()
    c, E = fast.stereo_update_kl([[-0.01, 0.0], [0.0, -0.01]], [[0.01, 0.0], [0.0, 0.01]], 1.0)  # det D = 0
    assert np.isnan(c) and np.isnan(E).all()


def test_kl_divergence_against_monte_carlo():
    mq, cq, mp, cp = np.array([0.2, -0.1]), SPD[1], np.array([0.0, 0.3]), SPD[0]
    x = np.random.default_rng(2).multivariate_normal(mq, cq, size=400_000)
    log_ratio = multivariate_normal(mq, cq).logpdf(x) - multivariate_normal(mp, cp).logpdf(x)
    se = log_ratio.std() / np.sqrt(len(x))
    const, p_inv = gaussian.kl_shift_terms(cq, cp)
    assert gaussian.kl_of_shift(const, p_inv, mq - mp) == pytest.approx(log_ratio.mean(), abs=5 * se)
    same, p_inv = gaussian.kl_shift_terms(cp, cp)
    assert gaussian.kl_of_shift(same, p_inv, np.zeros(2)) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize(
    "offsets,W,ranges",
    [
        (None, None, None),  # one position at the origin, one range: the cone lookup by direction
        ([(0.05, 0.15), (0.05, 0.0), (0.05, -0.15)], [[0.01, 0.004], [0.004, 0.02]], None),
        ([(0.1, 0.05)] * 3, None, None),  # one camera position, not the origin
        (None, None, (2.5, 2.0, 3.0)),  # centred, ranges differ: the cone test per camera
    ],
    ids=["paper-rig", "offset-cameras-correlated-noise", "shared-offset", "centred-mixed-ranges"],
)
def test_vectorised_hypothetical_updates_equal_filterpy_updates(offsets, W, ranges):
    """Every draw's KL, all modes: the batch (information form) equals a filterpy EKF per draw."""
    rig = Rig.paper()
    if offsets or ranges:
        offsets = offsets or [c.offset_m for c in rig.cameras]
        ranges = ranges or [c.range_m for c in rig.cameras]
        cams = tuple(Camera(c.name, c.fov_rad, r, o) for c, o, r in zip(rig.cameras, offsets, ranges))
        rig = Rig(cams, rig.modes, np.array(W) if W else rig.stereo_cov, rig.bearing_var)
    means = np.array([[2.0, 0.2], [1.0, 1.5], [-0.2, 0.9]])  # the last one behind-left: bearings wrap
    covs = SPD
    fast = landmark_kl_samples(means, covs, rig, 40, np.random.default_rng(11))
    slow = reference_kl_samples(means, covs, rig, 40, np.random.default_rng(11))
    assert (fast > 0).mean() > 0.3  # the comparison covers stereo and bearing draws, not just zeros
    np.testing.assert_allclose(fast, slow, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("rig_name", ["paper", "cone-across-pi"])
def test_what_each_draw_would_yield_follows_the_rigs_cone_test(rig_name):
    """The reward finds a centred rig's observations by direction (one search over the cone edges);
    the information of every draw's observation set must be what the rig's own cone test implies:
    none, one bearing (Λ = hhᵀ/σβ² at the mean), or n(n−1)/2 stereo pairs (Λ = pairs·W⁻¹)."""
    from gazefg.models import bearing_jacobian
    from gazefg.reward.mi import hypothetical_observations

    rig = Rig.paper()
    if rig_name == "cone-across-pi":  # a camera looking back across ±π, one seeing all around
        cams = (Camera("back", np.deg2rad(100), 2.0), Camera("round", 2 * np.pi, 2.0), Camera("side", 0.6, 2.0))
        rig = Rig(cams, {"x": (np.pi, 0.0, 1.2), "y": (-2.9, 0.0, -1.6), "z": (2.8, 0.0, 2.5)})
    means = np.array([[1.0, 0.4], [-0.8, -0.3]])
    draws = np.random.default_rng(3).uniform(-3.0, 3.0, (2, 4000, len(rig.mode_names), 2))
    hyp = hypothetical_observations(rig, means, draws, np.random.default_rng(4))
    seen = rig.visible_per_mode(draws).sum(axis=-1)  # (L, K, M): how many cameras contain each draw
    got = hyp.info_matrix[np.arange(2)[:, None, None], hyp.column]  # (L, K, M, 2, 2)
    h = bearing_jacobian(means)[:, 0]  # (L, 2)
    bearing_info = h[:, :, None] * h[:, None, :] / rig.bearing_var
    want = np.where((seen == 1)[..., None, None], bearing_info[:, None, None], 0.0)
    pairs = (seen * (seen - 1) // 2)[..., None, None]
    want = want + np.where(seen[..., None, None] >= 2, pairs * np.linalg.inv(rig.stereo_cov), 0.0)
    assert set(np.unique(seen)) >= {0, 1, 2, 3}  # every kind of observation set is covered
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_n_stereo_looks_equal_one_look_at_their_average_with_noise_over_n():
    """The identity the reward relies on, checked with filterpy: three sequential updates with z_i and
    W equal one update with mean(z_i) and W/3."""
    from filterpy.kalman import ExtendedKalmanFilter

    W = np.diag([0.01, 0.02])
    z = np.array([[2.05, 0.1], [1.9, 0.32], [2.2, 0.18]])
    seq = ExtendedKalmanFilter(2, 2)
    seq.x, seq.P = np.array([2.0, 0.2]), SPD[0].copy()
    for zi in z:
        seq.update(zi, lambda s: np.eye(2), lambda s: s, R=W)
    one = ExtendedKalmanFilter(2, 2)
    one.x, one.P = np.array([2.0, 0.2]), SPD[0].copy()
    one.update(z.mean(axis=0), lambda s: np.eye(2), lambda s: s, R=W / 3)
    np.testing.assert_allclose(one.x, seq.x, atol=1e-12)
    np.testing.assert_allclose(one.P, seq.P, atol=1e-12)


def stereo_only_rig(n_cameras: int) -> Rig:
    cams = tuple(Camera(f"c{i}", 2 * np.pi, 1000.0) for i in range(n_cameras))  # sees everything, always
    return Rig(cams, {"all": (0.0,) * n_cameras})


@pytest.mark.parametrize("n_cameras", [2, 3])
def test_certain_stereo_gain_converges_to_the_closed_form(n_cameras):
    """Linear-Gaussian anchor: E[KL] = ½·ln(det Σ⁺ / det Σ_post) exactly; tolerance 4 standard errors."""
    rig = stereo_only_rig(n_cameras)
    mean, cov = np.array([[1.0, 0.5]]), SPD[:1]
    kl = landmark_kl_samples(mean, cov, rig, 200_000, np.random.default_rng(5))[0, :, 0]
    pairs = n_cameras * (n_cameras - 1) // 2
    post = np.linalg.inv(np.linalg.inv(cov[0]) + pairs * np.linalg.inv(rig.stereo_cov))
    closed = 0.5 * np.log(np.linalg.det(cov[0]) / np.linalg.det(post))
    se = kl.std(ddof=1) / np.sqrt(len(kl))
    assert abs(kl.mean() - closed) < 4 * se
    assert se < 0.01 * closed  # the check is tight, not vacuous


def test_landmark_out_of_every_cone_has_zero_gain(rig, rng):
    behind = landmark_information_gains(np.array([[-3.0, 0.0]]), np.eye(2)[None] * 0.01, rig, 200, rng)
    far = landmark_information_gains(np.array([[8.0, 0.0]]), np.eye(2)[None] * 0.01, rig, 200, rng)
    np.testing.assert_array_equal(behind, 0.0)
    np.testing.assert_array_equal(far, 0.0)


@pytest.mark.parametrize("rig_name", ["paper", "offset-cameras"])
@pytest.mark.parametrize(
    "mean,cov",
    [([np.nan, 0.0], np.eye(2)), ([np.inf, 1.0], np.eye(2)), ([1.0, 0.0], np.full((2, 2), np.nan)),
     ([1.0, 0.0], [[1.0, 2.0], [2.0, 1.0]])],
    ids=["nan-mean", "inf-mean", "nan-cov", "not-positive-definite"],
)
def test_a_belief_that_is_not_a_gaussian_is_a_clear_error(rig_name, mean, cov):
    """Not a traceback from inside numpy (a NaN direction would index past the cone table), nor
    silent NaN gains for the policy to take the argmax of: one EstimatorError naming the landmark.
    NaN and a covariance that is not one raise no numpy RuntimeWarning first (an infinite mean
    still does: ∞ − ∞ in the innovations)."""
    rig = Rig.paper()
    if rig_name == "offset-cameras":
        rig = Rig(tuple(Camera(c.name, c.fov_rad, c.range_m, (0.1, 0.0)) for c in rig.cameras), rig.modes)
    means = np.array([[2.0, 0.0], mean])
    covs = np.array([np.eye(2) * 0.1, cov])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore" if np.isinf(mean).any() else "error")
        with pytest.raises(EstimatorError, match=r"landmark 2 is not finite"):
            landmark_information_gains(means, covs, rig, 10, np.random.default_rng(0))


@pytest.mark.parametrize("cov", [np.diag([0.0, 0.3]), np.diag([0.3, 0.0]), np.outer([0.3, -0.4], [0.3, -0.4]),
                                 np.zeros((2, 2))], ids=["no-x-spread", "no-y-spread", "a-line", "a-point"])
def test_a_degenerate_gaussian_is_scored_not_rejected(rig, cov):
    """A singular covariance is a Gaussian on a line or a point: finite, non-negative gains, no
    warnings; the point's are zero, nothing to learn."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gains = landmark_information_gains(np.array([[1.5, 0.1]]), cov[None], rig, 200, np.random.default_rng(3))
    assert np.isfinite(gains).all() and (gains >= -1e-12).all()
    assert (gains == 0).all() if not cov.any() else (gains > 0).any()


def test_bearing_gain_is_smaller_than_stereo_gain():
    mono = Rig((Camera("c", 2 * np.pi, 1000.0),), {"only": (0.0,)})
    stereo = stereo_only_rig(2)
    mean, cov = np.array([[1.5, 0.3]]), SPD[:1]
    g_mono = landmark_information_gains(mean, cov, mono, 20_000, np.random.default_rng(1))[0, 0]
    g_stereo = landmark_information_gains(mean, cov, stereo, 20_000, np.random.default_rng(1))[0, 0]
    assert 0 < g_mono < g_stereo


def test_single_mode_gain_is_the_column_of_all_modes(rig):
    from gazefg import make_estimator

    belief = make_estimator("ekf", np.array([[2.0, 0.2], [3.3, 1.6]]), SPD[:2])
    all_modes = belief.information_gains([1], rig, 30, np.random.default_rng(4))
    one = belief.information_gain(1, "d", rig, 30, np.random.default_rng(4))
    assert one == all_modes[0, rig.mode_index("d")]


def test_total_reward_in_one_place():
    w = RewardWeights(gamma=0.7, xi=0.3, zeta=0.01)
    r = total_reward(np.array([1.0, 2.0]), np.array([0.5, 0.0]), np.array([False, True]), w)
    np.testing.assert_allclose(r, [0.7 + 0.15, 1.4 - 0.01])


def test_the_reward_names_the_beliefs_landmark_and_checks_its_arguments(rig):
    """The EKF scores landmarks 3 and 4 (indices 2, 3): a NaN in the fourth is reported as landmark 4."""
    from gazefg import make_estimator

    means = np.array([[2.0, 0.0], [3.0, 1.0], [3.0, 3.0], [1.5, 4.5]])
    belief = make_estimator("ekf", means, np.eye(2)[None].repeat(4, axis=0) * 0.3)
    belief._states[3] = (np.nan, 4.5, *belief._states[3][2:])  # a belief gone bad (no public way there)
    with np.errstate(invalid="ignore"), pytest.raises(EstimatorError, match=r"landmark 4 is not finite"):
        belief.information_gains([2, 3], rig, 10, np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"means \(L, 2\) and covariances \(L, 2, 2\)"):
        landmark_information_gains(means[0], np.eye(2), rig, 10, np.random.default_rng(0))
