"""studies/estimators.toml runs (at small size) and its comparison report is complete."""

from __future__ import annotations

import numpy as np
import pytest

from gazefg.reporting.compare import comparison_table, landmark_errors, nees_band, report_comparison, seen_and_driving
from gazefg.config import load_config
from gazefg.reporting import load_results
from gazefg.study import run_study

from conftest import ROOT


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    config = load_config(ROOT / "studies" / "estimators.toml")
    assert config.study.estimators == ["ekf", "ekf-slam", "smoother"] and config.estimators["smoother"] == {"lag": 10}
    out = tmp_path_factory.mktemp("estimators")
    run_study(config, out, runs=2, executor="inline", progress=False)
    return load_results(out)


def test_the_band_is_the_chi_square_interval_of_the_mean():
    # Monte Carlo: averages of 20 χ²(2) draws fall inside the band 95 % of the time.
    rng = np.random.default_rng(0)
    means = rng.chisquare(2, size=(20000, 20)).mean(axis=1)
    low, high = nees_band(20)
    assert np.mean((means >= low) & (means <= high)) == pytest.approx(0.95, abs=0.005)


def test_nees_of_a_known_error():
    run = {"l1_x": np.array([1.0]), "l1_y": np.array([0.0]), "l1_true_x": np.array([1.3]),
           "l1_true_y": np.array([-0.4]), "l1_sxx": np.array([0.09]), "l1_sxy": np.array([0.0]),
           "l1_syy": np.array([0.04])}
    error, nees = landmark_errors(run, 1)
    np.testing.assert_allclose(error[0, 0], [0.3, -0.4])
    assert nees[0, 0] == pytest.approx(0.3**2 / 0.09 + 0.4**2 / 0.04)


def test_seen_and_driving_masks():
    run = {"t": np.arange(4.0), "seen": np.array(["", "2", "1;2", ""], dtype=object),
           "done": np.array([False, False, True, True])}
    seen, driving = seen_and_driving(run, 3)
    np.testing.assert_array_equal(seen, [[0, 0, 0], [0, 1, 0], [1, 1, 0], [1, 1, 0]])
    np.testing.assert_array_equal(driving, [True, True, False, False])


@pytest.mark.parametrize("name", ["nees", "rmse", "visits", "cost"])
def test_the_comparison_figures_clip_nothing_and_keep_their_legends_off_the_data(results, name, tmp_path,
                                                                                  monkeypatch):
    import gazefg.reporting.compare as compare
    from test_figures import assert_legends_off_the_data, assert_nothing_clipped, drawn

    figure = getattr(compare, f"{name}_figure")
    args = {"nees": ("prior-off",), "rmse": ("prior-off",), "visits": (comparison_table(results),), "cost": ()}[name]
    (fig,) = drawn(monkeypatch, lambda: figure(results, *args, tmp_path), module=compare)
    assert_nothing_clipped(fig)
    assert_legends_off_the_data(fig)


@pytest.mark.slow
def test_comparison_report(results, capsys):
    rows = comparison_table(results)
    assert len(rows) == 2 * 2 * 3
    for row in rows:
        assert row["runs"] == 2 and np.isfinite(row["anees"]) and np.isfinite(row["anees_observed"])
        assert row["rmse_m"] > 0 and row["sd_unobserved_median_m"] > 0
        assert sum(row[f"mode_{m}_pct"] for m in "abcdef") == pytest.approx(100.0)
        if row["estimator"] == "ekf":  # independent landmarks: the belief's entropy is the marginal sum
            assert row["final_entropy_mean"] == pytest.approx(row["final_marginal_entropy_mean"], abs=1e-6)
        else:  # joint: the shared pose makes the landmarks dependent, so the joint entropy is lower
            assert row["final_entropy_mean"] < row["final_marginal_entropy_mean"]
        pairs = row["only_reference_visited_all"] + row["only_this_visited_all"]
        assert row["reference"] == "ekf" and 0 <= pairs <= 2 and 0 < row["paired_p"] <= 1
        if row["estimator"] == "ekf":
            assert pairs == 0
    fixed = [r for r in rows if r["policy"] == "fixed"]
    assert all(r["mode_a_pct"] == 100.0 for r in fixed)
    written = report_comparison(results)
    names = {p.name for p in written}
    assert {"nees_prior-off.png", "rmse_prior-close.png", "visits.png", "cost.png", "estimators.md"} <= names
    assert all(p.stat().st_size > 0 for p in written)
    assert "estimators compared" in capsys.readouterr().out


@pytest.mark.parametrize("value, message", [("0", "lag: must be an integer >= 1"), ('"ten"', "lag: must be")])
def test_a_bad_lag_in_the_config_names_file_and_key(tmp_path, value, message):
    from gazefg.errors import ConfigError

    text = (ROOT / "studies" / "estimators.toml").read_text().replace("lag = 10", f"lag = {value}")
    (tmp_path / "scenarios").mkdir()
    for name in ("prior-off", "prior-close"):
        (tmp_path / "scenarios" / f"{name}.toml").write_text((ROOT / "studies" / "scenarios" / f"{name}.toml").read_text())
    (tmp_path / "est.toml").write_text(text)
    with pytest.raises(ConfigError, match=rf"est.toml: estimators.smoother.*{message}"):
        load_config(tmp_path / "est.toml")


def test_results_know_their_modes_step_and_estimators(results):
    assert results.mode_names == list("abcdef") and results.dt == 1.0
    assert results.estimators() == ["ekf", "ekf-slam", "smoother"]


@pytest.mark.slow
def test_the_comparison_reuses_the_summary_rows(results, monkeypatch):
    import gazefg.reporting.compare as compare
    from gazefg.reporting.tables import group_table

    rows = group_table(results)
    monkeypatch.setattr(compare, "group_table", lambda r: pytest.fail("the summary rows were computed again"))
    table = compare.comparison_table(results, rows)
    assert [(r["scenario"], r["policy"], r["estimator"]) for r in table] == \
        [(r["scenario"], r["policy"], r["estimator"]) for r in rows]
