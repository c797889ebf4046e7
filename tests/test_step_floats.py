"""The loop's per-step pieces written on floats (gazefg/_fastpath.py) give the numbers of their numpy forms."""

from __future__ import annotations

import numpy as np
import pytest

from gazefg import EstimatorError, Observation, make_estimator
from gazefg.loop import Stepper
from gazefg.models import gaussian_entropy, pose_step, to_robot_frame, wrap_angle
from gazefg.policy import Decision
from gazefg.world import VisitTracker, segment_distance


def test_to_robot_frame_on_floats_is_the_array_form(rng):
    for _ in range(500):
        points, pose = rng.uniform(-5, 5, (4, 2)), rng.uniform(-5, 5, 3)
        np.testing.assert_array_equal(to_robot_frame(points, pose), to_robot_frame(points[None], pose)[0])  # 3-D: numpy


def test_pose_step_on_floats_is_the_array_form(rng):
    for _ in range(500):
        (x, y, th), (v, omega) = rng.uniform(-5, 5, 3), rng.uniform(-1, 1, 2)
        expected = np.array([x + v * np.cos(th), y + v * np.sin(th), wrap_angle(th + omega)])
        np.testing.assert_array_equal(pose_step(np.array([x, y, th]), v, omega, 1.0), expected)


def test_the_visit_tracker_is_segment_distance_within_the_radius(rng):
    for _ in range(300):
        landmarks, radius = rng.uniform(-3, 3, (4, 2)), rng.uniform(0.2, 1.0)
        tracker, expected, last = VisitTracker(landmarks, radius), np.zeros(4, dtype=bool), None
        position = rng.uniform(-3, 3, 2)
        for _ in range(15):
            position = position + rng.uniform(-0.4, 0.4, 2)
            expected |= segment_distance(landmarks, position if last is None else last, position) <= radius
            tracker.update(np.r_[position, 0.0])
            last = position
            np.testing.assert_array_equal(tracker.visited, expected)


def test_the_ekf_entropy_on_floats_is_gaussian_entropy(rng):
    for _ in range(200):
        a = rng.normal(size=(4, 2, 2))
        covs = a @ a.swapaxes(-1, -2) + 0.05 * np.eye(2)
        belief = make_estimator("ekf", rng.normal(size=(4, 2)), covs)
        assert belief.entropy() == pytest.approx(float(np.sum(gaussian_entropy(covs))), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("noise", [[[0.0, 0.0], [0.0, 1.0]], [[1.0, 2.0], [2.0, 0.0]], [[-1.0, 0.0], [0.0, -1.0]]])
def test_an_observation_with_a_noise_eigvalsh_rejects_is_rejected(noise):
    assert np.linalg.eigvalsh(np.array(noise))[0] <= 0
    with pytest.raises(EstimatorError, match="positive definite"):
        Observation(0, "stereo", np.zeros(2), np.array(noise), (0, 1))
    with pytest.raises(EstimatorError, match="positive definite"):
        Observation(0, "bearing", np.zeros(1), np.array([[min(noise[0][0], noise[1][1])]]), (0,))
    with pytest.raises(EstimatorError, match="non-finite"):
        Observation(0, "stereo", np.array([0.0, np.inf]), np.eye(2), (0, 1))


def test_the_stepper_takes_its_halves_in_turn(paper_config, rig):
    scenario = paper_config.scenarios[0]
    stepper = Stepper(paper_config.make_world(scenario, rig), paper_config.make_belief(scenario, "ekf"),
                      paper_config.make_navigator(scenario), rig, seed=0)
    with pytest.raises(RuntimeError, match="before sense"):
        stepper.act(Decision("a"))
    stepper.sense()
    with pytest.raises(RuntimeError, match="twice"):
        stepper.sense()
    record = stepper.act(Decision("b"))
    assert record.t == 0 and stepper.t == 1 and stepper.mode == "b" and not stepper.sensed
