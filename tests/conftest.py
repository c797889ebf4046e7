"""Shared fixtures: the paper's rig, scenarios and config."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gazefg import Rig
from gazefg.config import load_config

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "studies" / "paper.toml"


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
