"""Step tables as Parquet (gazefg/steptable.py, docs/studies.md#outputs): the types a run's rows
become, the study's table read back column by column as the rows the runs wrote, CSV on request
and from older studies, pandas through load_steps, and what is not imported where."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from conftest import PAPER, ROOT, run_cli

from gazefg import steptable
from gazefg.errors import StudyError
from gazefg.reporting import load_results, load_steps
from gazefg.study import RunSpec, read_meta, read_run, run_one, run_study


@pytest.fixture(scope="module")
def study(paper_config, tmp_path_factory):
    """The paper's study, two runs of each combination, 40 steps."""
    from dataclasses import replace

    config = replace(paper_config, study=replace(paper_config.study, steps=40))
    out = tmp_path_factory.mktemp("steptable") / "out"
    run_study(config, out, runs=2, executor="inline", progress=False)
    return out


def test_a_runs_rows_become_typed_columns():
    rows = [{"scenario": "s", "seen": "1", "t": 0, "x": 1.5, "gain": None, "done": False, "visited_1": None,
             "n": 2, "mixed": 1},
            {"scenario": "s", "seen": "", "t": 1, "x": float("nan"), "gain": None, "done": True, "visited_1": None,
             "n": 3, "mixed": 2.5, "extra": "e"}]
    table = steptable.table_of(rows)
    types = {f.name: str(f.type) for f in table.schema}
    assert types == {"scenario": "string", "seen": "string", "t": "int64", "x": "double", "gain": "double",
                     "done": "bool", "visited_1": "bool", "n": "int64", "mixed": "double", "extra": "string"}
    assert table.column("x").null_count == 1 and table.column("gain").null_count == 2  # NaN and None: null
    assert table.column("extra").to_pylist() == [None, "e"]


def test_the_study_table_reads_back_as_the_rows_each_run_wrote(study, paper_config):
    from dataclasses import replace

    config = replace(paper_config, study=replace(paper_config.study, steps=40))
    results = load_results(study)
    plan = [RunSpec(**s) for s in read_meta(study)["plan"]]
    assert list(results.runs) == [(s.scenario, s.policy, s.estimator, s.run) for s in plan]
    spec = plan[5]
    rows = run_one(config, spec).steps  # the same seeded run again
    saved = results.runs[(spec.scenario, spec.policy, spec.estimator, spec.run)]
    assert len(saved["t"]) == 40 and set(saved) == set(rows[0])
    for name in rows[0]:
        if name.startswith("t_"):  # CPU times differ from run to run
            continue
        expected, got = [row[name] for row in rows], saved[name]
        if got.dtype.kind == "f":  # numbers: NaN where the run wrote None
            np.testing.assert_array_equal(got, [math.nan if v is None else v for v in expected], err_msg=name)
        else:
            assert got.tolist() == expected, name
    assert saved["done"].dtype == bool and saved["t"].dtype == np.int64 and saved["mode"].dtype == object
    untimed = lambda row: {k: v for k, v in row.items() if not k.startswith("t_")}  # noqa: E731
    assert [untimed(r) for r in read_run(study, spec.key)[1]] == [untimed(r) for r in rows]  # the run's own file


def test_columns_are_read_only_when_used(study):
    results = load_results(study)
    run = next(iter(results.runs.values()))
    columns = run._columns
    assert columns._columns == {}  # the index only
    run["true_x"]
    assert set(columns._columns) == {"true_x"}
    with pytest.raises(KeyError):
        run["no such column"]
    assert "l4_sxy" in run and "no such column" not in run


def test_load_steps_is_the_study_table_as_a_data_frame(study):
    steps = load_steps(study)
    assert isinstance(steps, pd.DataFrame) and len(steps) == 8 * 40
    results = load_results(study)
    first = steps[(steps["scenario"] == "prior-off") & (steps["policy"] == "active") & (steps["run"] == 1)]
    np.testing.assert_array_equal(first["entropy"].to_numpy(),
                                  results.runs[("prior-off", "active", "ekf", 1)]["entropy"])
    assert list(load_steps(study, columns=["run", "t"]).columns) == ["run", "t"]
    one = load_steps(study / "runs" / "prior-off__active__ekf__001.steps.parquet")
    np.testing.assert_array_equal(one["entropy"].to_numpy(), first["entropy"].to_numpy())
    with pytest.raises(StudyError, match="no column 'nope'"):
        load_steps(study, columns=["nope"])
    with pytest.raises(StudyError, match="holds no step table"):
        load_steps(study / "runs")


def test_csv_on_request_reads_back_as_the_parquet_table(study, tmp_path):
    """``--csv`` writes steps.csv; a study that has only that (as an older gazefg wrote) is read from
    it: the same columns, the same values."""
    import shutil

    done = run_cli("plot", str(study), "--figures", "none", "--csv")
    assert done.returncode == 0, done.stderr
    text = (study / "steps.csv").read_text()
    header, first = text.splitlines()[:2]
    assert header.split(",")[:7] == ["study", "scenario", "estimator", "policy", "run", "seed", "t"]
    assert ",true," in text and ",false," in text and ",," in text  # flags, and empty cells where nothing is
    old = tmp_path / "old"
    shutil.copytree(study, old)
    (old / "steps.parquet").unlink()
    new, legacy = load_results(study), load_results(old)
    assert list(new.runs) == list(legacy.runs)
    for key, run in new.runs.items():
        for name in run:
            a, b = run[name], legacy.runs[key][name]
            if a.dtype.kind == "f":
                np.testing.assert_array_equal(a, b, err_msg=name)
            else:
                assert a.tolist() == b.tolist(), name
    assert load_steps(old).shape == load_steps(study).shape
    assert run_cli("plot", str(old), "--figures", "entropy").returncode == 0


def test_an_older_studys_csv_runs_are_resumed_and_read(tmp_path):
    """A study an older gazefg wrote (``runs/<key>.steps.csv`` and ``steps.csv``, no Parquet) resumes:
    its CSV runs are read, the missing run is run, and both tables hold every run with the values a
    fresh study has; a damaged CSV run is the one-line damaged-run error."""
    out = tmp_path / "out"
    assert run_cli("study", str(PAPER), "--out", str(out), "--runs", "1", "--executor", "inline", "--no-progress",
                   "--figures", "none").returncode == 0
    fresh = load_steps(out)
    for run in (out / "runs").glob("*.steps.parquet"):  # as an older gazefg saved them
        run.with_name(run.name.replace(".parquet", ".csv")).write_bytes(
            steptable.csv_bytes(steptable.read_table(run)))
        run.unlink()
    (out / "steps.csv").write_bytes(steptable.csv_bytes(steptable.read_table(out / "steps.parquet")))
    (out / "steps.parquet").unlink()
    assert load_steps(out).shape == fresh.shape  # read from steps.csv
    for name in ("prior-close__fixed__ekf__000.json", "prior-close__fixed__ekf__000.steps.csv"):
        (out / "runs" / name).unlink()
    done = run_cli("study", str(PAPER), "--out", str(out), "--runs", "1", "--resume", "--no-progress",
                   "--figures", "entropy")
    assert done.returncode == 0, done.stderr
    assert (out / "runs" / "prior-close__fixed__ekf__000.steps.parquet").is_file()
    untimed = lambda steps: steps[[c for c in steps.columns if not c.startswith("t_")]]  # noqa: E731
    for table in (out / "steps.parquet", out / "steps.csv"):  # the export is kept up to date
        resumed = load_steps(table)
        assert list(resumed.columns) == list(fresh.columns)
        pd.testing.assert_frame_equal(untimed(resumed), untimed(fresh), check_dtype=False)
    victim = out / "runs" / "prior-off__active__ekf__000.steps.csv"
    text = victim.read_text()
    victim.write_text(text[: len(text) // 2])  # cut mid-line
    done = run_cli("study", str(PAPER), "--out", str(out), "--runs", "1", "--resume", "--no-progress")
    assert done.returncode == 2
    [line] = done.stderr.strip().splitlines()
    assert line.startswith(f"gazefg: error: {victim}: a damaged run result (")
    victim.write_text("".join(text.splitlines(keepends=True)[:-3]))  # whole lines missing at the end
    done = run_cli("study", str(PAPER), "--out", str(out), "--runs", "1", "--resume", "--no-progress")
    assert done.returncode == 2 and "147 step rows, its summary says 150" in done.stderr


def test_a_study_of_scenarios_with_other_landmark_counts_has_their_union(mixed_landmark_study):
    results = load_results(mixed_landmark_study)
    small, paper = results.runs[("two", "fixed", "ekf", 0)], results.runs[("prior-off", "fixed", "ekf", 0)]
    assert np.isnan(small["l4_sxy"]).all() and np.isfinite(paper["l4_sxy"]).all()
    assert small["visited_2"].dtype == bool
    assert small["visited_4"].tolist() == [None] * 5  # no such landmark: no value


def test_the_runner_and_the_plot_command_import_neither_pandas_nor_matplotlib():
    code = ("import sys, gazefg.study, gazefg.reporting, gazefg.reporting.figures, gazefg.reporting.compare, "
            "gazefg.commands.plot; "
            "print(sorted(m for m in ('pandas', 'matplotlib') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def test_csv_export_quotes_only_when_a_cell_must_be():
    import csv
    import io

    plain = steptable.table_of([{"scenario": "a", "x": 0.1, "done": True}, {"scenario": "b", "x": None, "done": False}])
    assert steptable.csv_bytes(plain) == b"scenario,x,done\na,0.1,true\nb,,false\n"
    awkward = steptable.table_of([{"scenario": 'a, "b"', "x": 1.0}])
    rows = list(csv.reader(io.StringIO(steptable.csv_bytes(awkward).decode())))
    assert rows == [["scenario", "x"], ['a, "b"', "1"]]
