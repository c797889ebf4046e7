"""The tables a study reports: per (scenario, policy, estimator) on the terminal, as CSV and
Markdown."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np

from ..files import csv_text, write_atomic
from .results import Results

__all__ = ["group_table", "print_table", "table_text", "write_tables", "print_tables",
           "render_tables", "write_table"]


def group_table(results: Results) -> list[dict[str, Any]]:
    """One row per (scenario, policy, estimator): visits, first sightings, final entropy."""
    rows = []
    for group in results.groups():
        runs = [r for r in results.summary if (r["scenario"], r["policy"], r["estimator"]) == group]
        n_landmarks = results.scenarios[group[0]].n_landmarks
        visited = np.array([float(r["visited"] or "nan") for r in runs])  # empty: no ground truth
        all_four = np.array([r["visited_all"] == "true" for r in runs])
        entropy = np.array([float(r["final_entropy"] or "nan") for r in runs])
        row: dict[str, Any] = {
            "scenario": group[0], "policy": group[1], "estimator": group[2], "runs": len(runs),
            "visited_all": int(all_four.sum()), "visited_all_pct": 100.0 * all_four.mean(),
            "visited_mean": visited.mean(), "final_entropy_mean": entropy.mean(),
            "final_entropy_sd": entropy.std(ddof=1) if len(runs) > 1 else 0.0,
        }
        for j in range(1, n_landmarks + 1):
            seen = np.array([float(r[f"first_seen_{j}"]) for r in runs
                             if r[f"first_seen_{j}"] != ""])
            row[f"seen_{j}"] = len(seen)
            row[f"first_seen_{j}_median"] = float(np.median(seen)) if len(seen) else np.nan
        rows.append(row)
    return rows


def _cells(row: dict[str, Any], n_landmarks: int) -> list[str]:
    first = [
        "—" if not row[f"seen_{j}"] else f"{row[f'first_seen_{j}_median']:.0f} ({row[f'seen_{j}']})"
        for j in range(1, n_landmarks + 1)
    ]
    return [row["scenario"], row["policy"], row["estimator"], str(row["runs"]),
            f"{row['visited_all']} ({row['visited_all_pct']:.0f} %)", f"{row['visited_mean']:.2f}",
            f"{row['final_entropy_mean']:.2f} ± {row['final_entropy_sd']:.2f}", *first]


def _headers(n_landmarks: int) -> list[str]:
    return ["scenario", "policy", "estimator", "runs", "all visited", "visited", "final H [nats]",
            *[f"L{j} seen [step] (runs)" for j in range(1, n_landmarks + 1)]]


def render_tables(title: str, headers: list[str], cells: list[list[str]],
                  left: tuple[str, ...] = ("policy", "estimator"), width: int = 140) -> str:
    """What :func:`print_tables` prints, as text (with the terminal's styles when standard output
    is one; else ``width`` columns wide), so that a command can render it while it waits for its
    figures and print it after them."""
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    console = Console(width=None if Console().is_terminal else width)
    with console.capture() as captured:
        for scenario in dict.fromkeys(c[0] for c in cells):
            table = Table(title=f"{title} — {scenario}")
            for h in headers[1 : max(len(c) for c in cells if c[0] == scenario)]:
                table.add_column(escape(h), justify="left" if h in left else "right")
            for c in cells:
                if c[0] == scenario:
                    table.add_row(*c[1:])
            console.print(table)
    return captured.get()


def print_tables(title: str, headers: list[str], cells: list[list[str]],
                 left: tuple[str, ...] = ("policy", "estimator"), width: int = 140) -> None:
    """Print rows of ``cells`` (first cell: the scenario) as one rich table per scenario, with as
    many of ``headers`` as that scenario's rows have cells (scenarios may track fewer landmarks).
    A reader that went away (``| head``) is a ``BrokenPipeError``, which gazefg's entry point ends
    quietly on."""
    sys.stdout.write(render_tables(title, headers, cells, left, width))


def write_table(folder: Path, stem: str, rows: list[dict[str, Any]], headers: list[str],
                cells: list[list[str]]) -> list[Path]:
    """``folder/stem.csv`` (the numbers of ``rows``) and ``folder/stem.md`` (the printed cells; a
    row with fewer cells than ``headers``, of a scenario with fewer landmarks, is padded with empty
    ones)."""
    folder.mkdir(exist_ok=True)
    write_atomic(folder / f"{stem}.csv", csv_text(rows) if rows else "")
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join([*c, *[""] * (len(headers) - len(c))]) + " |" for c in cells]
    write_atomic(folder / f"{stem}.md", "\n".join(lines) + "\n")
    return [folder / f"{stem}.csv", folder / f"{stem}.md"]


def _all_cells(results: Results, rows: list[dict[str, Any]]) -> list[list[str]]:
    return [_cells(r, results.scenarios[r["scenario"]].n_landmarks) for r in rows]


def table_text(results: Results, rows: list[dict[str, Any]]) -> str:
    """The summary per scenario, policy and estimator as :func:`print_table` prints it."""
    n = max((s.n_landmarks for s in results.scenarios.values()), default=0)
    return render_tables(results.meta["config"]["study"]["name"], _headers(n),
                         _all_cells(results, rows))


def print_table(results: Results, rows: list[dict[str, Any]]) -> None:
    """The summary per scenario, policy and estimator, on the terminal (first sightings: median
    step)."""
    sys.stdout.write(table_text(results, rows))


def write_tables(results: Results, rows: list[dict[str, Any]]) -> list[Path]:
    """``tables/summary.csv`` (numbers) and ``tables/summary.md`` (the printed table)."""
    n = max((s.n_landmarks for s in results.scenarios.values()), default=0)
    return write_table(results.out / "tables", "summary", rows, _headers(n),
                       _all_cells(results, rows))
