"""The kinematic world: SPEC.md's motion and sensor models applied to a true robot and true landmarks.

The executed control is drawn from N(û, Q) each step; observations come from the rig's cones and the
analytic sensor models with their noise. The estimator gets the *commanded* control as odometry, as
in the paper's simulation.
"""

from __future__ import annotations

import numpy as np

from ..models import PAPER_CONTROL_COV, executed_control, pose_step, to_robot_frame
from ..belief import check_control_cov
from ..rig import Rig
from ..scenario import Scenario
from ..types import Control, Observation
from ..world import Truth, VisitTracker

__all__ = ["KinematicWorld"]


class KinematicWorld:
    """A unicycle robot among point landmarks.

    Args:
        scenario: start pose and true landmark positions.
        rig: the cameras (cones) and the sensor noise of what they measure.
        control_cov: Q, covariance of the executed control around the commanded one, (2, 2).
        dt: step length, s.
        visit_radius: a landmark is visited once the true robot is this close to it, m.
    """

    def __init__(self, scenario: Scenario, rig: Rig, control_cov: np.ndarray = PAPER_CONTROL_COV,
                 dt: float = 1.0, visit_radius: float = 0.3):
        self.scenario = scenario
        self.rig = rig
        self.control_cov = check_control_cov(control_cov)
        self.dt = float(dt)
        self.visit_radius = float(visit_radius)
        self.reset(0)

    def reset(self, seed: int) -> None:
        # Separate streams for motion and observation noise: the same seed gives the same true motion
        # whatever was observed (common random numbers across estimators and policies).
        motion, sensing = np.random.SeedSequence([int(seed), 0]).spawn(2)
        self._motion_rng = np.random.default_rng(motion)
        self._sensing_rng = np.random.default_rng(sensing)
        self.pose = np.array(self.scenario.start, dtype=float)
        self._visits = VisitTracker(self.scenario.landmarks, self.visit_radius)
        self._visits.update(self.pose)

    def observe(self, gaze: np.ndarray) -> list[Observation]:
        points = to_robot_frame(self.scenario.landmarks, self.pose)
        return self.rig.observe(points, gaze, self._sensing_rng)

    def apply(self, control: Control, gaze: np.ndarray) -> Control:
        # Always draw, so the noise of step t is the same whether or not the robot stopped earlier.
        executed = executed_control(control, self.control_cov, self._motion_rng.standard_normal(2))
        self.pose = pose_step(self.pose, executed.v, executed.omega, self.dt)
        self._visits.update(self.pose)
        return control

    def truth(self) -> Truth:
        return Truth(self.pose.copy(), self.scenario.landmarks.copy(), self._visits.visited.copy())

    def step_info(self) -> dict[str, float | int | str]:
        return {}

    def close(self) -> None:
        pass
