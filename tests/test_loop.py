"""The loop's order of events: observe with last step's mode, predict with the world's odometry."""

import numpy as np

from gazefg import Control
from gazefg.loop import run_episode
from gazefg.navigation import Navigator
from gazefg.policy import make_policy
from gazefg.sim.kinematic import KinematicWorld


class BlindParkedWorld(KinematicWorld):
    """Sees nothing and reports that the robot did not move, whatever it was told."""

    def observe(self, gaze):
        return []

    def apply(self, control, gaze):
        super().apply(control, gaze)
        return Control(0.0, 0.0)


def test_observations_use_last_steps_mode_and_the_first_uses_the_initial_mode(paper_config, rig):
    scenario = paper_config.scenarios[0]
    records = run_episode(KinematicWorld(scenario, rig), paper_config.make_belief(scenario, "ekf"),
                          make_policy("random", rig), Navigator(4), rig, steps=30, seed=4, initial_mode="c")
    assert records[0].observed_mode == "c"
    assert [r.observed_mode for r in records[1:]] == [r.decision.mode for r in records[:-1]]
    assert len({r.decision.mode for r in records}) > 2  # the random policy did switch
    # and the world really observed with those gazes (not only the record saying so)
    gazes = []

    class Spy(KinematicWorld):
        def observe(self, gaze):
            gazes.append(np.array(gaze))
            return super().observe(gaze)

    records = run_episode(Spy(scenario, rig), paper_config.make_belief(scenario, "ekf"), make_policy("random", rig),
                          Navigator(4), rig, steps=30, seed=4, initial_mode="c")
    for gaze, r in zip(gazes, records, strict=True):
        np.testing.assert_array_equal(gaze, rig.gaze(r.observed_mode))


def test_the_belief_is_predicted_with_the_odometry_not_the_command(paper_config, rig):
    scenario = paper_config.scenarios[0]
    belief = paper_config.make_belief(scenario, "ekf")
    prior = belief.landmarks()[0].copy()
    records = run_episode(BlindParkedWorld(scenario, rig), belief, make_policy("fixed", rig), Navigator(4), rig,
                          steps=10, seed=1)
    assert all(r.control[0] > 0 for r in records)  # the navigator kept commanding motion
    for r in records:
        np.testing.assert_allclose(r.means, prior, atol=1e-12)
        np.testing.assert_allclose(r.odom_pose, scenario.start, atol=1e-12)
    assert np.hypot(*(records[-1].true_pose[:2] - scenario.start[:2])) > 0.3  # the true robot did move
