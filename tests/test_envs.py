"""The Gymnasium environment: the API contract, the same episode as a study's run, rewards, spaces."""

from __future__ import annotations

import dataclasses
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import gazefg.envs
from gazefg.config import load_config
from gazefg.envs import ENV_ID, FlatObservation, GazeNavEnv, PolicyAgent, random_agent
from gazefg.errors import ConfigError
from gazefg.estimators import ESTIMATORS
from gazefg.models import gaussian_entropy
from gazefg.policy import POLICIES
from gazefg.study import RunSpec, episode

from conftest import PAPER, ROOT


def play(env, agent, seed: int, limit: int = 10_000):
    """One episode: (observations, rewards, infos, terminated, truncated)."""
    obs, info = env.reset(seed=seed)
    observations, rewards, infos = [obs], [], [info]
    for _ in range(limit):
        obs, reward, terminated, truncated, info = env.step(agent(obs))
        observations.append(obs)
        rewards.append(reward)
        infos.append(info)
        if terminated or truncated:
            return observations, rewards, infos, terminated, truncated
    raise AssertionError("the episode did not end")


@pytest.mark.parametrize("reward", ["information", "visits", "expected"])
def test_check_env_is_clean(paper_config, reward):
    env = gymnasium.make(ENV_ID, config=paper_config, reward=reward, steps=30, render_mode="rgb_array").unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a warning of the checker fails the test
        check_env(env, skip_render_check=False)


def test_registered_and_made_by_id():
    assert ENV_ID in gymnasium.registry
    env = gymnasium.make(ENV_ID, config=str(PAPER), scenario="prior-close", steps=5)
    assert env.unwrapped.scenario.name == "prior-close"
    env.reset(seed=1)
    env.step(env.action_space.sample())
    env.close()


@pytest.mark.parametrize("scenario", ["prior-off", "prior-close"])
def test_the_active_policy_through_the_env_plays_the_run_of_gazefg_run(paper_config, scenario):
    """``gazefg run --seed s`` (study.episode of a one-run spec with seed s) and the env with the
    active agent, reset with seed s, play the same episode: every step's gaze, pose and belief."""
    seed = 12345
    played = episode(paper_config, RunSpec(scenario, "active", "ekf", 0, seed))
    env = GazeNavEnv(paper_config, scenario=scenario, terminate_at_goal=False)
    agent = PolicyAgent(env, "active")
    _, _, infos, terminated, truncated = play(env, agent, seed)
    assert truncated and not terminated and len(env.records) == len(played.records) == paper_config.study.steps
    for mine, theirs in zip(env.records, played.records, strict=True):
        assert mine.observed_mode == theirs.observed_mode and mine.decision.mode == theirs.decision.mode
        assert mine.seen == theirs.seen and mine.current == theirs.current and mine.done == theirs.done
        np.testing.assert_array_equal(mine.true_pose, theirs.true_pose)
        np.testing.assert_array_equal(mine.means, theirs.means)
        np.testing.assert_array_equal(mine.covs, theirs.covs)
        assert mine.entropy == theirs.entropy
    np.testing.assert_array_equal(infos[-1]["visited"], played.truth.visited)
    # the scores the agent's policy computed are the run's
    np.testing.assert_array_equal(agent.decision.scores, played.records[-1].decision.scores)


def test_terminated_once_the_last_landmark_is_reached_and_a_prefix_of_the_run(paper_config):
    seed = 7
    played = episode(paper_config, RunSpec("prior-close", "active", "ekf", 0, seed))
    env = GazeNavEnv(paper_config, scenario="prior-close")
    _, _, infos, terminated, truncated = play(env, PolicyAgent(env, "active"), seed)
    done_at = next(r.t for r in played.records if r.done)  # the first step the navigator reports done
    assert terminated and not truncated and len(env.records) == done_at
    assert [r.decision.mode for r in env.records] == [r.decision.mode for r in played.records[:done_at]]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)


def test_seeding_is_reproducible(paper_config):
    env = GazeNavEnv(paper_config, steps=40)
    agent = random_agent(env, 3)
    first = play(env, agent, seed=5)
    agent = random_agent(env, 3)
    again = play(env, agent, seed=5)
    assert first[1] == again[1]
    for a, b in zip(first[0], again[0], strict=True):
        assert all(np.array_equal(a[k], b[k]) for k in a)
    # unseeded resets continue the generator of the last seed: reproducible too
    seeds = [env.reset()[1]["seed"] for _ in range(3)]
    env.reset(seed=5)
    assert [env.reset()[1]["seed"] for _ in range(3)] == seeds and len(set(seeds)) == 3
    other = play(env, random_agent(env, 3), seed=6)
    assert other[1] != first[1]


def test_the_information_reward_is_the_entropy_the_update_removed(paper_config):
    """Independent truth: the estimator's own entropy before and after the update of each step."""
    env = GazeNavEnv(paper_config, zeta=0.0, steps=25)
    obs, _ = env.reset(seed=2)
    stepper = env.stepper
    rewards = []
    for t in range(25):
        scored = [stepper.navigator.current, stepper.navigator.current + 1]
        mode = t % 6
        twin = stepper.belief.copy()
        obs, reward, *_ = env.step(mode)
        twin.predict(_odometry(env), env.dt)
        before = gaussian_entropy(twin.landmarks()[1][scored])
        after = gaussian_entropy(stepper.belief.landmarks()[1][scored])
        assert reward == pytest.approx(0.7 * (before[0] - after[0]) + 0.3 * (before[1] - after[1]), abs=1e-9)
        rewards.append(reward)
    assert max(rewards) > 0.1 and min(rewards) >= -1e-9  # some looks informed, none cost information


def _odometry(env):
    """The kinematic world predicts with the commanded control: the step's record holds it."""
    from gazefg import Control

    return Control(*env.records[-1].control)


def test_the_switching_and_wear_costs(paper_config):
    env = GazeNavEnv(paper_config, reward="visits", zeta=0.5, wear_per_deg=0.01, steps=10)
    env.reset(seed=0)
    names = env.rig.mode_names
    rewards = [env.step(names.index(m))[1] for m in ("b", "b", "a", "d")]
    # first decision: no switching cost (the paper's g at t = 0) but the wear of a→b's 40°; then
    # b→b free; b→a: ζ + 40°·wear; a→d: ζ + 80°·wear. No landmark is reached in four steps.
    assert rewards == pytest.approx([-0.4, 0.0, -0.5 - 0.4, -0.5 - 0.8])


def test_the_visits_reward_counts_each_landmark_once(paper_config):
    env = GazeNavEnv(paper_config, reward="visits", zeta=0.0)
    _, rewards, infos, terminated, _ = play(env, PolicyAgent(env, "active"), seed=11)
    assert sum(rewards) == infos[-1]["visited"].sum() == 4 and set(rewards) == {0.0, 1.0}


def test_the_expected_reward_is_the_active_policys_score_of_the_action(paper_config):
    env = GazeNavEnv(paper_config, reward="expected", samples=400, steps=20)
    agent = PolicyAgent(env, "active", samples=400)
    obs, _ = env.reset(seed=3)
    chosen, other = [], []
    for _ in range(20):
        action = agent(obs)
        scores = agent.decision.scores
        obs, reward, *_ = env.step(action)
        chosen.append((reward, scores[action]))
        other.append(scores)
    # two Monte-Carlo estimates (independent draws) of the same expected reward, K = 400
    reward, score = np.array(chosen).T
    assert np.abs(reward - score).max() < 0.05 + 0.1 * np.abs(score).max()
    assert np.corrcoef(reward, score)[0, 1] > 0.95


@pytest.mark.parametrize("name", ESTIMATORS.names())
def test_every_registered_estimator_works(paper_config, name):
    env = GazeNavEnv(paper_config, estimator=name, steps=6)
    _, rewards, infos, _, truncated = play(env, random_agent(env, 0), seed=1)
    assert truncated and len(rewards) == 6 and np.all(np.isfinite(rewards))
    assert env.records[-1].means.shape == (4, 2)


def test_the_bullet_world_works_and_plays_the_studys_run():
    config = load_config(ROOT / "studies" / "paper-bullet.toml")
    small = {**config.worlds["bullet"], "resolution": [64, 48], "distractors": 0}
    config = dataclasses.replace(config, worlds={"bullet": small}, study=dataclasses.replace(config.study, steps=3))
    played = episode(config, RunSpec("prior-off", "active", "ekf", 0, 1))
    env = GazeNavEnv(config, scenario="prior-off", render_mode="rgb_array")
    try:
        _, rewards, infos, _, truncated = play(env, PolicyAgent(env, "active"), seed=1)
        assert truncated and len(env.records) == 3
        for mine, theirs in zip(env.records, played.records, strict=True):
            np.testing.assert_array_equal(mine.true_pose, theirs.true_pose)
            np.testing.assert_array_equal(mine.means, theirs.means)
            assert mine.decision.mode == theirs.decision.mode
        assert env.render().shape == (480, 480, 3)
    finally:
        env.close()


def continuous(config):
    """``config`` with ``[rig] gaze = "continuous"``."""
    return dataclasses.replace(config, rig=dataclasses.replace(config.rig, gaze="continuous"))


@pytest.mark.parametrize("name", POLICIES.names())
def test_every_registered_policy_acts_in_the_env(paper_config, name):
    """In an env of continuous gaze (every policy can act there: a mode is a gaze too)."""
    env = GazeNavEnv(continuous(paper_config), steps=8)
    agent = PolicyAgent(env, name)
    _, _, _, _, truncated = play(env, agent, seed=4)
    assert truncated and len(agent.t_decide_ms) == 8
    for r in env.records:
        assert env.action_space.contains(env.action_of(r.gaze))
        assert r.decision.mode in (*env.rig.mode_names, None)


def test_the_policy_agent_resets_its_policy_with_each_episode(paper_config):
    env = GazeNavEnv(paper_config, steps=12)
    agent = PolicyAgent(env, "random")
    play(env, agent, seed=9)
    first = [r.decision.mode for r in env.records]
    play(env, agent, seed=9)
    assert [r.decision.mode for r in env.records] == first


def test_the_flat_observation_names_its_entries(paper_config):
    env = FlatObservation(GazeNavEnv(paper_config, steps=5))
    flat, _ = env.reset(seed=0)
    assert flat.shape == env.observation_space.shape == (len(env.feature_names),)
    obs = env.unwrapped._observation()
    named = dict(zip(env.feature_names, flat))
    assert named["current_cov[1,1]"] == pytest.approx(obs["current_cov"][1, 1])
    assert named["next_mean[0]"] == pytest.approx(obs["next_mean"][0])
    assert named[f"gaze={obs['gaze']}"] == 1 and sum(named[f"gaze={m}"] for m in range(6)) == 1
    assert named["landmark=0"] == 1


def test_the_frame_shows_the_chosen_gaze(paper_config):
    env = GazeNavEnv(paper_config, steps=5, render_mode="rgb_array")
    env.reset(seed=0)
    frames = []
    for mode in ("b", "d"):
        env.step(env.rig.mode_names.index(mode))
        frames.append(env.render())
    assert all(f.shape == (480, 480, 3) and f.dtype == np.uint8 for f in frames)
    assert np.mean(np.any(frames[0] != frames[1], axis=-1)) > 0.02  # the cones moved
    assert GazeNavEnv(paper_config).render() is None  # no render mode


def test_vector_envs_of_eight_copies_run(paper_config):
    def make(i):
        return lambda: GazeNavEnv(str(PAPER), scenario=("prior-off", "prior-close")[i % 2], steps=5)

    sync = gymnasium.vector.SyncVectorEnv([make(i) for i in range(8)])
    obs, _ = sync.reset(seed=list(range(8)))
    assert obs["current_mean"].shape == (8, 2)
    for _ in range(5):
        obs, rewards, terminated, truncated, infos = sync.step(sync.action_space.sample())
    assert truncated.all() and rewards.shape == (8,)
    sync.close()
    sync_rewards = rewards
    asynchronous = gymnasium.vector.AsyncVectorEnv([make(i) for i in range(8)])
    try:
        asynchronous.reset(seed=list(range(8)))
        sync = gymnasium.vector.SyncVectorEnv([make(i) for i in range(8)])
        sync.reset(seed=list(range(8)))
        for t in range(5):
            actions = np.full(8, t % 6)
            a = asynchronous.step(actions)
            s = sync.step(actions)
            np.testing.assert_array_equal(a[1], s[1])  # the same rewards in the subprocesses
        assert a[3].all() and np.array_equal(a[2], s[2])
        sync.close()
    finally:
        asynchronous.close()
    assert sync_rewards.shape == (8,)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"reward": "visit"}, "reward: unknown reward 'visit' (did you mean 'visits'?)"),
    ({"estimator": "ekff"}, "estimator: unknown estimator 'ekff' (did you mean 'ekf'?)"),
    ({"scenario": "prior-of"}, "no scenario 'prior-of' (did you mean 'prior-off'?)"),
    ({"zeta": -1.0}, "zeta: must be in [0, 1000], got -1.0"),
    ({"travel_deg": float("inf")}, "travel_deg: must be finite, got inf"),
    ({"samples": 0}, "samples: must be an integer in [1, 10000], got 0"),
    ({"steps": 0}, "steps: must be an integer in [1, 100000], got 0"),
    ({"render_mode": "human"}, "render_mode: must be None or 'rgb_array'"),
])
def test_bad_arguments_are_one_clear_error(paper_config, kwargs, message):
    with pytest.raises(ConfigError) as caught:
        GazeNavEnv(paper_config, **kwargs)
    assert message in str(caught.value)


def test_stepping_out_of_turn_and_bad_actions(paper_config):
    env = GazeNavEnv(paper_config, steps=3)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    for bad in (6, -1):
        with pytest.raises(ValueError, match="mode index"):
            env.step(bad)


def test_the_search_aware_parts_through_the_env_play_the_run_of_gazefg_run(paper_config):
    """The lookahead planner on the joint particle belief with the search-aware navigator: the env
    (its belief seeded from the episode's seed, the planner handed the live navigator) plays the
    study's episode of that seed step for step."""
    import dataclasses

    seed = 99
    nav = dataclasses.replace(paper_config.navigation, target="peak", reach="mass", steer="pursuit")
    config = dataclasses.replace(paper_config, navigation=nav, study=dataclasses.replace(paper_config.study, steps=12),
                                 estimators={"particles-joint": {"poses": 8, "particles": 32}},
                                 policies={"lookahead": {"samples": 4, "horizon": 2, "outcomes": 1, "branch": 2}})
    played = episode(config, RunSpec("prior-off", "lookahead", "particles-joint", 0, seed))
    env = GazeNavEnv(config, scenario="prior-off", estimator="particles-joint", terminate_at_goal=False)
    play(env, PolicyAgent(env, "lookahead"), seed)
    for mine, theirs in zip(env.records, played.records, strict=True):
        assert mine.decision.mode == theirs.decision.mode
        np.testing.assert_array_equal(mine.means, theirs.means)
        np.testing.assert_array_equal(mine.true_pose, theirs.true_pose)
