"""The one place a run's parts are built from a config: belief, policy, world and navigator.

A study config and a robot config spell their settings differently, but both describe the parts
the same way — a :class:`Choice` (a registered name and its config keys) per estimator, policy and
world, and :class:`PartSettings` (step length, control noise, the navigator's settings) — and both
build them here: a study's run and the robot's mission get the same objects from the same settings.
A constructor's :class:`~gazefg.errors.ConfigError` comes back naming the file and the part's table.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .belief import Belief
from .errors import ConfigError
from .navigation import NavigationConfig, Navigator
from .policy import Policy
from .rig import Rig
from .scenario import Scenario
from .world import World

__all__ = ["Choice", "PartSettings", "Parts", "build_parts", "make_belief", "make_policy", "make_world",
           "make_navigator"]


@dataclass(frozen=True)
class Choice:
    """A registered part chosen by name, with its config keys (already typed and checked).

    Attributes:
        name: the registered name (``"ekf"``, ``"active"``, ``"kinematic"``).
        params: its constructor keywords from the file.
        at: the key of its table in the file (``"estimators.ekf"``, ``"policy"``), for errors.
    """

    name: str
    params: Mapping[str, Any] = field(default_factory=dict)
    at: str = ""


@dataclass(frozen=True, eq=False)
class PartSettings:
    """What the parts take from the config besides their own tables.

    Attributes:
        file: the config file, for errors.
        dt: step length, s.
        control_cov: Q, covariance of the executed (v, ω) around the commanded one, (2, 2).
        navigation: the navigator's settings.
        navigation_at: the key of the navigator's table in the file.
        odometry_cov: the process noise the estimator predicts with, (2, 2); None: ``control_cov``.
    """

    file: str
    dt: float
    control_cov: np.ndarray
    navigation: NavigationConfig
    navigation_at: str = "navigation"
    odometry_cov: np.ndarray | None = None


@dataclass(eq=False)
class Parts:
    """The parts of one run: what :func:`gazefg.loop.run_episode` plays (``world`` is ``None`` where
    the caller supplies it, as the robot does with its devices)."""

    rig: Rig
    belief: Belief
    policy: Policy
    navigator: Navigator
    world: World | None = None


def _located(settings: PartSettings, at: str, build):
    try:
        return build()
    except ConfigError as exc:
        raise exc.within(settings.file, at or None) from None


def make_belief(settings: PartSettings, scenario: Scenario, estimator: Choice,
                rng: np.random.Generator | None = None) -> Belief:
    """The estimator of ``estimator`` with ``scenario``'s prior (robot frame at the start); ``rng``,
    if given, is passed to an estimator that draws (the caller derives it from the run's seed)."""
    from .estimators import make_estimator

    means, covs = scenario.robot_frame_prior()
    context = {} if rng is None else {"rng": rng}
    q = settings.control_cov if settings.odometry_cov is None else settings.odometry_cov
    return _located(settings, estimator.at, lambda: make_estimator(
        estimator.name, means, covs, control_cov=q, **context, **estimator.params))


def make_policy(settings: PartSettings, rig: Rig, policy: Choice) -> Policy:
    """The policy of ``policy`` for ``rig``."""
    from .policy import make_policy as make

    return _located(settings, policy.at, lambda: make(policy.name, rig, settings.dt, **policy.params))


def make_world(settings: PartSettings, scenario: Scenario, rig: Rig, world: Choice) -> World:
    """The simulated world of ``world`` for ``scenario``."""
    from .sim import WORLDS

    return _located(settings, world.at, lambda: WORLDS.make(
        world.name, scenario, rig=rig, control_cov=settings.control_cov, dt=settings.dt, **world.params))


def make_navigator(settings: PartSettings, scenario: Scenario) -> Navigator:
    """The navigator over ``scenario``'s landmark sequence."""
    params = dataclasses.asdict(settings.navigation)
    return _located(settings, settings.navigation_at,
                    lambda: Navigator(scenario.n_landmarks, dt=settings.dt, **params))


def build_parts(settings: PartSettings, scenario: Scenario, rig: Rig, estimator: Choice, policy: Choice,
                world: Choice | None = None, rng: np.random.Generator | None = None) -> Parts:
    """Every part of a run on ``scenario`` with ``rig``: belief (with ``rng``, see :func:`make_belief`),
    policy, navigator and — if ``world`` is given — the simulated world (built first, and closed
    again if a later part fails)."""
    built_world = None if world is None else make_world(settings, scenario, rig, world)
    try:
        return Parts(rig, make_belief(settings, scenario, estimator, rng), make_policy(settings, rig, policy),
                     make_navigator(settings, scenario), built_world)
    except BaseException:
        if built_world is not None:
            built_world.close()
        raise
