"""Benchmark: ``gazefg plot`` of the 40-run replication as a user runs it, and reading its step
table, against the straightforward baselines measured in the same run.

1. ``gazefg study studies/paper.toml --runs 40 --figures none`` once, into a temporary directory
   (or ``--out DIR``, reused if it holds that study), and its step table exported as CSV (``--csv``);
2. ``gazefg plot OUT`` (the six figures, the tables) and ``gazefg plot OUT --figures none``, each
   ``--repeats`` times, interleaved, as subprocesses: wall clock — what the user waits for — with
   the load average beside each (a shared machine's wall clock measures the other users too);
3. reading the step table into per-run numpy arrays, every column, in this process (CPU time,
   medians of ``--repeats``): ``load_results`` on the Parquet table against the straightforward
   baseline, the CSV reader gazefg had before (``csv.reader``, then each cell ``float()``) on the
   same table as ``steps.csv``.

    python bench/plot.py [--json FILE] [--repeats 7] [--out DIR]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from _common import write_json

ROOT = Path(__file__).resolve().parents[1]
GAZEFG = [str(Path(sys.executable).with_name("gazefg"))]  # the console script, as a user runs it
TARGET_S = 1.5


def csv_columns(file: Path) -> dict[tuple, dict[str, np.ndarray]]:
    """The baseline: gazefg's CSV step-table reader before Parquet — one ``csv.reader`` pass, then
    each column converted (``map(float, …)`` over the table where every cell is a number, else per
    run, cell by cell, NaN where empty), split by run."""
    with open(file, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    key = [header.index(name) for name in ("scenario", "policy", "estimator", "run")]
    members: dict[tuple, list[int]] = defaultdict(list)
    for i, row in enumerate(body):
        members[(row[key[0]], row[key[1]], row[key[2]], int(row[key[3]]))].append(i)
    index = {run: np.array(at) for run, at in members.items()}
    runs: dict[tuple, dict[str, np.ndarray]] = {run: {} for run in members}
    for name, cells in zip(header, zip(*body)):
        try:
            whole = np.fromiter(map(float, cells), float, len(cells))
        except ValueError:
            for run, at in members.items():
                values = tuple(cells[i] for i in at)
                try:
                    runs[run][name] = np.array([float(v) if v != "" else np.nan for v in values])
                except ValueError:
                    runs[run][name] = np.array(values)
            continue
        for run, at in index.items():
            runs[run][name] = whole[at]
    return runs


def parquet_columns(out: Path) -> dict[tuple, dict[str, np.ndarray]]:
    """``load_results`` with every column of every run read (what the CSV reader gives)."""
    from gazefg.reporting import load_results

    results = load_results(out)
    return {key: {name: run[name] for name in run} for key, run in results.runs.items()}


def cpu_median(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
    return statistics.median(times)


def wall(command: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, cwd=ROOT)
    return time.perf_counter() - t0


def prepare(out: Path) -> None:
    """The 40-run replication in ``out`` (run unless it is there), and its step table as CSV."""
    meta = out / "study.json"
    if not (meta.is_file() and len(json.loads(meta.read_text())["plan"]) == 160):
        subprocess.run([*GAZEFG, "study", "studies/paper.toml", "--runs", "40", "--out", str(out), "--overwrite",
                        "--figures", "none", "--no-progress"], check=True, stdout=subprocess.DEVNULL, cwd=ROOT)
    if not (out / "steps.csv").is_file():
        subprocess.run([*GAZEFG, "plot", str(out), "--figures", "none", "--csv"], check=True,
                       stdout=subprocess.DEVNULL, cwd=ROOT)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", help="write the figures to this file")
    parser.add_argument("--repeats", type=int, default=7, help="repetitions of each measurement (medians)")
    parser.add_argument("--out", help="the 40-run study's directory (default: a temporary one)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.out) if args.out else Path(tmp) / "p40"
        prepare(out)
        sizes = {name: (out / name).stat().st_size for name in ("steps.parquet", "steps.csv")}
        print(f"step table: {sizes['steps.csv'] / 1e6:.1f} MB as CSV, {sizes['steps.parquet'] / 1e6:.2f} MB as Parquet")

        walls: dict[str, list[float]] = {"plot": [], "plot --figures none": []}
        loads: list[float] = []
        for _ in range(args.repeats):
            for name, extra in (("plot", []), ("plot --figures none", ["--figures", "none"])):
                loads.append(os.getloadavg()[0])
                walls[name].append(wall([*GAZEFG, "plot", str(out), *extra]))
        medians = {name: statistics.median(values) for name, values in walls.items()}
        for name, values in walls.items():
            print(f"gazefg {name:<20} wall {medians[name]:.2f} s (median of {len(values)}; "
                  f"{min(values):.2f}–{max(values):.2f} s)")
        print(f"load average during: {min(loads):.1f}–{max(loads):.1f}")

        assert len(parquet_columns(out)) == len(csv_columns(out / "steps.csv")) == 160
        reading = {"parquet": cpu_median(lambda: parquet_columns(out), args.repeats),
                   "csv (baseline)": cpu_median(lambda: csv_columns(out / "steps.csv"), args.repeats)}
        ratio = reading["csv (baseline)"] / reading["parquet"]
        print(f"reading every column of the 160 runs (CPU, median of {args.repeats}): Parquet "
              f"{reading['parquet'] * 1e3:.0f} ms, the CSV reader {reading['csv (baseline)'] * 1e3:.0f} ms: {ratio:.0f}×")
        met = medians["plot"] <= TARGET_S
        print(f"target: gazefg plot of the 40-run replication ≤ {TARGET_S} s wall: "
              f"{medians['plot']:.2f} s {'met' if met else 'MISSED'}")
        write_json(args.json, {"wall_s": walls, "median_wall_s": medians, "load_average": loads,
                               "read_cpu_s": reading, "read_ratio": ratio, "bytes": sizes,
                               "cpu_count": os.cpu_count(),
                               "targets": [{"target": f"gazefg plot ≤ {TARGET_S} s wall", "value": medians["plot"],
                                            "limit": TARGET_S, "met": met}]})


if __name__ == "__main__":
    main()
