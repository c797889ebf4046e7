"""Benchmark: ``gazefg plot`` of the 40-run replication as a user runs it, against the old approach
(gazefg before Parquet step tables and the drawing process) measured in the same run.

1. ``gazefg study studies/paper.toml --figures none`` once (its 40 runs), into a temporary directory
   (or ``--out DIR``, reused if it holds that study); a copy of it as an older gazefg left it (the
   step table as ``steps.csv``, written with ``--csv``, and no ``steps.parquet``) for the baseline;
2. the baseline: gazefg at ``--baseline REV`` (default: the last commit before the Parquet step
   tables), extracted with ``git archive`` and run from there with the same interpreter and
   libraries;
3. interleaved, ``--repeats`` times, each as a subprocess (wall clock — what the user waits for —
   and the CPU time of the command and its children): ``gazefg plot OUT`` (six PNG figures, the
   tables), the baseline's ``gazefg plot`` of the copy, ``gazefg plot OUT --figures none`` (the
   tables alone) and ``gazefg plot OUT --pdf`` (the paper's figures as PDF too), with the load
   average beside each (a shared machine's wall clock measures the other users too);
4. the floor no plot goes below: the interpreter alone, and the interpreter importing numpy and
   matplotlib's figure and Agg renderer (wall, medians);
5. reading every column of the step table into per-run numpy arrays in this process (CPU time):
   ``load_results`` on the Parquet table against the CSV reader gazefg had before.

    python bench/plot.py [--json FILE] [--repeats 7] [--out DIR] [--baseline REV]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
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
#: The old approach: the last commit before the step tables became Parquet (CSV parsed in Python,
#: matplotlib imported by the command and again by each forked worker, scipy for the t band).
BASELINE = "7121ce4"
TARGET_S = 1.5
RUNS = 40  # studies/paper.toml: 2 scenarios × 2 policies × 10 runs


def csv_columns(file: Path) -> dict[tuple, dict[str, np.ndarray]]:
    """The baseline reader: gazefg's CSV step-table reader before Parquet — one ``csv.reader``
    pass, then each column converted (``map(float, …)`` over the table where every cell is a
    number, else per run, cell by cell, NaN where empty), split by run."""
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


def timed(command: list[str], env: dict[str, str] | None = None, cwd: Path = ROOT) -> tuple[float, float]:
    """Wall clock and CPU time (user + system, the command's and its children's) of ``command``,
    s."""
    t0 = time.perf_counter()
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, cwd=cwd, env=env)
    _, status, usage = os.wait4(process.pid, 0)
    wall = time.perf_counter() - t0
    process.returncode = os.waitstatus_to_exitcode(status)
    if process.returncode:
        raise subprocess.CalledProcessError(process.returncode, command)
    return wall, usage.ru_utime + usage.ru_stime


def prepare(out: Path, old: Path) -> None:
    """The 40-run replication in ``out`` (run unless it is there) and its copy ``old`` with the
    step table as ``steps.csv`` only."""
    meta = out / "study.json"
    if not (meta.is_file() and len(json.loads(meta.read_text())["plan"]) == RUNS):
        subprocess.run([*GAZEFG, "study", "studies/paper.toml", "--out", str(out), "--overwrite",
                        "--figures", "none", "--no-progress"], check=True, stdout=subprocess.DEVNULL,
                       cwd=ROOT)
    shutil.rmtree(old, ignore_errors=True)
    shutil.copytree(out, old, ignore=shutil.ignore_patterns(".lock", "figures", "runs", "steps.csv"))
    subprocess.run([*GAZEFG, "plot", str(old), "--figures", "none", "--csv"], check=True,
                   stdout=subprocess.DEVNULL, cwd=ROOT)
    (old / "steps.parquet").unlink()


def baseline_tree(rev: str, into: Path) -> Path:
    """gazefg at ``rev`` (its package directory, from ``git archive``) under ``into``."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "gazefg"], check=True,
                             capture_output=True).stdout
    into.mkdir(parents=True, exist_ok=True)
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    return into


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", help="write the figures to this file")
    parser.add_argument("--repeats", type=int, default=7, help="repetitions of each measurement (medians)")
    parser.add_argument("--out", help="the 40-run study's directory (default: a temporary one)")
    parser.add_argument("--baseline", default=BASELINE, help=f"the old approach's git revision (default {BASELINE})")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.out) if args.out else Path(tmp) / "p40"
        old = Path(tmp) / "p40-csv"
        prepare(out, old)
        sizes = {"steps.parquet": (out / "steps.parquet").stat().st_size,
                 "steps.csv": (old / "steps.csv").stat().st_size}
        print(f"step table of the {RUNS} runs: {sizes['steps.csv'] / 1e6:.1f} MB as CSV, "
              f"{sizes['steps.parquet'] / 1e6:.2f} MB as Parquet")
        tree = baseline_tree(args.baseline, Path(tmp) / "baseline")
        # run outside the repository (python -c puts the working directory first on sys.path)
        old_env = {**os.environ, "PYTHONPATH": str(tree)}
        old_gazefg = [sys.executable, "-c", "import sys; from gazefg.cli import main; sys.exit(main())"]
        check = subprocess.run([*old_gazefg[:2], "import gazefg; print(gazefg.__file__)"], env=old_env,
                               capture_output=True, text=True, check=True, cwd=tmp).stdout
        assert check.startswith(str(tree)), check

        commands = {"plot": ([*GAZEFG, "plot", str(out)], None, ROOT),
                    f"plot (baseline {args.baseline})": ([*old_gazefg, "plot", str(old)], old_env, Path(tmp)),
                    "plot --figures none": ([*GAZEFG, "plot", str(out), "--figures", "none"], None, ROOT),
                    "plot --pdf": ([*GAZEFG, "plot", str(out), "--pdf"], None, ROOT)}
        floors = {"python -c pass": [sys.executable, "-c", "pass"],
                  "python + numpy + matplotlib Agg": [
                      sys.executable, "-c", "import numpy, matplotlib.figure, matplotlib.backends.backend_agg"]}
        walls: dict[str, list[float]] = {name: [] for name in (*commands, *floors)}
        cpus: dict[str, list[float]] = {name: [] for name in (*commands, *floors)}
        loads: list[float] = []
        for command, env, cwd in commands.values():  # once each, untimed: caches warm
            timed(command, env, cwd)
        for _ in range(args.repeats):
            for name, (command, env, cwd) in [*commands.items(), *((n, (c, None, ROOT)) for n, c in floors.items())]:
                loads.append(os.getloadavg()[0])
                wall, cpu = timed(command, env, cwd)
                walls[name].append(wall)
                cpus[name].append(cpu)
        wall_median = {name: statistics.median(v) for name, v in walls.items()}
        cpu_median_s = {name: statistics.median(v) for name, v in cpus.items()}
        for name in walls:
            print(f"{name:<36} wall {wall_median[name]:5.2f} s (median of {len(walls[name])}; "
                  f"{min(walls[name]):.2f}–{max(walls[name]):.2f} s), CPU {cpu_median_s[name]:5.2f} s")
        print(f"load average during: {min(loads):.1f}–{max(loads):.1f} on {os.cpu_count()} cores")
        base = f"plot (baseline {args.baseline})"
        ratio_wall = wall_median[base] / wall_median["plot"]
        ratio_cpu = cpu_median_s[base] / cpu_median_s["plot"]
        print(f"gazefg plot against the baseline: {ratio_wall:.2f}× faster (wall), {ratio_cpu:.2f}× less CPU")

        assert len(parquet_columns(out)) == len(csv_columns(old / "steps.csv")) == RUNS
        reading = {"parquet": cpu_median(lambda: parquet_columns(out), args.repeats),
                   "csv (baseline)": cpu_median(lambda: csv_columns(old / "steps.csv"), args.repeats)}
        read_ratio = reading["csv (baseline)"] / reading["parquet"]
        print(f"reading every column of the {RUNS} runs (CPU, median of {args.repeats}): Parquet "
              f"{reading['parquet'] * 1e3:.0f} ms, the CSV reader {reading['csv (baseline)'] * 1e3:.0f} ms: "
              f"{read_ratio:.0f}×")
        met = wall_median["plot"] <= TARGET_S
        print(f"target: gazefg plot of the {RUNS}-run replication ≤ {TARGET_S} s wall: "
              f"{wall_median['plot']:.2f} s {'met' if met else 'MISSED'}")
        write_json(args.json, {"wall_s": walls, "cpu_s": cpus, "median_wall_s": wall_median,
                               "median_cpu_s": cpu_median_s, "ratio_baseline_wall": ratio_wall,
                               "ratio_baseline_cpu": ratio_cpu, "baseline": args.baseline,
                               "load_average": loads, "read_cpu_s": reading, "read_ratio": read_ratio,
                               "bytes": sizes, "cpu_count": os.cpu_count(),
                               "targets": [{"target": f"gazefg plot ≤ {TARGET_S} s wall",
                                            "value": wall_median["plot"], "limit": TARGET_S, "met": met}]})


if __name__ == "__main__":
    main()
