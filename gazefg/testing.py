"""Conformance checks for estimators and worlds, and the straightforward reference of the MI reward.

``check_estimator`` and ``check_world`` are what a new part must pass (scikit-learn's
``check_estimator``, Gymnasium's ``check_env``); the test suite runs them over every registered name.
``reference_kl_samples`` is the readable loop — one filterpy EKF per hypothetical update — that the
vectorised reward is tested against and benchmarked against; ``LandmarkFilters`` is filterpy's own
EKF per landmark, the reference of the paper's estimator (which runs the same equations on floats);
``DenseSlamFilter`` is filterpy's own dense EKF over the whole joint state, the reference of the
joint estimators' structured algebra.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from .belief import Belief
from .errors import ConfigError, EstimatorError
from .estimators.joint import robot_frame_jacobian
from .models import (
    angle_residual,
    bearing,
    bearing_jacobian,
    effective_control_cov,
    pose_step,
    stereo,
    stereo_jacobian,
    transition,
    transition_jacobians,
)
from .policy import Policy
from .rig import Look, Rig
from .types import Control, Observation
from .world import Truth, World

__all__ = ["reference_kl_samples", "reference_particle_gains", "reference_draw_kls", "DenseSlamFilter",
           "LandmarkFilters", "check_estimator", "check_policy", "check_world"]


def _kl(mean_q, cov_q, mean_p, cov_p) -> float:
    """KL(q ‖ p) of 2-D Gaussians, written out with numpy.linalg (independent of gazefg.reward)."""
    p_inv = np.linalg.inv(cov_p)
    d = mean_p - mean_q
    log_det_ratio = np.log(np.linalg.det(cov_p) / np.linalg.det(cov_q))
    return 0.5 * (np.trace(p_inv @ cov_q) + d @ p_inv @ d - len(d) + log_det_ratio)


def reference_kl_samples(means: np.ndarray, covs: np.ndarray, rig: Rig, samples: int,
                         rng: np.random.Generator) -> np.ndarray:
    """Per-draw KL of every mode, one draw at a time with a fresh filterpy EKF per hypothetical update.

    Draws the same random numbers, in the same order, as
    :func:`gazefg.reward.mi.landmark_kl_samples`, so the two must agree to rounding. Shape (L, K, M).
    A draw seen by n camera pairs is updated with the average of its n stereo looks and noise W/n:
    exactly the information of n separate looks (``tests/test_reward.py`` checks that identity).
    """
    means = np.asarray(means, dtype=float)
    covs = np.asarray(covs, dtype=float)
    L, M = len(means), len(rig.mode_names)
    normal = rng.standard_normal((L, samples * M, 2))
    bearing_noise = rng.standard_normal((L, samples, M))
    stereo_noise = rng.standard_normal((L, samples, M, 2))
    out = np.zeros((L, samples, M))
    for j in range(L):
        chol = np.linalg.cholesky(covs[j])
        for k in range(samples):
            for m in range(M):
                x = means[j] + chol @ normal[j, k * M + m]
                plan = rig.observation_plan(rig.visible(x, rig.gazes[m]))
                if not plan:
                    continue
                kf = ExtendedKalmanFilter(dim_x=2, dim_z=2)
                kf.x, kf.P = means[j].copy(), covs[j].copy()
                kind, cams = plan[0]
                if kind == "stereo":
                    n = len(plan)
                    R = rig.stereo_cov / n
                    z = x + np.linalg.cholesky(R) @ stereo_noise[j, k, m]
                    kf.update(z, lambda s: np.eye(2), lambda s: s, R=R)
                else:
                    o = rig.camera_offsets[cams[0]]
                    z = np.array([bearing(x, o) + np.sqrt(rig.bearing_var) * bearing_noise[j, k, m]])
                    kf.update(z, lambda s, o=o: bearing_jacobian(s, o), lambda s, o=o: np.atleast_1d(bearing(s, o)),
                              R=np.array([[rig.bearing_var]]), residual=angle_residual)
                out[j, k, m] = _kl(kf.x, kf.P, means[j], covs[j])
    return out


class DenseSlamFilter(ExtendedKalmanFilter):
    """filterpy's EKF over the joint state ``(x, y, θ, l₁x, l₁y, …)``, dense: every prediction is
    ``F P Fᵀ + Q`` and every update filterpy's Joseph form on the whole (3 + 2N)² covariance, O(n³).
    The straightforward EKF-SLAM that :class:`gazefg.estimators.joint.JointGaussian` must equal.

    Args:
        state: initial mean (3 + 2N,): pose (m, m, rad), landmarks (m), world frame.
        cov: initial covariance (3 + 2N, 3 + 2N).
    """

    def __init__(self, state: np.ndarray, cov: np.ndarray):
        super().__init__(dim_x=len(state), dim_z=2)
        self.x, self.P = np.array(state, dtype=float), np.array(cov, dtype=float)  # 1-D x keeps residuals 1-D

    def predict_x(self, u=0) -> None:
        v, omega, dt = u
        x = self.x.copy()
        x[:3] = pose_step(x[:3], v, omega, dt)
        self.x = x

    def predict_control(self, v: float, omega: float, dt: float, control_cov: np.ndarray) -> None:
        """One step of the motion model with control noise ``control_cov`` (2, 2), Jacobians at the
        prior heading."""
        c, s = np.cos(self.x[2]), np.sin(self.x[2])
        F = np.eye(self.dim_x)
        F[0, 2], F[1, 2] = -v * dt * s, v * dt * c
        G = np.array([[dt * c, 0.0], [dt * s, 0.0], [0.0, dt]])
        Q = np.zeros((self.dim_x, self.dim_x))
        Q[:3, :3] = G @ effective_control_cov(v, omega, control_cov) @ G.T
        self.F, self.Q = F, Q
        self.predict(u=(v, omega, dt))

    def update_observation(self, obs: Observation) -> None:
        """One EKF update with a robot-frame observation of one landmark (stereo point or bearing)."""
        r, jac = robot_frame_jacobian(self.x, [obs.landmark])
        if obs.kind == "stereo":
            self.update(obs.value, lambda x: jac, lambda x: r[0], R=obs.noise)
        else:
            H = bearing_jacobian(r[0], obs.origin) @ jac
            hx = np.atleast_1d(bearing(r[0], obs.origin))
            self.update(obs.value, lambda x: H, lambda x: hx, R=obs.noise, residual=angle_residual)


class _PredictedFilter(ExtendedKalmanFilter):
    """filterpy's EKF whose state prediction is the model's nonlinear transition: ``predict(u)``
    takes ``u = f(x, û)``; ``F`` and ``Q`` are set for the step beforehand."""

    def predict_x(self, u=0) -> None:
        self.x = u


class LandmarkFilters:
    """The paper's estimator as filterpy runs it: one ``ExtendedKalmanFilter`` per landmark, robot
    frame, predicted with ``models.transition`` and its Jacobians (``F = F_s``, ``Q = F_u Q_c F_uᵀ``)
    and updated with filterpy's own ``update`` (the stereo model, or the bearing with its wrapped
    residual). The reference :class:`gazefg.estimators.ekf.EkfBelief` must equal.

    Args:
        prior_means: (N, 2), m; prior_covs: (N, 2, 2), m²; control_cov: Q_c (2, 2).
    """

    def __init__(self, prior_means: np.ndarray, prior_covs: np.ndarray, control_cov: np.ndarray):
        self.control_cov = np.asarray(control_cov, dtype=float)
        self.filters = []
        for m, c in zip(np.asarray(prior_means, dtype=float), np.asarray(prior_covs, dtype=float)):
            kf = _PredictedFilter(dim_x=2, dim_z=2)
            kf.x, kf.P = m.copy(), c.copy()  # 1-D x keeps filterpy's residuals 1-D
            self.filters.append(kf)

    def predict(self, control: Control, dt: float) -> None:
        means = np.array([kf.x for kf in self.filters])
        moved = transition(means, control.v, control.omega, dt)
        F_s, F_u = transition_jacobians(means, control.v, control.omega, dt, moved)
        Q = F_u @ effective_control_cov(control.v, control.omega, self.control_cov) @ F_u.swapaxes(-1, -2)
        for kf, x_next, q in zip(self.filters, moved, Q):
            kf.F, kf.Q = F_s, q
            kf.predict(u=x_next)

    def update(self, observations: list[Observation]) -> None:
        for obs in observations:
            kf = self.filters[obs.landmark]
            if obs.kind == "stereo":
                kf.update(obs.value, stereo_jacobian, stereo, R=obs.noise)
            else:
                o = obs.origin
                kf.update(obs.value, lambda x, o=o: bearing_jacobian(x, o), lambda x, o=o: np.atleast_1d(bearing(x, o)),
                          R=obs.noise, residual=angle_residual)

    def landmarks(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array([kf.x for kf in self.filters]), np.array([kf.P for kf in self.filters])


def _fail(what: str, detail: str) -> None:
    raise AssertionError(f"{what}: {detail}")


def _assert_spd(covs: np.ndarray, what: str) -> None:
    if not np.allclose(covs, np.swapaxes(covs, -1, -2), atol=1e-9):
        _fail(what, "covariances are not symmetric")
    if np.any(np.linalg.eigvalsh(covs) <= 0):
        _fail(what, "covariances are not positive definite")


def check_estimator(make: Callable[[np.ndarray, np.ndarray], Belief], rig: Rig | None = None) -> None:
    """Check that ``make(prior_means, prior_covs)`` builds a conforming :class:`Belief`.

    Shapes, SPD covariances, the prior as the start, an empty update is a no-op, copies are
    independent, what-ifs leave the belief alone, a stereo look shrinks uncertainty, an update takes
    the look the images were taken with (and a look that could see nothing changes nothing), the
    block view ``marginal`` agrees with ``landmarks`` (also on a predicted copy), MI ≥ 0 with the
    right shape and seeded determinism, and an observation of an unknown landmark is an error.
    """
    rig = rig or Rig.paper()
    means = np.array([[2.0, 0.2], [3.0, 1.5], [1.0, -1.0]])
    covs = np.array([np.diag([0.25, 0.2]), np.eye(2) * 0.36, np.array([[0.5, 0.1], [0.1, 0.3]])])
    belief = make(means, covs)
    if not isinstance(belief, Belief):
        _fail("protocol", f"{type(belief).__name__} does not implement gazefg.belief.Belief")
    m, c = belief.landmarks()
    if m.shape != (3, 2) or c.shape != (3, 2, 2):
        _fail("landmarks()", f"shapes {m.shape}, {c.shape}, expected (3, 2), (3, 2, 2)")
    if belief.n_landmarks != 3:
        _fail("n_landmarks", f"{belief.n_landmarks!r} for a prior of 3 landmarks")
    if not (np.allclose(m, means, atol=1e-6) and np.allclose(c, covs, atol=1e-6)):
        _fail("landmarks()", "a new belief does not return its prior")
    if not np.isfinite(belief.entropy()):
        _fail("entropy()", "not finite")

    twin = belief.copy()
    twin.update([])
    if not all(np.array_equal(a, b) for a, b in zip(twin.landmarks(), belief.landmarks())):
        _fail("update([])", "an empty update changed the belief")

    original = make(means, covs)
    kept = original.copy()
    original.predict(Control(0.2, -0.3), 1.0)
    original.update([Observation(1, "stereo", np.array([2.8, 1.2]), np.diag([0.01, 0.02]), (0, 1))])
    if not all(np.allclose(a, b, atol=1e-9) for a, b in zip(kept.landmarks(), (means, covs))):
        _fail("copy()", "changing the original changed its copy")

    before = [x.copy() for x in belief.landmarks()]
    twin.predict(Control(0.1, 0.1), 1.0)
    twin.update([Observation(0, "stereo", np.array([1.9, 0.1]), np.diag([0.01, 0.02]), (0, 1))])
    if not all(np.array_equal(a, b) for a, b in zip(belief.landmarks(), before)):
        _fail("copy()", "changing a copy changed the original")
    _assert_spd(twin.landmarks()[1], "after predict and update")

    looked = belief.copy()
    looked.update([Observation(0, "stereo", np.array([2.1, 0.1]), np.diag([0.01, 0.02]), (0, 1))])
    if not np.linalg.det(looked.landmarks()[1][0]) < np.linalg.det(covs[0]):
        _fail("update()", "a stereo observation did not shrink its landmark's covariance")

    _check_marginal(belief)
    predicted = belief.copy()
    predicted.predict(Control(0.2, 0.4), 1.0)
    _check_marginal(predicted)  # pending predictions included
    if not all(np.array_equal(a, b) for a, b in zip(belief.landmarks(), before)):
        _fail("marginal()", "reading a predicted copy's block changed the original")

    gains = belief.information_gains([0, 1], rig, 20, np.random.default_rng(7))
    again = belief.information_gains([0, 1], rig, 20, np.random.default_rng(7))
    if gains.shape != (2, len(rig.mode_names)):
        _fail("information_gains()", f"shape {gains.shape}, expected (2, {len(rig.mode_names)})")
    if not np.all(gains >= -1e-9) or not np.all(np.isfinite(gains)):
        _fail("information_gains()", f"negative or non-finite gains {gains}")
    if not np.array_equal(gains, again):
        _fail("information_gains()", "not deterministic for a seeded generator")
    single = belief.information_gain(1, rig.mode_names[2], rig, 20, np.random.default_rng(7))
    if not np.isfinite(single) or single < -1e-9:
        _fail("information_gain()", f"bad value {single}")
    if not all(np.array_equal(a, b) for a, b in zip(belief.landmarks(), before)):
        _fail("information_gains()", "scoring modes changed the belief")

    # Where the cameras looked: a belief may fold in the non-detections, but a look whose cones hold
    # none of the belief's mass (cameras that see 1 mm, turned away) says nothing.
    myopic = Rig(tuple(replace(c, range_m=1e-3) for c in rig.cameras), dict(rig.modes), rig.stereo_cov, rig.bearing_var)
    away = Look(myopic, np.full(len(rig.cameras), np.pi))
    blind = belief.copy()
    blind.update([], away)
    if not all(np.allclose(a, b, atol=1e-9) for a, b in zip(blind.landmarks(), before)):
        _fail("update([], look)", "a look that could not have seen any landmark changed the belief")
    seen = belief.copy()
    seen.update([Observation(0, "stereo", np.array([2.1, 0.1]), np.diag([0.01, 0.02]), (0, 1))],
                Look(rig, rig.gazes[0]))
    if not np.linalg.det(seen.landmarks()[1][0]) < np.linalg.det(covs[0]):
        _fail("update(observations, look)", "a stereo observation did not shrink its landmark's covariance")
    _assert_spd(seen.landmarks()[1], "after an update with a look")

    try:
        belief.copy().update([Observation(9, "stereo", np.zeros(2), np.eye(2), (0, 1))])
    except EstimatorError:
        pass
    else:
        _fail("update()", "an observation of an unknown landmark was accepted silently")
    for bad in (3, -1):  # -1 would silently score the last landmark
        try:
            belief.information_gains([0, bad], rig, 5, np.random.default_rng(0))
        except EstimatorError:
            pass
        else:
            _fail("information_gains()", f"landmark index {bad} of a 3-landmark belief was accepted silently")


def _check_marginal(belief: Belief) -> None:
    """``marginal`` of a 3-landmark belief: its diagonal blocks are ``landmarks()``, a reordering is
    the same Gaussian permuted, the joint block is a covariance, and the belief is unchanged."""
    means, covs = belief.landmarks()
    whole_means, whole = belief.marginal([0, 1, 2])
    picked_means, picked = belief.marginal([2, 0])
    if whole_means.shape != (3, 2) or whole.shape != (6, 6) or picked.shape != (4, 4):
        _fail("marginal()", f"shapes {whole_means.shape}, {whole.shape}, {picked.shape}; "
                            "expected (3, 2), (6, 6), (4, 4)")
    blocks = np.array([whole[2 * i:2 * i + 2, 2 * i:2 * i + 2] for i in range(3)])
    close = dict(rtol=1e-9, atol=1e-12)
    if not (np.allclose(whole_means, means, **close) and np.allclose(blocks, covs, **close)):
        _fail("marginal()", "its means and diagonal blocks are not landmarks()")
    order = [4, 5, 0, 1]
    if not (np.allclose(picked_means, whole_means[[2, 0]], rtol=1e-9, atol=1e-12)
            and np.allclose(picked, whole[np.ix_(order, order)], rtol=1e-9, atol=1e-12)):
        _fail("marginal()", "marginal([2, 0]) is not the matching part of marginal([0, 1, 2])")
    _assert_spd(whole, "marginal()")
    if not all(np.array_equal(a, b) for a, b in zip(belief.landmarks(), (means, covs))):
        _fail("marginal()", "reading a block changed the belief")
    for bad in ([3], [-1]):
        try:
            belief.marginal(bad)
        except EstimatorError:
            pass
        else:
            _fail("marginal()", f"landmark index {bad[0]} of a 3-landmark belief was accepted silently")


def check_policy(make: Callable[[], Policy], rig: Rig | None = None) -> None:
    """Check that ``make()`` builds a conforming :class:`~gazefg.policy.Policy`: seeded determinism,
    a mode of the rig or a gaze it takes, reward terms of the right shape when it reports them, and
    the belief untouched."""
    from .estimators import make_estimator
    from .policy import Decision

    rig = rig or Rig.paper()
    means = np.array([[1.5, 1.2], [2.0, -0.5]])
    belief = make_estimator("ekf", means, np.array([np.eye(2) * 0.3, np.eye(2) * 0.5]))
    before = [x.copy() for x in belief.landmarks()]

    def decisions(seed: int) -> list[Decision]:
        policy = make()
        if not isinstance(policy, Policy):
            _fail("protocol", f"{type(policy).__name__} does not implement gazefg.policy.Policy")
        policy.reset(np.random.default_rng(seed))
        return [policy.choose(belief, Control(0.1, 0.1 * t), t % 2) for t in range(6)]

    first = decisions(5)
    for d in first:
        if not isinstance(d, Decision):
            _fail("choose()", f"returned {d!r}, not a Decision")
        if d.gaze is None and d.mode not in rig.mode_names:
            _fail("choose()", f"returned {d!r}, naming none of the modes {rig.mode_names} and no gaze")
        if d.gaze is not None:
            try:
                rig.check_gaze(d.gaze)
            except ConfigError as exc:
                _fail("choose()", f"a gaze the rig does not take: {exc}")
            if d.mode != rig.mode_of(d.gaze):
                _fail("choose()", f"mode {d.mode!r} is not the name of the gaze {d.gaze.tolist()}")
        allowed = (0, len(rig.mode_names)) if d.gaze is None else (0, 1)  # every mode, or the chosen gaze
        if len(d.scores) not in allowed or len(d.scores) != len(d.gain_current):
            _fail("choose()", "reward terms must cover every mode (or the chosen gaze) or be absent")
    again = decisions(5)
    if [(d.mode, None if d.gaze is None else d.gaze.tolist()) for d in first] != [
            (d.mode, None if d.gaze is None else d.gaze.tolist()) for d in again]:
        _fail("reset(rng)", "the same generator seed gave different choices")
    if not all(np.array_equal(a, b) for a, b in zip(belief.landmarks(), before)):
        _fail("choose()", "choosing changed the belief")


def check_world(make: Callable[[], World], rig: Rig, steps: int = 5) -> None:
    """Check that ``make()`` builds a conforming, seeded :class:`World` driven by ``rig``'s modes."""
    def episode(seed: int) -> list:
        world = make()
        if not isinstance(world, World):
            _fail("protocol", f"{type(world).__name__} does not implement gazefg.world.World")
        try:
            world.reset(seed)
            trace = []
            for t in range(steps):
                gaze = rig.gazes[t % len(rig.mode_names)]
                obs = world.observe(gaze)
                if not all(isinstance(o, Observation) for o in obs):
                    _fail("observe()", "returned something that is not an Observation")
                odometry = world.apply(Control(0.1, 0.05), gaze)
                if not isinstance(odometry, Control):
                    _fail("apply()", f"returned {type(odometry).__name__}, expected Control")
                truth = world.truth()
                if truth is not None and (not isinstance(truth, Truth) or np.shape(truth.pose) != (3,)):
                    _fail("truth()", "not a Truth with a (3,) pose")
                if not isinstance(world.step_info(), dict):
                    _fail("step_info()", "not a dict")
                trace.append(([(o.landmark, o.kind, o.value.tolist()) for o in obs], tuple(odometry),
                              None if truth is None else truth.pose.tolist()))
            return trace
        finally:
            world.close()

    first = episode(3)
    if not any(observations for observations, _, _ in first):
        _fail("observe()", f"no observation in {steps} steps: the checks above saw no sensing (make the scene "
                           "such that a landmark is in view)")
    if first != episode(3):
        _fail("reset(seed)", "the same seed gave a different episode")


def reference_particle_gains(points: np.ndarray, log_weights: np.ndarray, rig: Rig, samples: int,
                             rng: np.random.Generator, gazes: np.ndarray | None = None,
                             floor: float | None = None) -> np.ndarray:
    """The full MI of :func:`gazefg.reward.particles.particle_information_gains`, one draw at a time.

    Draws the same random numbers in the same order; each drawn outcome becomes the
    :class:`~gazefg.types.Observation` a world would report, weighed over the particles by the
    particle estimators' own update likelihood (:func:`gazefg.sensing.outcome_log_likelihood`); the
    KL of the reweighted set is written out. Shape (L, G), nats.
    """
    from itertools import combinations

    from .sensing import DETECTION_FLOOR, outcome_log_likelihood

    floor = DETECTION_FLOOR if floor is None else floor
    points = np.asarray(points, dtype=float)
    gazes = rig.gazes if gazes is None else np.atleast_2d(gazes)
    L, M, _ = points.shape
    G, C = gazes.shape
    u_particle = rng.random((L, G, samples))
    u_pattern = rng.random((L, G, samples))
    bearing_noise = rng.standard_normal((L, G, samples))
    stereo_noise = rng.standard_normal((L, G, samples, 2))
    patterns = [tuple(c for c in range(C) if code >> c & 1) for code in range(1, 2**C)]
    out = np.zeros((L, G))
    for j in range(L):
        w = np.exp(log_weights[j] - np.max(log_weights[j]))
        w /= w.sum()
        for g in range(G):
            look = Look(rig, gazes[g])
            p = np.clip(look.detection_probability(points[j]), floor, 1.0 - floor)  # (M, C)
            miss = np.prod(1.0 - p, axis=1)
            p_miss = float(w @ miss)
            post = w * miss / p_miss
            total = float(np.sum(post * np.log(miss)) - np.log(p_miss)) * p_miss  # KL of "not detected"
            detect = w * (1.0 - miss)
            cdf = np.cumsum(detect) / detect.sum()
            kls = []
            for k in range(samples):
                i = min(int(np.searchsorted(cdf, (k + u_particle[j, g, k]) / samples, side="right")), M - 1)
                chance = np.array([np.prod([p[i, c] if c in s else 1.0 - p[i, c] for c in range(C)]) for s in patterns])
                pattern_cdf = np.cumsum(chance) / chance.sum()
                s = patterns[min(int(np.sum(pattern_cdf < u_pattern[j, g, k])), len(patterns) - 1)]
                x = points[j, i]
                if len(s) == 1:
                    o = rig.camera_offsets[s[0]]
                    value = bearing(x, o) + np.sqrt(rig.bearing_var) * bearing_noise[j, g, k]
                    obs = [Observation(j, "bearing", np.array([value]), np.array([[rig.bearing_var]]), s, o)]
                else:
                    n = len(list(combinations(s, 2)))
                    cov = rig.stereo_cov / n
                    z = x + np.linalg.cholesky(rig.stereo_cov) @ stereo_noise[j, g, k] / np.sqrt(n)
                    obs = [Observation(j, "stereo", z, cov, s[:2])]  # n looks = one at their mean with W/n
                ll = outcome_log_likelihood(points[j], obs, look, floor)
                a = np.log(w) + ll
                lse = np.max(a) + np.log(np.sum(np.exp(a - np.max(a))))
                posterior = np.exp(a - lse)
                kept = posterior > 0.0
                kls.append(float(np.sum(posterior[kept] * np.log(posterior[kept] / w[kept]))))
            out[j, g] = total + (1.0 - p_miss) * float(np.mean(kls))
    return out


def reference_draw_kls(coef: np.ndarray, xfeat: np.ndarray, bearings: np.ndarray, gazes: np.ndarray,
                       base: np.ndarray, log_w: np.ndarray) -> np.ndarray:
    """The compiled kernel :func:`gazefg.reward._particle_kl.draw_kls` in plain numpy (float64, libm's
    ``exp``), arguments and result as there: the features of every gaze written out as one
    (L, G, 2C + 3, M) array, the draws' log-likelihoods ``a = coef @ features + base`` as one
    (L, G, K, M) array, then each draw's KL(posterior ‖ prior) about its maximum, (L, G, K), nats."""
    from .models import wrap_angle

    L, C, M = bearings.shape
    G = gazes.shape[0]
    phi = wrap_angle(bearings[:, None] - gazes[None, :, :, None])  # (L, G, C, M)
    features = np.empty((L, G, 2 * C + 3, M))
    features[:, :, 0:3] = xfeat[:, None]
    features[:, :, 3::2] = phi
    features[:, :, 4::2] = phi * phi
    a = coef @ features + base[:, :, None, :]
    d = a - a.max(axis=-1, keepdims=True)
    e = np.exp(d)
    total = e.sum(axis=-1)
    with np.errstate(invalid="ignore"):  # −inf − (−inf) where a particle has no weight: e = 0 there
        terms = np.where(e > 0.0, e * (d - log_w[:, None, None, :]), 0.0)
    return terms.sum(axis=-1) / total - np.log(total)
