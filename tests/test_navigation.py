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
    with pytest.raises(ConfigError, match="speed: must be a finite number > 0"):
        Navigator(1, speed=0.0)
    with pytest.raises(ConfigError, match="kd: must be a finite number >= 0"):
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
