"""Continuous gaze: the rig's gaze space, candidate rigs and shared draws, the continuous planner,
the loop, the study's pan travel, the environment's Box action and the config."""

from __future__ import annotations

import dataclasses
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from gazefg import Control, make_estimator
from gazefg.config import config_from_dict
from gazefg.continuous import ContinuousActivePolicy
from gazefg.envs import ENV_ID, GazeNavEnv, PolicyAgent
from gazefg.errors import ConfigError
from gazefg.rig import ContinuousGaze, Rig
from gazefg.study import RunSpec, episode, pan_travel_deg

from conftest import ROOT

DEG = np.pi / 180.0
SPACE = ContinuousGaze()
RIG = Rig.paper(continuous=SPACE)


def belief():
    return make_estimator("ekf", np.array([[1.5, 1.2], [2.0, -0.5], [3.0, 2.0]]),
                          np.array([np.eye(2) * 0.3, np.eye(2) * 0.5, np.eye(2) * 0.8]))


def continuous_config(paper_config, **policy):
    rig = dataclasses.replace(paper_config.rig, gaze="continuous")
    study = dataclasses.replace(paper_config.study, policies=["active", "active-continuous"])
    return dataclasses.replace(paper_config, rig=rig, study=study,
                               policies={**paper_config.policies, "active-continuous": policy})


def test_the_gaze_space_snaps_to_its_lattice_within_its_limits():
    g = SPACE.snap(np.array([10.4, -130.0, 99.6]) * DEG)
    np.testing.assert_allclose(g / DEG, [10.0, -100.0, 100.0], atol=1e-9)
    space = ContinuousGaze((-45 * DEG, 45 * DEG), 10 * DEG)
    np.testing.assert_allclose(space.snap(np.array([44.9, -44.9]) * DEG) / DEG, [40.0, -40.0], atol=1e-9)
    grid = SPACE.grid(25 * DEG) / DEG
    assert grid[0] == pytest.approx(-100) and grid[-1] == pytest.approx(100) and len(grid) == 9


@pytest.mark.parametrize(("limits", "resolution", "key"), [
    ((0.5, -0.5), DEG, "limits_rad"), ((-4.0, 1.0), DEG, "limits_rad"),
    ((-1.0, 1.0), 0.0, "resolution_rad"), ((-1.0, 1.0), 3.0, "rig.gaze_resolution_deg"),
])
def test_a_bad_gaze_space_names_its_key(limits, resolution, key):
    with pytest.raises(ConfigError) as caught:
        ContinuousGaze(limits, resolution)
    assert caught.value.key == key


def test_the_rig_takes_its_modes_or_with_continuous_gaze_any_gaze_within_the_limits():
    paper = Rig.paper()
    np.testing.assert_array_equal(paper.check_gaze(paper.gaze("d")), paper.gaze("d"))
    with pytest.raises(ConfigError, match="none of the modes"):
        paper.check_gaze(np.array([0.1, 0.0, 0.0]))
    np.testing.assert_allclose(RIG.check_gaze(np.array([10.2, 0.0, -30.0]) * DEG) / DEG, [10, 0, -30], atol=1e-9)
    with pytest.raises(ConfigError, match="beyond the pan limits"):
        RIG.check_gaze(np.array([0.0, 0.0, 120.0]) * DEG)
    with pytest.raises(ConfigError, match="3 finite pan angles"):
        RIG.check_gaze(np.array([0.0, np.nan, 0.0]))
    assert RIG.mode_of(RIG.gaze("f")) == "f" and RIG.mode_of(np.array([0.1, 0.0, 0.0])) is None
    with pytest.raises(ConfigError, match="beyond the pan limits"):
        Rig(RIG.cameras, {"wide": (0.0, 0.0, 2.0)}, continuous=SPACE)


def test_a_candidate_rig_scores_every_gaze_on_the_same_draws(rng):
    """Common random numbers: a gaze's gain does not depend on the other candidates, and equal
    gazes score equally; the gain itself is the MI (against independent draws, K = 6000)."""
    b = belief()
    gazes = np.array([[40, 0, -40], [0, 0, 0], [40, 0, -40], [60, 45, 30]]) * DEG
    many = b.information_gains([0, 1], RIG.candidates(gazes), 10, np.random.default_rng(3))
    alone = b.information_gains([0, 1], RIG.candidates(gazes[3:]), 10, np.random.default_rng(3))
    np.testing.assert_array_equal(many[:, 0], many[:, 2])
    np.testing.assert_array_equal(many[:, 3], alone[:, 0])
    independent = Rig(RIG.cameras, {"x": tuple(gazes[0]), "y": tuple(gazes[0])})
    twice = b.information_gains([0, 1], independent, 10, np.random.default_rng(3))
    assert not np.array_equal(twice[:, 0], twice[:, 1])  # the paper's modes draw apart
    shared = b.information_gains([0, 1], RIG.candidates(gazes), 6000, np.random.default_rng(4))
    apart = b.information_gains([0, 1], Rig(RIG.cameras, {f"m{i}": tuple(g) for i, g in enumerate(gazes)}),
                                6000, np.random.default_rng(5))
    np.testing.assert_allclose(shared, apart, rtol=0.08, atol=0.01)


def test_the_continuous_planner_is_at_least_as_good_as_every_mode_on_its_draws():
    policy = ContinuousActivePolicy(RIG)
    policy.reset(np.random.default_rng(0))
    b = belief()
    for t in range(4):
        d = policy.choose(b, Control(0.1, 0.05), 0)
        assert RIG.check_gaze(d.gaze) is not None and d.mode == RIG.mode_of(d.gaze)
        predicted = b.copy()
        predicted.predict(Control(0.1, 0.05), 1.0)
        gains = predicted.information_gains([0, 1], RIG.candidates(np.vstack((d.gaze, RIG.gazes))), 10,
                                            np.random.default_rng(policy.last_seed))
        reward = 0.7 * gains[0] + 0.3 * gains[1]
        assert d.gain_current[0] == pytest.approx(gains[0, 0]) and d.gain_next[0] == pytest.approx(gains[1, 0])
        if t == 0:  # no previous gaze, no travel cost: the reward itself is maximised
            assert d.switch_cost == 0.0 and reward[0] >= reward[1:].max() - 1e-12
        assert d.scores[0] == pytest.approx(reward[0] - d.switch_cost)


@pytest.mark.parametrize("method", ["grid", "cem"])
def test_both_searches_find_a_gaze_and_a_high_travel_cost_holds_it(method):
    b = belief()
    free = ContinuousActivePolicy(RIG, method=method)
    free.reset(np.random.default_rng(1))
    first = free.choose(b, Control(0.1, 0.0), 1).gaze
    held = ContinuousActivePolicy(RIG, method=method, zeta=100.0)
    held.reset(np.random.default_rng(1))
    held.choose(b, Control(0.1, 0.0), 0)
    start = held.previous_gaze.copy()
    for t in range(3):
        d = held.choose(b, Control(0.1, 0.1 * t), 1)
        np.testing.assert_array_equal(d.gaze, start)  # any move costs more than any information
    assert np.all(np.abs(first) <= 100 * DEG + 1e-9)
    np.testing.assert_allclose(first / DEG, np.round(first / DEG), atol=1e-9)  # on the 1° lattice


def test_the_continuous_planner_needs_a_continuous_rig_and_names_bad_parameters(paper_config):
    with pytest.raises(ConfigError, match='gaze = "continuous"'):
        ContinuousActivePolicy(Rig.paper())
    with pytest.raises(ConfigError) as caught:
        ContinuousActivePolicy(RIG, method="annealing")
    assert caught.value.key == "method"
    for bad, message in (({"samples": 0}, "samples: must be an integer in [1, 10000], got 0"),
                         ({"zeta": -0.5}, "zeta: must be in [0, 1000], got -0.5"),
                         ({"grid_deg": 0.0}, "grid_deg: must be in (0, 360] degrees, got 0.0"),
                         ({"elite": 9, "population": 8}, "elite: must be at most population (8), got 9")):
        with pytest.raises(ConfigError) as caught:
            ContinuousActivePolicy(RIG, **bad)
        assert str(caught.value) == message
    keep = r"studies/x\.toml: policies\.active-continuous\.keep: must be an integer in \[1, 1000\], got 0$"
    with pytest.raises(ConfigError, match=keep):
        config_from_dict({"study": {"scenarios": ["scenarios/prior-off.toml"], "policies": ["active-continuous"]},
                          "rig": {"gaze": "continuous"}, "policies": {"active-continuous": {"keep": 0}}},
                         str(ROOT / "studies" / "x.toml"))
    study = {"scenarios": ["scenarios/prior-off.toml"], "policies": ["active-continuous"]}
    with pytest.raises(ConfigError, match=r"policies\.active-continuous: needs a rig with continuous gaze"):
        config_from_dict({"study": study}, str(ROOT / "studies" / "x.toml"))
    with pytest.raises(ConfigError, match=r"rig\.gaze: must be one of modes, continuous \(did you mean 'continuous'"):
        config_from_dict({"study": study, "rig": {"gaze": "continous"}}, str(ROOT / "studies" / "x.toml"))


def test_a_continuous_run_pans_the_world_to_the_chosen_angles(paper_config):
    config = continuous_config(paper_config)
    config = dataclasses.replace(config, study=dataclasses.replace(config.study, steps=12))
    played = episode(config, RunSpec("prior-off", "active-continuous", "ekf", 0, 5))
    records = played.records
    assert any(r.decision.mode is None for r in records)  # gazes that are none of the modes
    for before, after in zip(records, records[1:]):
        np.testing.assert_array_equal(after.observed_gaze, before.gaze)
    expected = sum(np.abs(r.gaze - r.observed_gaze).sum() for r in records) / DEG
    assert pan_travel_deg(records) == pytest.approx(expected)


def test_the_env_of_continuous_gaze(paper_config):
    config = continuous_config(paper_config)
    env = gymnasium.make(ENV_ID, config=config, steps=20).unwrapped
    assert isinstance(env.action_space, gymnasium.spaces.Box) and env.action_space.shape == (3,)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env)
    seed = 21
    small = dataclasses.replace(config, study=dataclasses.replace(config.study, steps=20))
    played = episode(small, RunSpec("prior-off", "active-continuous", "ekf", 0, seed))
    env = GazeNavEnv(config, steps=20, terminate_at_goal=False)
    agent = PolicyAgent(env, "active-continuous")
    obs, _ = env.reset(seed=seed)
    for _ in range(20):
        obs, *_ = env.step(agent(obs))
    for mine, theirs in zip(env.records, played.records, strict=True):
        np.testing.assert_array_equal(mine.gaze, theirs.gaze)
        np.testing.assert_array_equal(mine.means, theirs.means)
    np.testing.assert_allclose(obs["gaze"], env.records[-1].gaze, atol=1e-6)
    env.reset(seed=1)
    env.step(np.array([3.0, -3.0, 0.5], dtype=np.float32))  # clipped to [-1, 1], scaled, on the lattice
    np.testing.assert_allclose(env.records[-1].gaze / DEG, [100.0, -100.0, 50.0], atol=1e-9)
    np.testing.assert_allclose(env.action_of(np.array([100, 0, -50]) * DEG), [1.0, 0.0, -0.5], atol=1e-7)


def test_the_bullet_world_refuses_pan_limits_beyond_its_joints(paper_config):
    from gazefg.sim.bullet import BulletWorld, robot_rig

    paper = robot_rig()
    rig = Rig(paper.cameras, dict(paper.modes), continuous=ContinuousGaze((-2.0, 2.0)))
    with pytest.raises(ConfigError) as caught:
        BulletWorld(paper_config.scenarios[0], rig)
    assert caught.value.key == "rig.pan_limits_deg"


def test_the_continuous_study_config_loads_and_its_script_reports_a_tiny_study(tmp_path):
    import subprocess
    import sys

    from gazefg.config import load_config
    from gazefg.study import run_study

    config = load_config(ROOT / "studies" / "continuous.toml")
    assert config.build_rig().continuous is not None and config.study.runs == 300
    small = dataclasses.replace(config, study=dataclasses.replace(config.study, runs=2, steps=4))
    run_study(small, tmp_path / "out", executor="inline", progress=False)
    done = subprocess.run([sys.executable, "studies/continuous.py", str(tmp_path / "out")], capture_output=True,
                          text=True, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert "| prior-off | active-continuous | 2 |" in done.stdout and "paired against the six modes" in done.stdout
    assert (tmp_path / "out" / "figures" / "gazes_prior-close_run0.png").is_file()
    missing = subprocess.run([sys.executable, "studies/continuous.py", str(tmp_path / "none")], capture_output=True,
                             text=True, cwd=ROOT)
    assert missing.returncode == 2 and missing.stderr.count("\n") == 1 and "holds no study results" in missing.stderr


def test_the_continuous_search_study_runs_both_gazes_on_the_particle_belief(tmp_path):
    """studies/continuous-search.toml: the continuous-gaze comparison on the joint particle belief with
    the search-aware navigation; a tiny version runs both policies."""
    from gazefg.config import load_config
    from gazefg.reporting import load_results
    from gazefg.study import run_study

    config = load_config(ROOT / "studies" / "continuous-search.toml")
    assert config.build_rig().continuous is not None and config.study.runs == 300
    assert config.study.estimators == ["particles-joint"] and config.study.policies == ["active", "active-continuous"]
    small = dataclasses.replace(config, study=dataclasses.replace(config.study, runs=1, steps=3),
                                scenarios=config.scenarios[:1])
    run_study(small, tmp_path, executor="inline", progress=False)
    runs = load_results(tmp_path).runs
    modes, angles = runs[("prior-off", "active", "particles-joint", 0)], runs[("prior-off", "active-continuous",
                                                                                "particles-joint", 0)]
    assert set(modes["mode"]) <= set("abcdef") and len(angles["gaze1_deg"]) == 3
