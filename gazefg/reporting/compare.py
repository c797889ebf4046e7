"""The estimator comparison of a study: consistency, error, visits, entropy, modes and cost.

Drawn from a study's saved results (the step table keeps each landmark's belief mean and covariance
and its true robot-frame position at every step), for studies that ran more than one estimator:

- **NEES** of landmark j at step t, ``e_jᵀ Σ_j⁻¹ e_j`` with ``e_j`` the robot-frame error of its
  belief mean. For a consistent estimator it is χ²(2)-distributed; its average over R independent
  runs lies in ``[χ²₀.₀₂₅(2R)/R, χ²₀.₉₇₅(2R)/R]`` 95 % of the time (the band in the figures).
  Above the band: overconfident.
  The table splits it: landmarks already *seen* while the robot drives (how honest the belief is
  about what it has observed; χ²(2) exceeds χ²₀.₉₇₅ 2.5 % of the time), and landmarks not yet seen
  (their NEES reflects the scenario's prior — "prior-off" puts two priors 2 σ off on purpose — and
  their spread √tr Σ shows how far the motion error has blurred them). Steps after the robot has
  parked at the last landmark are left out of both: it keeps looking at a landmark a few centimetres
  away, where a bearing says next to nothing about range and every estimator's linearisation fails.
- **RMSE** of the landmark positions, robot frame, over runs and landmarks, at each step.
- visits (also run by run against the first estimator of the study: with common random numbers
  the runs pair up, and the discordant pairs get an exact sign test), first sightings, final
  entropy, the chosen-mode distribution and per-step cost (median and 95th percentile
  milliseconds of estimation and of the decision, CPU time as the loop records it).

The belief's entropy is the estimator's own: the sum of the marginal entropies for the independent
EKF, the joint entropy for the joint estimators (lower by the information the landmarks share).
The table gives the sum of the marginal entropies for every estimator as well, which compares like
with like.
"""

from __future__ import annotations

import functools
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from .figures import Drawing, draw, marginal_entropy, save_figure
from .results import Results
from .tables import group_table, render_tables, write_table

__all__ = ["landmark_errors", "nees_band", "sign_test", "comparison_table", "print_comparison",
           "comparison_text", "write_comparison", "comparison_drawings", "draw_comparison",
           "report_comparison"]

#: χ²(2) interval holding one NEES value 95 % of the time (the χ²(2) quantile is −2 ln(1 − q)).
NEES_LOW, NEES_HIGH = -2.0 * math.log1p(-0.025), -2.0 * math.log1p(-0.975)
_ESTIMATOR_COLOURS = {"ekf": "tab:orange", "ekf-slam": "tab:blue", "smoother": "tab:green"}
_POLICY_LINES = {"active": "-", "fixed": "--", "random": ":"}


def _colour(estimator: str, i: int) -> str:
    return _ESTIMATOR_COLOURS.get(estimator, f"C{i + 4}")


def landmark_errors(run: dict[str, np.ndarray], n_landmarks: int) -> tuple[np.ndarray, np.ndarray]:
    """Robot-frame errors (steps, N, 2), m, and NEES (steps, N) of one run's landmark beliefs."""
    cols = lambda name: np.stack([run[f"l{j}_{name}"] for j in range(1, n_landmarks + 1)], axis=1)  # noqa: E731
    error = np.stack((cols("true_x") - cols("x"), cols("true_y") - cols("y")), axis=-1)
    sxx, sxy, syy = cols("sxx"), cols("sxy"), cols("syy")
    det = sxx * syy - sxy * sxy
    ex, ey = error[..., 0], error[..., 1]
    nees = (syy * ex * ex - 2.0 * sxy * ex * ey + sxx * ey * ey) / det
    return error, nees


def seen_and_driving(run: dict[str, np.ndarray], n_landmarks: int) -> tuple[np.ndarray, np.ndarray]:
    """Masks of one run: (steps, N) — landmark j has been observed by step t; (steps,) — the robot
    is still driving (it stops, parked at the last landmark, once it believes it has reached it)."""
    steps = len(run["t"])
    seen = np.zeros((steps, n_landmarks), dtype=bool)
    for t, cell in enumerate(run["seen"]):  # text: the landmarks observed, ";"-separated
        for j in (int(x) - 1 for x in cell.split(";") if x):
            seen[t:, j] = True
    return seen, ~np.asarray(run["done"], dtype=bool)


def nees_band(runs: int, level: float = 0.95) -> tuple[float, float]:
    """The interval holding the average of ``runs`` independent χ²(2) NEES values with ``level``."""
    from scipy.special import (
        chdtri,  # inverse χ² survival function (what scipy.stats.chi2.ppf calls)
    )

    low, high = chdtri(2 * runs, [(1 + level) / 2, (1 - level) / 2])
    return float(low / runs), float(high / runs)


def _marginal_entropy(run: dict[str, np.ndarray], n_landmarks: int, step: int) -> float:
    """Sum over landmarks of the marginal differential entropies at ``step``, nats."""
    return float(marginal_entropy(run, n_landmarks)[step])


def _visited_all(results: Results, group: tuple[str, str, str]) -> dict[int, bool]:
    return {int(r["run"]): r["visited_all"] == "true" for r in results.summary
            if (r["scenario"], r["policy"], r["estimator"]) == group}


def paired_visits(results: Results, group: tuple[str, str, str],
                  reference: str) -> tuple[int, int, float]:
    """Runs (matched by run index, so by seed) in which only ``reference`` / only ``group``'s
    estimator visited every landmark, and the exact two-sided sign test's p-value on those
    discordant pairs (common random numbers make the pairing meaningful)."""
    mine = _visited_all(results, group)
    theirs = _visited_all(results, (group[0], group[1], reference))
    common = sorted(set(mine) & set(theirs))
    only_ref = sum(theirs[r] and not mine[r] for r in common)
    only_mine = sum(mine[r] and not theirs[r] for r in common)
    return only_ref, only_mine, sign_test(only_mine, only_ref + only_mine)


def sign_test(k: int, n: int) -> float:
    """The exact two-sided sign test's p-value of k successes in n pairs (binomial, p = ½): the
    probability of a split at least as uneven, ``min(1, 2·P(X ≤ min(k, n − k)))``; 1 for n = 0."""
    if n == 0 or 2 * k == n:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(k, n - k) + 1))
    return min(1.0, 2.0 * tail / 2.0**n)


def comparison_table(results: Results,
                     summary_rows: list[dict[str, Any]] | None = None) -> list[dict[str, Any]]:
    """One row per (scenario, policy, estimator), extending the study's summary table
    (``summary_rows``, :func:`~gazefg.reporting.tables.group_table`'s rows, computed here if not
    given). Visits are also compared run by run with the study's first estimator (the reference)."""
    rows = []
    mode_names = results.mode_names
    reference = results.estimators()[0]
    for base in group_table(results) if summary_rows is None else summary_rows:
        group = (base["scenario"], base["policy"], base["estimator"])
        n = results.scenarios[group[0]].n_landmarks
        runs = results.runs_of(group)
        errors, nees = zip(*(landmark_errors(r, n) for r in runs))
        errors, nees = np.array(errors), np.array(nees)  # (R, T, N, 2), (R, T, N)
        masks = zip(*(seen_and_driving(r, n) for r in runs))
        seen, driving = (np.array(m) for m in masks)  # (R, T, N), (R, T)
        observed = seen & driving[..., None]
        unobserved = ~seen & driving[..., None]
        trace = [np.stack([r[f"l{j}_sxx"] + r[f"l{j}_syy"] for j in range(1, n + 1)], axis=1)
                 for r in runs]
        sd = np.sqrt(np.stack(trace))  # (R, T, N): √tr Σ, m
        modes = np.concatenate([r["mode"] for r in runs])
        estimate_ms = np.concatenate([r["t_estimate_ms"] for r in runs])
        decide_ms = np.concatenate([r["t_decide_ms"] for r in runs])
        row = dict(base)
        row.update({
            "final_marginal_entropy_mean":
                float(np.mean([_marginal_entropy(r, n, -1) for r in runs])),
            "rmse_m": float(np.sqrt(np.mean(np.sum(errors**2, axis=-1)))),
            "final_rmse_m": float(np.sqrt(np.mean(np.sum(errors[:, -1] ** 2, axis=-1)))),
            "anees": float(nees.mean()),
            "anees_observed": _mean(nees[observed]),
            "median_nees_observed": float(np.median(nees[observed])) if observed.any() else np.nan,
            "nees_above_975_observed_pct": _mean(100.0 * (nees[observed] > NEES_HIGH)),
            "anees_unobserved": _mean(nees[unobserved]),
            "sd_unobserved_median_m":
                float(np.median(sd[unobserved])) if unobserved.any() else np.nan,
            "estimate_p50_ms": float(np.percentile(estimate_ms, 50)),
            "estimate_p95_ms": float(np.percentile(estimate_ms, 95)),
            "decide_p50_ms": float(np.percentile(decide_ms, 50)),
            "decide_p95_ms": float(np.percentile(decide_ms, 95)),
        })
        for m in mode_names:
            row[f"mode_{m}_pct"] = float(100.0 * np.mean(modes == m))
        row["reference"] = reference
        row["only_reference_visited_all"], row["only_this_visited_all"], row["paired_p"] = \
            paired_visits(results, group, reference)
        rows.append(row)
    return rows


def _mean(values: np.ndarray) -> float:
    return float(np.mean(values)) if np.size(values) else float("nan")


def _mode_mix(row: dict[str, Any], mode_names: list[str]) -> str:
    return " ".join(f"{m}{row[f'mode_{m}_pct']:.0f}" for m in mode_names
                    if row[f"mode_{m}_pct"] >= 0.5)


_HEADERS = ["scenario", "policy", "estimator", "runs", "all visited",
            "vs ref.: only ref./only this (p)", "visited", "final H [nats]",
            "final ΣH marg. [nats]", "RMSE [m]", "ANEES seen", "seen NEES > χ²₀.₉₇₅ [%]",
            "ANEES unseen", "sd unseen [m]", "modes [%]", "estimate p50/p95 [ms]",
            "decide p50/p95 [ms]"]


def _cells(row: dict[str, Any], mode_names: list[str]) -> list[str]:
    return [row["scenario"], row["policy"], row["estimator"], str(row["runs"]),
            f"{row['visited_all']} ({row['visited_all_pct']:.0f} %)",
            "reference" if row["estimator"] == row["reference"] else
            f"{row['only_reference_visited_all']}/{row['only_this_visited_all']} "
            f"(p = {row['paired_p']:.2f})",
            f"{row['visited_mean']:.2f}",
            f"{row['final_entropy_mean']:.2f}", f"{row['final_marginal_entropy_mean']:.2f}",
            f"{row['rmse_m']:.3f}",
            f"{row['anees_observed']:.2f}", f"{row['nees_above_975_observed_pct']:.1f}",
            f"{row['anees_unobserved']:.2f}", f"{row['sd_unobserved_median_m']:.2f}",
            _mode_mix(row, mode_names),
            f"{row['estimate_p50_ms']:.2f} / {row['estimate_p95_ms']:.2f}",
            f"{row['decide_p50_ms']:.2f} / {row['decide_p95_ms']:.2f}"]


def comparison_text(results: Results, rows: list[dict[str, Any]]) -> str:
    """The comparison table as :func:`print_comparison` prints it, one table per scenario."""
    mode_names = results.mode_names
    return render_tables(f"{results.meta['config']['study']['name']}: estimators compared",
                         _HEADERS, [_cells(r, mode_names) for r in rows],
                         left=("policy", "estimator", "modes [%]"), width=200)


def print_comparison(results: Results, rows: list[dict[str, Any]]) -> None:
    """The comparison table on the terminal, one table per scenario."""
    sys.stdout.write(comparison_text(results, rows))


def write_comparison(results: Results, rows: list[dict[str, Any]]) -> list[Path]:
    """``tables/estimators.csv`` (numbers) and ``tables/estimators.md`` (the printed table)."""
    mode_names = results.mode_names
    return write_table(results.out / "tables", "estimators", rows, _HEADERS,
                       [_cells(r, mode_names) for r in rows])


def nees_figure(results: Results, scenario: str, folder: Path) -> Path:
    """Run-averaged NEES of each landmark over time with the 95 % band: rows policies, columns
    estimators."""
    groups = [g for g in results.groups() if g[0] == scenario]
    policies = list(dict.fromkeys(g[1] for g in groups))
    estimators = results.estimators()
    n = results.scenarios[scenario].n_landmarks
    dt = results.dt
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4.2 * len(estimators) + 1.8, 3.2 * len(policies)), layout="constrained")
    axes = fig.subplots(len(policies), len(estimators), sharex=True, sharey=True, squeeze=False)
    for (p, e), ax in np.ndenumerate(axes):
        group = (scenario, policies[p], estimators[e])
        runs = results.runs_of(group)
        if not runs:
            ax.set_visible(False)
            continue
        nees = np.array([landmark_errors(r, n)[1] for r in runs])  # (R, T, N)
        t = runs[0]["t"] * dt
        low, high = nees_band(len(runs))
        ax.axhspan(low, high, color="0.85", lw=0, label=f"95 % band ({len(runs)} runs)")
        ax.axhline(2.0, color="0.5", lw=0.8)
        for j in range(n):
            ax.plot(t, nees[:, :, j].mean(axis=0), lw=1.0, label=f"landmark {j + 1}")
        parked = [np.argmax(~d) for d in (seen_and_driving(r, n)[1] for r in runs) if (~d).any()]
        if parked:
            ax.axvline(np.median(parked) * dt, color="k", ls=":", lw=0.8,
                       label="median arrival (parked after)")
        ax.set_yscale("log")
        ax.set_title(f"{estimators[e]}, {policies[p]}", fontsize=10)
        if p == len(policies) - 1:
            ax.set_xlabel("time [s]")
        if e == 0:
            ax.set_ylabel("NEES, mean over runs [–]")
        ax.grid(alpha=0.3, which="both")
    first = next(ax for ax in axes.flat if ax.get_visible())
    fig.legend(*first.get_legend_handles_labels(), fontsize=7, loc="outside right upper")
    fig.suptitle(f"{scenario}: landmark NEES over time "
                 "(χ²(2) mean 2; above the band = overconfident)")
    return save_figure(fig, folder / f"nees_{scenario}")[0]


def rmse_figure(results: Results, scenario: str, folder: Path) -> Path:
    """RMSE of the robot-frame landmark positions over time, per estimator and policy."""
    n = results.scenarios[scenario].n_landmarks
    dt = results.dt
    estimators = results.estimators()
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.4, 4.0), layout="constrained")
    ax = fig.subplots()
    for group in (g for g in results.groups() if g[0] == scenario):
        runs = results.runs_of(group)
        errors = np.array([landmark_errors(r, n)[0] for r in runs])  # (R, T, N, 2)
        rmse = np.sqrt(np.mean(np.sum(errors**2, axis=-1), axis=(0, 2)))
        ax.plot(runs[0]["t"] * dt, rmse, _POLICY_LINES.get(group[1], "-."),
                color=_colour(group[2], estimators.index(group[2])),
                label=f"{group[2]}, {group[1]}")
    ax.set_yscale("log")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("landmark RMSE, robot frame [m]")
    ax.set_title(f"{scenario}: landmark position error over time (all landmarks, all runs)")
    fig.legend(fontsize=8, loc="outside right upper")
    ax.grid(alpha=0.3, which="both")
    return save_figure(fig, folder / f"rmse_{scenario}")[0]


def _bars(ax, rows: list[dict[str, Any]], estimators: list[str], labels: list[str], value) -> None:
    width = 0.8 / len(estimators)
    for k, e in enumerate(estimators):
        heights = [value(r) for r in rows if r["estimator"] == e]
        ax.bar(np.arange(len(labels)) + (k - (len(estimators) - 1) / 2) * width, heights, width,
               color=_colour(e, k), label=e)
    ax.set_xticks(range(len(labels)), labels, fontsize=8)


def visits_figure(results: Results, rows: list[dict[str, Any]], folder: Path) -> Path:
    """Runs that visited every landmark, and landmarks visited on average, per estimator."""
    estimators = results.estimators()
    labels = list(dict.fromkeys(f"{r['scenario']}\n{r['policy']}" for r in rows))
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11.0, 3.8), layout="constrained")
    left, right = fig.subplots(1, 2)
    _bars(left, rows, estimators, labels, lambda r: r["visited_all_pct"])
    left.set_ylabel("runs visiting all landmarks [%]")
    left.set_ylim(0, 105)
    _bars(right, rows, estimators, labels, lambda r: r["visited_mean"])
    right.set_ylabel("landmarks visited, mean over runs [–]")
    for ax in (left, right):
        ax.grid(alpha=0.3, axis="y")
    fig.legend(*left.get_legend_handles_labels(), fontsize=8, loc="outside right upper")
    fig.suptitle("Landmarks visited, per estimator")
    return save_figure(fig, folder / "visits")[0]


def cost_figure(results: Results, folder: Path) -> Path:
    """Median and 95th-percentile milliseconds per step for estimation and for the decision."""
    estimators = results.estimators()
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    fig = Figure(figsize=(10.0, 3.6), layout="constrained")
    axes = fig.subplots(1, 2)
    for ax, column, title in ((axes[0], "t_estimate_ms", "estimation (update + predict)"),
                              (axes[1], "t_decide_ms", "decision (active policy)")):
        for k, e in enumerate(estimators):
            runs = [r for g in results.groups()
                    if g[2] == e and (column != "t_decide_ms" or g[1] == "active")
                    for r in results.runs_of(g)]
            if not runs:
                continue
            ms = np.concatenate([r[column] for r in runs])
            p50, p95 = np.percentile(ms, [50, 95])
            ax.bar(k - 0.2, p50, 0.4, color=_colour(e, k))
            ax.bar(k + 0.2, p95, 0.4, color=_colour(e, k), alpha=0.45)
        ax.set_xticks(range(len(estimators)), estimators)
        ax.set_yscale("log")
        ax.set_ylabel("time per step [ms]")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3, axis="y", which="both")
    # each estimator keeps its colour; the shade tells median from 95th percentile
    shades = [Patch(color="0.35"), Patch(color="0.35", alpha=0.45)]
    fig.legend(shades, ["median", "95th percentile"], fontsize=8, loc="outside right upper")
    fig.suptitle("Cost per step, per estimator (all scenarios and runs)")
    return save_figure(fig, folder / "cost")[0]


def comparison_drawings(results: Results, rows: list[dict[str, Any]]) -> list[Drawing]:
    """Every comparison figure into ``OUT/figures``, as drawings for :func:`~.figures.draw`."""
    folder = results.out / "figures"
    folder.mkdir(exist_ok=True)
    one = lambda figure, *args: functools.partial(_one, figure, results, *args, folder)  # noqa: E731
    drawings = [one(figure, scenario) for scenario in dict.fromkeys(g[0] for g in results.groups())
                for figure in (nees_figure, rmse_figure)]
    return drawings + [one(visits_figure, rows), one(cost_figure)]


def _one(figure, *args) -> list[Path]:
    """A drawing (picklable, for the drawing workers) of a figure function returning one file."""
    return [figure(*args)]


def draw_comparison(results: Results, rows: list[dict[str, Any]]) -> list[Path]:
    """Every comparison figure into ``OUT/figures``, drawn here."""
    return draw(comparison_drawings(results, rows), jobs=1)


def report_comparison(results: Results,
                      summary_rows: list[dict[str, Any]] | None = None) -> list[Path]:
    """Write the comparison's tables and figures, then print it (for a study of several
    estimators); ``summary_rows`` as for :func:`comparison_table`."""
    rows = comparison_table(results, summary_rows)
    written = write_comparison(results, rows) + draw_comparison(results, rows)
    print_comparison(results, rows)
    return written
