"""The one part builder (gazefg.parts): a study's run and the robot's mission get the same parts from
the same settings, and a part's error names the file and its table."""

import tomllib

import numpy as np
import pytest

from gazefg.errors import ConfigError
from gazefg.estimators.ekf import EkfBelief
from gazefg.navigation import NavigationConfig, Navigator
from gazefg.parts import Choice, PartSettings, build_parts
from gazefg.policy import ActivePolicy
from gazefg.sim.kinematic import KinematicWorld

from conftest import ROOT


def _robot_config(tmp_path, extra: str = ""):
    from gazefg.hw.config import EXAMPLE, robot_config_from_dict

    (tmp_path / "course.toml").write_text((ROOT / "studies/scenarios/prior-off.toml").read_text())
    text = EXAMPLE.replace("[policy]\n", "[policy]\nsamples = 7\n").replace("speed = 0.1 ", "speed = 0.15") + extra
    return robot_config_from_dict(tomllib.loads(text), file=str(tmp_path / "robot.toml"), base_dir=tmp_path)


def test_the_study_and_the_robot_build_the_same_parts_from_the_same_settings(paper_config, tmp_path):
    robot = _robot_config(tmp_path, "\n[noise]\ncontrol_var = [0.02, 0.03]\n")
    mission = build_parts(robot.settings, robot.scenario, robot.rig(), robot.estimator, robot.policy)
    study = build_parts(PartSettings("s.toml", 1.0, np.diag([0.02, 0.03]), NavigationConfig(speed=0.15)),
                        paper_config.scenario("prior-off"), paper_config.build_rig(), Choice("ekf"),
                        Choice("active", {"samples": 7}), Choice("kinematic"))
    assert mission.world is None and isinstance(study.world, KinematicWorld)
    for parts in (mission, study):
        assert isinstance(parts.belief, EkfBelief) and isinstance(parts.policy, ActivePolicy)
        assert isinstance(parts.navigator, Navigator)
        assert parts.policy.samples == 7 and parts.navigator.speed == 0.15 and parts.navigator.dt == 1.0
        np.testing.assert_array_equal(parts.belief.control_cov, np.diag([0.02, 0.03]))
    np.testing.assert_array_equal(mission.belief.landmarks()[0], study.belief.landmarks()[0])


def test_a_study_run_is_built_by_build_parts(paper_config, monkeypatch):
    import gazefg.study as study

    calls = []
    original = study.build_parts
    monkeypatch.setattr(study, "build_parts", lambda *a, **k: calls.append(a) or original(*a, **k))
    spec = study.plan_runs(paper_config, runs=1)[0]
    study.episode(paper_config, study.RunSpec(spec.scenario, spec.policy, spec.estimator, 0, spec.seed))
    assert [c[3] for c in calls] == [Choice("ekf", {}, "estimators.ekf")]
    assert calls[0][4] == Choice("active", paper_config.policies["active"], "policies.active")
    assert calls[0][5] == Choice("kinematic", paper_config.worlds["kinematic"], "worlds.kinematic")


@pytest.mark.parametrize("choice, at", [(Choice("active", {"samples": 0}, "policies.active"), "policies.active"),
                                        (Choice("active", {"samples": 0}, "policy"), "policy")])
def test_a_part_that_refuses_its_parameters_is_named_by_file_and_table(paper_config, choice, at):
    settings = PartSettings("my.toml", 1.0, np.eye(2) * 0.01, NavigationConfig())
    with pytest.raises(ConfigError, match=rf"^my\.toml: {at}\.samples: must be an integer in \[1, 10000\], got 0$"):
        build_parts(settings, paper_config.scenarios[0], paper_config.build_rig(), Choice("ekf"), choice)


def test_a_world_is_closed_when_a_later_part_fails(paper_config, monkeypatch):
    closed = []
    monkeypatch.setattr(KinematicWorld, "close", lambda self: closed.append(self), raising=False)
    settings = PartSettings("my.toml", 1.0, np.eye(2) * 0.01, NavigationConfig())
    with pytest.raises(ConfigError, match=r"^my\.toml: policy\.k: policy 'active' has no parameter 'k'"):
        build_parts(settings, paper_config.scenarios[0], paper_config.build_rig(), Choice("ekf"),
                    Choice("active", {"k": 1}, "policy"), Choice("kinematic"))
    assert len(closed) == 1


@pytest.mark.parametrize("estimator", ["ekf", "particles-joint"])
def test_the_estimators_predict_with_odometry_var_and_the_world_keeps_q(paper_config, estimator):
    """``[motion] odometry_var`` is the estimators' process noise; the world still executes Q. Unset,
    both are Q (the paper). A prediction with it spreads the belief by its covariance, not by Q's."""
    from gazefg.config import config_from_dict
    from gazefg.types import Control

    data = {"study": {"scenarios": ["scenarios/prior-off.toml"]},
            "motion": {"control_var": [0.01, 0.01], "odometry_var": [1e-4, 4e-4]}}
    for odometry, q_belief in ((True, np.diag([1e-4, 4e-4])), (False, np.diag([0.01, 0.01]))):
        if not odometry:
            del data["motion"]["odometry_var"]
        config = config_from_dict(data, str(ROOT / "studies" / "x.toml"))
        parts = build_parts(config.settings, config.scenarios[0], config.build_rig(), Choice(estimator),
                            Choice("active"), Choice("kinematic"))
        np.testing.assert_array_equal(parts.world.control_cov, np.diag([0.01, 0.01]))
        np.testing.assert_array_equal(parts.belief.control_cov, q_belief)
        before = parts.belief.landmarks()[1][0]
        parts.belief.predict(Control(0.1, 0.0), 1.0)
        grown = np.trace(parts.belief.landmarks()[1][0] - before)
        assert (grown < 0.01) if odometry else (grown > 0.02)
