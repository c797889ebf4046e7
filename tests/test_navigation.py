"""The navigator: steering sign, saturation, switching and stopping."""

import numpy as np
import pytest

from gazefg import Control, make_estimator
from gazefg.errors import ConfigError
from gazefg.navigation import Navigator


def belief_at(*points):
    pts = np.array(points, dtype=float)
    return make_estimator("ekf", pts, np.array([np.eye(2) * 0.01] * len(pts)))


def test_on_the_path_drives_straight():
    nav = Navigator(1)
    u = nav.control(belief_at((2.0, 0.0)))
    assert u == Control(0.1, 0.0)


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_steers_back_toward_the_path(side):
    """The robot is left (side=+1) of a path along its x axis: the target is to its right."""
    nav = Navigator(1)
    u = nav.control(belief_at((2.0, -0.3 * side)))
    assert np.sign(u.omega) == -side


def test_turn_rate_saturates_and_target_behind_turns_fully():
    nav = Navigator(1, kp=100.0, omega_max=0.5)
    assert abs(nav.control(belief_at((1.0, 1.0))).omega) == pytest.approx(0.5)
    nav = Navigator(2, omega_max=0.5)
    nav.current = 1  # segment (−2, 0) → (−1, 0.2): the robot is past its end, the target behind-left
    assert nav.control(belief_at((-2.0, 0.0), (-1.0, 0.2))).omega == pytest.approx(0.5)


def test_switches_within_the_radius_and_stops_after_the_last():
    nav = Navigator(2, switch_radius=0.2)
    nav.control(belief_at((0.15, 0.0), (1.0, 1.0)))
    assert nav.current == 1 and not nav.done
    u = nav.control(belief_at((0.15, 0.0), (0.1, 0.05)))
    assert nav.done and u == Control(0.0, 0.0)
    assert nav.current == 1


def test_start_point_moves_with_the_robot():
    nav = Navigator(1)
    nav.moved(Control(0.1, 0.0), 1.0)
    np.testing.assert_allclose(nav._start, [-0.1, 0.0])


def test_bad_gains():
    with pytest.raises(ConfigError, match=r"speed: must be in \(0, 10\] m/s, got 0.0"):
        Navigator(1, speed=0.0)
    with pytest.raises(ConfigError, match=r"kd: must be in \[0, 1000\], got -1.0"):
        Navigator(1, kd=-1.0)


def test_integral_and_derivative_terms_and_their_reset_on_a_switch():
    """A constant offset: the integral term grows the turn each step; a changing one adds the rate.
    Both restart when the navigator switches to the next landmark."""
    target = np.array([3.0, -0.3])
    nav = Navigator(2, kp=0.0, ki=0.1, kd=0.0, omega_max=10.0)
    e = nav.cross_track_error(np.zeros(2), target)
    assert e > 0.02  # the look-ahead point is left of the path: steer right
    turns = [nav.control(belief_at(target, (6.0, 0.0))).omega for _ in range(3)]
    np.testing.assert_allclose(turns, [-0.1 * e, -0.2 * e, -0.3 * e])
    nav.control(belief_at((0.1, 0.0), (3.0, 0.5)))  # landmark 1 reached: now heading to landmark 2
    assert nav.current == 1
    e2 = nav.cross_track_error(np.array([0.1, 0.0]), np.array([3.0, 0.5]))
    assert nav.control(belief_at((0.1, 0.0), (3.0, 0.5))).omega == pytest.approx(-0.1 * 2 * e2)  # restarted
    nav = Navigator(2, kp=0.0, ki=0.0, kd=1.0, omega_max=10.0)
    assert nav.control(belief_at(target, (6.0, 0.0))).omega == 0.0  # no rate on the first step
    e3 = nav.cross_track_error(np.zeros(2), np.array([3.0, 0.4]))
    assert nav.control(belief_at((3.0, 0.4), (6.0, 0.0))).omega == pytest.approx(-(e3 - e))


# --- search-aware navigation on beliefs that are not one Gaussian -------------------------------
def particle_belief(points, weights=None):
    """A particle belief whose first landmark's particles are exactly ``points`` (a second one lies
    3 m ahead)."""
    from gazefg.estimators import make_estimator as make

    pts = np.asarray(points, dtype=float)
    b = make("particles", np.array([[1.0, 0.0], [3.0, 0.0]]), np.array([np.eye(2), np.eye(2) * 0.01]),
             rng=np.random.default_rng(0), particles=len(pts))
    b.sets.points[0] = pts
    w = np.full(len(pts), 1.0 / len(pts)) if weights is None else np.asarray(weights, float) / np.sum(weights)
    b.sets.log_weights[0] = np.log(w)
    return b


def two_clusters(left_share=0.6, n=400, seed=0):
    """A belief split in two by a look that missed: clusters at (1.5, ±1) m, the mean between them."""
    rng = np.random.default_rng(seed)
    k = int(n * left_share)
    pts = np.vstack((rng.normal((1.5, 1.0), 0.1, (k, 2)), rng.normal((1.5, -1.0), 0.1, (n - k, 2))))
    return particle_belief(pts)


def test_the_peak_of_a_bimodal_belief_is_its_heavier_mode():
    belief = two_clusters(0.6)
    np.testing.assert_allclose(belief.landmarks()[0][0], (1.5, 0.2), atol=0.05)  # the mean: where nothing is
    np.testing.assert_allclose(Navigator.peak(belief, 0), (1.5, 1.0), atol=0.05)
    # driving to the peak turns the robot left, toward the heavier mode; to the mean it goes straight on
    assert Navigator(1, target="peak", steer="pursuit").control(belief).omega > 0.3
    assert abs(Navigator(1).control(belief).omega) < 0.3


def test_an_arc_whose_mean_is_at_the_robot_is_not_reached():
    """Particles on a circle of 0.6 m around the robot (the heading drift smeared a landmark along
    it): the mean sits at the robot, which the paper's rule takes for reached; no particle is within
    the switch radius, so the mass rule does not — even just after a detection."""
    angle = np.linspace(-np.pi, np.pi, 360, endpoint=False)
    belief = particle_belief(0.6 * np.column_stack((np.cos(angle), np.sin(angle))))
    assert np.hypot(*belief.landmarks()[0][0]) < 0.01
    paper = Navigator(2)
    paper.control(belief)
    assert paper.current == 1
    search = Navigator(2, reach="mass")
    search.control(belief, [_stereo(0, (0.6, 0.0))])
    assert search.current == 0


def _stereo(landmark, value):
    from gazefg.types import Observation

    return Observation(landmark, "stereo", np.asarray(value, float), np.diag([0.01, 0.02]), (0, 1))


def test_a_concentrated_belief_is_reached_only_when_recently_detected():
    rng = np.random.default_rng(1)
    belief = particle_belief(rng.normal((0.05, 0.0), 0.02, (200, 2)))
    nav = Navigator(2, reach="mass", reach_memory=3)
    nav.control(belief)  # never detected: not reached however close the belief says it is
    assert nav.current == 0
    nav.control(belief, [_stereo(0, (0.05, 0.0))])
    assert nav.current == 1
    late = Navigator(2, reach="mass", reach_memory=3)
    late.control(belief, [_stereo(0, (0.05, 0.0))][:0])
    for _ in range(3):
        late.control(belief)
    assert late.current == 0


def test_give_up_moves_on_after_a_search_without_detection():
    belief = two_clusters()
    nav = Navigator(2, reach="mass", give_up_steps=5)
    for _ in range(5):
        nav.control(belief)
        assert nav.current == 0
    nav.control(belief)
    assert nav.current == 1 and nav.given_up == [0]
    seen = Navigator(2, reach="mass", give_up_steps=5)
    for _ in range(8):  # detected now and then: the search goes on
        seen.control(belief, [_stereo(0, (1.5, 1.0))])
    assert seen.current == 0 and seen.given_up == []


@pytest.mark.parametrize("params, key", [({"target": "mode"}, "target"), ({"reach": "near"}, "reach"),
                                         ({"reach_probability": 0.0}, "reach_probability"),
                                         ({"reach_memory": 0}, "reach_memory"), ({"give_up_steps": 0}, "give_up_steps"),
                                         ({"steer": "wander"}, "steer")])
def test_bad_search_options_name_their_key(params, key):
    with pytest.raises(ConfigError, match=key):
        Navigator(1, **params)


def test_a_copy_drives_without_moving_the_original():
    belief = two_clusters()
    nav = Navigator(2, reach="mass", give_up_steps=3)
    twin = nav.copy()
    for _ in range(5):
        twin.control(belief)
        twin.moved(Control(0.1, 0.2), 1.0)
    assert nav.current == 0 and nav.given_up == [] and np.array_equal(nav._start, np.zeros(2))


def test_reach_memory_counts_only_looks_that_could_detect():
    """A real detector reads nothing closer than its near limit: the robot that stands on a landmark
    it last saw from 0.6 m away has not "failed to see it" since. With ``reach_counts = "looks"`` the
    steps whose look gave the landmark no chance (here: within the 0.5 m near limit) do not age the
    detection; looks that had every chance of seeing it and did not still do."""
    import dataclasses

    from gazefg.rig import DetectionModel, Look, Rig

    rig = dataclasses.replace(Rig.paper(), detection=DetectionModel(near_m=0.5))
    forward = Look(rig, rig.gaze("a"), "a")
    rng = np.random.default_rng(2)
    blind = particle_belief(rng.normal((0.35, 0.0), 0.02, (200, 2)))  # ahead, inside the near limit
    visible = particle_belief(rng.normal((1.0, 0.0), 0.02, (200, 2)))  # ahead, in every forward cone
    arrived = particle_belief(rng.normal((0.05, 0.0), 0.02, (200, 2)))
    assert forward.miss_probability(np.array([[0.35, 0.0]]))[0] == 1.0
    assert forward.miss_probability(np.array([[1.0, 0.0]]))[0] == 0.0

    def drive(counts, between):
        nav = Navigator(2, reach="mass", reach_memory=3, reach_counts=counts)
        nav.control(between, [_stereo(0, (0.6, 0.0))], forward)
        for _ in range(5):
            nav.control(between, [], forward)
        assert nav.current == 0  # the belief is not within the switch radius yet
        nav.control(arrived, [], forward)
        return nav.current

    assert drive("looks", blind) == 1  # five blind steps: the detection is still recent
    assert drive("steps", blind) == 0  # the paper-style count: six steps since the detection
    assert drive("looks", visible) == 0  # five looks that should have seen it and did not
    with pytest.raises(ValueError, match="look"):
        Navigator(2, reach="mass", reach_counts="looks").control(arrived)
