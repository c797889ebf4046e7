"""Policies: the myopic MI planner's choices, deterministic ties, and the baselines."""

import numpy as np
import pytest

from gazefg import Control, make_estimator
from gazefg.errors import ConfigError
from gazefg.policy import ActivePolicy, make_policy


def belief_at(*points, var=0.3):
    pts = np.array(points, dtype=float)
    return make_estimator("ekf", pts, np.array([np.eye(2) * var] * len(pts)))


def polar(r, deg):
    return (r * np.cos(np.deg2rad(deg)), r * np.sin(np.deg2rad(deg)))


@pytest.mark.parametrize("seed", range(5))
def test_uncertain_landmark_on_the_left_gets_a_left_camera(rig, seed):
    policy = make_policy("active", rig)
    policy.reset(np.random.default_rng(seed))
    decision = policy.choose(belief_at(polar(1.5, 50)), Control(0.0, 0.0), 0)
    assert np.rad2deg(rig.gaze(decision.mode)[0]) == pytest.approx(40)  # the left camera looks left
    assert decision.scores[rig.mode_index(decision.mode)] == decision.scores.max()


@pytest.mark.parametrize("seed", range(5))
def test_uncertain_landmark_on_the_right_gets_a_right_camera(rig, seed):
    policy = make_policy("active", rig)
    policy.reset(np.random.default_rng(seed))
    decision = policy.choose(belief_at(polar(1.5, -50)), Control(0.0, 0.0), 0)
    assert np.rad2deg(rig.gaze(decision.mode)[2]) == pytest.approx(-40)


def test_ties_are_broken_deterministically(rig):
    """Nothing can be seen: every gain is 0. The first decision pays no switching cost, so all modes
    tie and the earliest wins; afterwards staying in the current mode is the only free choice."""
    policy = make_policy("active", rig)
    policy.reset(np.random.default_rng(0))
    behind = belief_at((-3.0, 0.0), var=0.01)
    first = policy.choose(behind, Control(0.0, 0.0), 0)
    assert first.mode == "a" and np.all(first.scores == 0)
    policy.previous = "e"
    assert policy.choose(behind, Control(0.0, 0.0), 0).mode == "e"


def test_scoring_leaves_the_live_belief_alone(rig):
    policy = make_policy("active", rig)
    policy.reset(np.random.default_rng(0))
    b = belief_at((2.0, 0.2), (3.0, 1.5))
    before = [x.copy() for x in b.landmarks()]
    policy.choose(b, Control(0.1, 0.2), 0)
    for x, y in zip(before, b.landmarks()):
        np.testing.assert_array_equal(x, y)


def test_next_landmark_term_and_last_landmark(rig):
    policy = make_policy("active", rig, samples=50)
    policy.reset(np.random.default_rng(0))
    b = belief_at((2.0, 0.0), polar(1.5, 45))
    d = policy.choose(b, Control(0.0, 0.0), 0)
    assert d.gain_next.max() > 0
    d_last = policy.choose(b, Control(0.0, 0.0), 1)  # the last landmark has no next one
    np.testing.assert_array_equal(d_last.gain_next, 0.0)


def test_fixed_and_random_policies(rig):
    fixed = make_policy("fixed", rig, mode="c")
    fixed.reset(np.random.default_rng(0))
    assert {fixed.choose(None, Control(0.1, 0.0), 0).mode for _ in range(5)} == {"c"}
    rand = make_policy("random", rig)
    rand.reset(np.random.default_rng(1))
    picks = [rand.choose(None, Control(0.1, 0.0), 0).mode for _ in range(300)]
    rand.reset(np.random.default_rng(1))
    assert picks == [rand.choose(None, Control(0.1, 0.0), 0).mode for _ in range(300)]
    counts = np.array([picks.count(m) for m in rig.mode_names])
    assert counts.min() > 25  # uniform: 50 expected each


def test_bad_policy_parameters(rig):
    with pytest.raises(ConfigError, match=r"samples: must be an integer in \[1, 10000\], got 0"):
        make_policy("active", rig, samples=0)
    with pytest.raises(ConfigError, match=r"^samples: must be int, got 2\.5$"):  # the class itself checks
        ActivePolicy(rig, samples=2.5)
    with pytest.raises(ConfigError, match=r"^gamma: must be in \[0, 1000\], got -0\.1$"):
        ActivePolicy(rig, gamma=-0.1)
    with pytest.raises(ConfigError, match=r"^xi: must be finite, got nan$"):
        ActivePolicy(rig, xi=float("nan"))
    with pytest.raises(ConfigError, match=r"^beyond: must be in \[0, 1000\], got -1$"):
        ActivePolicy(rig, beyond=-1)
    with pytest.raises(ConfigError, match="unknown mode 'z'"):
        make_policy("fixed", rig, mode="z")
    with pytest.raises(ConfigError, match="unknown policy 'activ'.*did you mean 'active'"):
        make_policy("activ", rig)


def test_modes_are_scored_on_the_belief_predicted_with_the_coming_control(rig):
    """A landmark 70° left is outside every cone; a left turn of 0.3 rad brings it into the left one."""
    policy = make_policy("active", rig, samples=50)
    b = belief_at(polar(1.5, 70), var=0.001)
    policy.reset(np.random.default_rng(0))
    still = policy.choose(b, Control(0.0, 0.0), 0)
    policy.reset(np.random.default_rng(0))
    turning = policy.choose(b, Control(0.0, 0.3), 0)
    np.testing.assert_array_equal(still.gain_current, 0.0)
    assert turning.gain_current[rig.mode_index("d")] > 0.3
    assert np.rad2deg(rig.gaze(turning.mode)[0]) == pytest.approx(40)


def test_the_landmarks_beyond_the_next_are_scored_with_their_weight(rig):
    """With ``beyond`` = β each landmark after the next adds β·I_k: the scores equal the weighted sum of
    the belief's own gains for all four landmarks, drawn with the same random numbers; a landmark far
    left that only β scores turns the choice to a left camera, and β = 0 is the paper's decision."""
    b = belief_at((2.0, 0.0), (4.0, 0.0), polar(1.5, 50), (6.0, 0.0))
    gamma, xi, zeta, beta = 0.5, 0.5, 0.05, 2.0
    policy = make_policy("active", rig, samples=30, gamma=gamma, xi=xi, zeta=zeta, beyond=beta)
    policy.reset(np.random.default_rng(3))
    decision = policy.choose(b, Control(0.0, 0.0), 0)
    gains = b.information_gains([0, 1, 2, 3], rig, 30, np.random.default_rng(3))
    np.testing.assert_allclose(decision.scores, gamma * gains[0] + xi * gains[1] + beta * (gains[2] + gains[3]))
    assert gains[2].max() > 0.1  # the third landmark can be seen, by a left camera
    assert np.rad2deg(rig.gaze(decision.mode)[0]) == pytest.approx(40)

    paper = make_policy("active", rig, samples=30, gamma=gamma, xi=xi, zeta=zeta)
    paper.reset(np.random.default_rng(3))
    two = paper.choose(b, Control(0.0, 0.0), 0)
    pair = b.information_gains([0, 1], rig, 30, np.random.default_rng(3))
    np.testing.assert_array_equal(two.scores, gamma * pair[0] + xi * pair[1])
    assert np.rad2deg(rig.gaze(two.mode)[0]) != pytest.approx(40)
