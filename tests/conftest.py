"""Shared fixtures: the paper's rig, scenarios and config; the hypothesis profiles."""

from __future__ import annotations

import os
import subprocess
import sys
from datetime import timedelta
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from gazefg import Rig
from gazefg.config import load_config

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "studies" / "paper.toml"

# The config fuzzing's profiles (tests/test_config_fuzz.py, docs/reliability.md#config-fuzzing), chosen by
# HYPOTHESIS_PROFILE (or pytest's --hypothesis-profile). "default", the suite's: 60 examples a test,
# derandomised (the same examples every run), no time limit on an example (a busy machine is slow, not
# wrong). "long": 10 000 fresh random examples a test, and an example that takes over 30 s fails as a hang.
_QUIET = {"database": None, "suppress_health_check": [HealthCheck.too_slow, HealthCheck.function_scoped_fixture]}
settings.register_profile("default", max_examples=60, derandomize=True, deadline=None, **_QUIET)
settings.register_profile("long", max_examples=10_000, derandomize=False, deadline=timedelta(seconds=30),
                          print_blob=True, **_QUIET)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))


def run_cli(*args: str) -> subprocess.CompletedProcess:
    """``python -m gazefg.cli ARGS`` from the repository root, its output captured."""
    return subprocess.run([sys.executable, "-m", "gazefg.cli", *args], capture_output=True, text=True, cwd=ROOT)


@pytest.fixture
def rig() -> Rig:
    return Rig.paper()


@pytest.fixture(scope="session")
def paper_config():
    return load_config(PAPER)


@pytest.fixture
def mixed_landmark_study(paper_config, tmp_path) -> Path:
    """A finished study in ``tmp_path`` of a two-landmark scenario ("two") beside the paper's
    four-landmark prior-off: the fixed policy, one run each, five steps (inline)."""
    from dataclasses import replace

    from gazefg.scenario import scenario_from_dict
    from gazefg.study import run_study

    two = scenario_from_dict({"name": "two", "landmark": [
        {"true": [1.0, 0.0], "prior_mean": [1.0, 0.1], "prior_var": 0.1},
        {"true": [2.0, 0.5], "prior_mean": [2.0, 0.4], "prior_var": 0.1}]})
    config = replace(paper_config, scenarios=(two, paper_config.scenarios[0]),
                     study=replace(paper_config.study, steps=5, policies=["fixed"]))
    run_study(config, tmp_path, runs=1, executor="inline", progress=False)
    return tmp_path


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


def central_difference(f, x, eps=1e-6) -> np.ndarray:
    """Jacobian of ``f`` at ``x`` by central differences (columns: the entries of ``x``)."""
    x = np.asarray(x, dtype=float)
    cols = []
    for i in range(len(x)):
        dx = np.zeros_like(x)
        dx[i] = eps
        cols.append((np.asarray(f(x + dx)) - np.asarray(f(x - dx))) / (2 * eps))
    return np.stack(cols, axis=-1)
