"""The paper's claims, reproduced by the replication study over 30 runs per policy, for the default
study seed and one other seed (chosen before the first measurement, never tuned)."""

import numpy as np
import pytest

from gazefg.study import run_study

OTHER_SEED = 1


@pytest.fixture(scope="module", params=[None, OTHER_SEED], ids=["default-seed", f"seed-{OTHER_SEED}"])
def results(request, paper_config, tmp_path_factory):
    out = tmp_path_factory.mktemp("replication")
    return run_study(paper_config, out, runs=30, seed=request.param, executor="process", jobs=2, progress=False)


def rate(rows, scenario, policy):
    chosen = [r for r in rows if r["scenario"] == scenario and r["policy"] == policy]
    assert len(chosen) == 30
    return np.mean([r["visited_all"] == "true" for r in chosen]), np.mean([r["final_entropy"] for r in chosen])


@pytest.mark.slow
def test_prior_off_active_finds_the_landmarks_fixed_does_not(results):
    active, h_active = rate(results, "prior-off", "active")
    fixed, h_fixed = rate(results, "prior-off", "fixed")
    assert active >= 0.70, f"active visited all four in {active:.0%} of runs"
    assert fixed <= 0.35, f"fixed visited all four in {fixed:.0%} of runs"
    assert h_active < h_fixed


@pytest.mark.slow
def test_prior_close_active_is_no_worse(results):
    active, _ = rate(results, "prior-close", "active")
    fixed, _ = rate(results, "prior-close", "fixed")
    assert round(active * 30) >= round(fixed * 30) - 1
