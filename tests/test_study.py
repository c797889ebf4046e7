"""The study runner: outputs, determinism across executors, resume, interruption, re-plotting."""

import json
from dataclasses import replace

import numpy as np
import pytest

from gazefg.errors import ConfigError, StudyError
from gazefg.files import read_csv
from gazefg.reporting import load_results, load_steps
from gazefg.reporting.tables import group_table
from gazefg.study import RunSpec, plan_runs, run_one, run_seed, run_study

from conftest import PAPER, run_cli


def small(paper_config, tmp_path, **kw):
    return run_study(paper_config, tmp_path, runs=2, executor="inline", progress=False, **kw)


def test_plan_and_seeds(paper_config):
    plan = plan_runs(paper_config, runs=3, seed=5)
    assert len(plan) == 2 * 2 * 1 * 3
    assert plan[0] == RunSpec("prior-off", "active", "ekf", 0, run_seed(5, 0))
    # common random numbers: run r has one seed whatever the policy, scenario or estimator
    assert {s.seed for s in plan if s.run == 1} == {run_seed(5, 1)}
    assert len({run_seed(5, r) for r in range(100)}) == 100


def test_outputs_have_the_documented_columns(paper_config, tmp_path):
    rows = small(paper_config, tmp_path)
    assert len(rows) == 8
    summary = read_csv(tmp_path / "summary.csv")
    assert list(summary[0])[:7] == ["scenario", "policy", "estimator", "run", "seed", "visited", "visited_all"]
    assert {"first_seen_1", "first_seen_4", "final_entropy"} <= set(summary[0])
    assert summary[0]["visited_all"] in ("true", "false")
    steps = load_steps(tmp_path)
    assert len(steps) == 8 * 150
    for col in ("t", "true_x", "odom_theta_rad", "entropy", "mode", "observed_mode", "score_f", "gain_current",
                "l4_sxy", "l1_true_x", "current", "t_estimate_ms", "t_decide_ms"):
        assert col in steps.columns
    assert str(steps["t"].dtype) == "int64" and str(steps["done"].dtype) == "bool"
    assert str(steps["l4_sxy"].dtype) == "float64" and str(steps["visited_1"].dtype) == "bool"
    fixed = steps[steps["policy"] == "fixed"]
    assert set(fixed["mode"]) == {"a"} and fixed["score_a"].isna().all()  # a fixed policy scores nothing
    assert steps[steps["policy"] == "active"]["score_a"].notna().all()


def test_a_run_is_reproducible_and_matches_its_summary(paper_config):
    spec = plan_runs(paper_config, runs=1)[0]
    a, b = run_one(paper_config, spec), run_one(paper_config, spec)
    assert a.summary == b.summary
    strip = lambda rows: [{k: v for k, v in r.items() if not k.startswith("t_")} for r in rows]  # noqa: E731
    assert strip(a.steps) == strip(b.steps)
    visited = [int(a.steps[-1][f"visited_{j}"]) for j in range(1, 5)]
    assert a.summary["visited"] == sum(visited)
    seen = [r["seen"] for r in a.steps]
    first = next(i for i, s in enumerate(seen) if "1" in s.split(";"))
    assert a.summary["first_seen_1"] == first


def test_episode_hands_the_live_world_to_on_step_and_run_one_is_that_episode(paper_config):
    from gazefg.study import episode, step_row

    spec = plan_runs(paper_config, runs=1)[0]
    calls = []
    played = episode(paper_config, spec, lambda record, world: calls.append((record.t, world, world.truth().pose)))
    assert [t for t, _, _ in calls] == [r.t for r in played.records] == list(range(paper_config.study.steps))
    assert len({id(world) for _, world, _ in calls}) == 1
    np.testing.assert_array_equal(calls[-1][2], played.truth.pose)  # the world was live at every step
    strip = lambda rows: [{k: v for k, v in r.items() if not k.startswith("t_")} for r in rows]  # noqa: E731
    rows = [step_row(paper_config.study.name, spec, r, played.rig.mode_names) for r in played.records]
    assert strip(rows) == strip(run_one(paper_config, spec).steps)


def test_process_pool_gives_the_same_results_as_in_process(paper_config, tmp_path):
    inline = small(paper_config, tmp_path / "a")
    pooled = run_study(paper_config, tmp_path / "b", runs=2, executor="process", jobs=2, progress=False)
    assert inline == pooled


def test_resume_skips_finished_runs_and_refuses_to_clobber(paper_config, tmp_path):
    small(paper_config, tmp_path)
    with pytest.raises(StudyError, match="already holds a study.*--resume"):
        small(paper_config, tmp_path)
    victim = tmp_path / "runs" / "prior-close__fixed__ekf__001.json"
    kept = (tmp_path / "runs" / "prior-off__active__ekf__000.json").stat().st_mtime_ns
    before = read_csv(tmp_path / "summary.csv")
    victim.unlink()
    assert len(read_csv(tmp_path / "summary.csv")) == 8  # the combined table is rebuilt only when asked
    rows = small(paper_config, tmp_path, resume=True)
    assert (tmp_path / "runs" / "prior-off__active__ekf__000.json").stat().st_mtime_ns == kept
    assert victim.exists() and len(rows) == 8 and read_csv(tmp_path / "summary.csv") == before
    with pytest.raises(StudyError, match="another config, seed or run count"):
        run_study(paper_config, tmp_path, runs=3, executor="inline", progress=False, resume=True)
    # the message says what differs
    with pytest.raises(StudyError, match=r"\(the plan has 8 runs there, 12 now\)"):
        run_study(paper_config, tmp_path, runs=3, executor="inline", progress=False, resume=True)
    with pytest.raises(StudyError, match=r"\(the runs' seeds differ \(another --seed\)\)"):
        run_study(paper_config, tmp_path, runs=2, seed=99, executor="inline", progress=False, resume=True)
    with pytest.raises(StudyError, match=r"\(config\.study\.steps: \d+ there, 7 now\)"):
        shorter = replace(paper_config, study=replace(paper_config.study, steps=7))
        run_study(shorter, tmp_path, runs=2, executor="inline", progress=False, resume=True)


def test_an_interrupted_study_keeps_its_finished_runs(paper_config, tmp_path, monkeypatch):
    import gazefg.study as study

    calls = {"n": 0}
    real = study.run_one

    def interrupt_third(config, spec):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(config, spec)

    monkeypatch.setattr(study, "run_one", interrupt_third)
    with pytest.raises(KeyboardInterrupt):
        small(paper_config, tmp_path)
    assert len(read_csv(tmp_path / "summary.csv")) == 2
    monkeypatch.setattr(study, "run_one", real)
    assert len(small(paper_config, tmp_path, resume=True)) == 8


class InterruptedPool:
    """An executor interrupted after handing out two results, with a third run completed meanwhile
    (what a pool holds when Ctrl-C arrives): the runner must save all three."""

    def __init__(self, jobs=None):
        self._held = []

    def imap(self, fn, items):
        items = list(items)
        yield fn(items[0])
        yield fn(items[1])
        self._held = [fn(items[2])]
        raise KeyboardInterrupt

    def finished(self):
        held, self._held = self._held, []
        return iter(held)

    def shutdown(self, abandon=False):
        pass


def test_runs_completed_when_the_interrupt_came_are_saved_too(paper_config, tmp_path, monkeypatch):
    from gazefg.study import EXECUTORS

    monkeypatch.setitem(EXECUTORS.table, "interrupted", "test_study:InterruptedPool")
    with pytest.raises(KeyboardInterrupt):
        run_study(paper_config, tmp_path, runs=2, executor="interrupted", progress=False)
    assert len(list((tmp_path / "runs").glob("*.json"))) == 3
    assert len(read_csv(tmp_path / "summary.csv")) == 3  # the combined table written on the way out


def test_cli_study_then_plot(tmp_path):
    out = tmp_path / "out"
    done = run_cli("study", str(PAPER), "--out", str(out), "--runs", "2", "--jobs", "2", "--no-progress")
    assert done.returncode == 0, done.stderr
    assert "prior-off" in done.stdout and "all visited" in done.stdout
    figures = {p.name for p in (out / "figures").iterdir()}
    for name in ("trajectories_prior-off.png", "entropy_prior-close.png", "modes_prior-off_active_ekf.png"):
        assert name in figures
    assert not any(name.endswith(".pdf") for name in figures)  # PDF on request only
    for p in (out / "figures").glob("*.png"):
        p.unlink()
    again = run_cli("plot", str(out), "--pdf")
    assert again.returncode == 0 and len(list((out / "figures").glob("*.png"))) == 6
    assert len(list((out / "figures").glob("*.pdf"))) == 6
    for p in (out / "figures").iterdir():
        p.unlink()
    only = run_cli("plot", str(out), "--figures", "entropy,modes")
    assert only.returncode == 0 and sorted(p.name.split("_")[0] for p in (out / "figures").iterdir()) == \
        ["entropy"] * 2 + ["modes"] * 2
    bad = run_cli("plot", str(out), "--figures", "entropi")
    assert bad.returncode == 2 and bad.stderr.strip().splitlines() == [
        "gazefg: error: --figures: unknown figure 'entropi' (did you mean 'entropy'?); choose all, none or from "
        "trajectories, entropy, modes, comparison"]
    table = (out / "tables" / "summary.md").read_text()
    assert table.count("\n") == 2 + 4 and "prior-close" in table


def test_cli_run_one_episode(tmp_path):
    out = tmp_path / "run1"
    done = run_cli("run", str(PAPER), "--scenario", "prior-off", "--policy", "random", "--seed", "3", "--steps", "30",
                   "--out", str(out))
    assert done.returncode == 0, done.stderr
    rows = read_csv(out / "summary.csv")
    assert len(rows) == 1 and rows[0]["policy"] == "random" and rows[0]["seed"] == "3" and rows[0]["steps"] == "30"
    meta = json.loads((out / "study.json").read_text())
    assert meta["plan"][0]["seed"] == 3


def test_group_table_counts(paper_config, tmp_path):
    small(paper_config, tmp_path)
    rows = group_table(load_results(tmp_path))
    assert [(r["scenario"], r["policy"]) for r in rows] == [
        ("prior-off", "active"), ("prior-off", "fixed"), ("prior-close", "active"), ("prior-close", "fixed")]
    summary = read_csv(tmp_path / "summary.csv")
    expected = np.mean([int(r["visited"]) for r in summary if r["scenario"] == "prior-off" and r["policy"] == "fixed"])
    assert rows[1]["visited_mean"] == pytest.approx(expected)


def test_overwrite_replaces_only_a_study_and_foreign_folders_are_refused(paper_config, tmp_path):
    small(paper_config, tmp_path)
    (tmp_path / "notes.txt").write_text("mine")
    old = (tmp_path / "study.json").read_text()
    rows = run_study(paper_config, tmp_path, runs=1, executor="inline", progress=False, overwrite=True)
    assert len(rows) == 4 and (tmp_path / "notes.txt").read_text() == "mine"
    assert (tmp_path / "study.json").read_text() != old
    assert not (tmp_path / "runs" / "prior-off__active__ekf__001.json").exists()
    foreign = tmp_path / "foreign"
    (foreign / "figures").mkdir(parents=True)
    (foreign / "figures" / "paper.png").write_text("someone's figure")
    with pytest.raises(StudyError, match="not a gazefg study"):
        run_study(paper_config, foreign, runs=1, executor="inline", progress=False, overwrite=True)
    assert (foreign / "figures" / "paper.png").exists()


def test_plot_reads_a_study_stopped_before_its_first_run(paper_config, tmp_path, monkeypatch):
    import gazefg.study as study

    def stop(config, spec):
        raise KeyboardInterrupt

    monkeypatch.setattr(study, "run_one", stop)
    with pytest.raises(KeyboardInterrupt):
        small(paper_config, tmp_path)
    results = load_results(tmp_path)
    assert results.summary == [] and group_table(results) == []


def test_a_failing_run_is_named(paper_config, tmp_path, monkeypatch):
    import gazefg.study as study
    from gazefg.errors import EstimatorError

    def broken(*args, **kwargs):
        raise EstimatorError("EKF of landmark 2 became non-finite")

    monkeypatch.setattr(study, "run_episode", broken)
    with pytest.raises(StudyError, match=r"run prior-off__active__ekf__000 \(seed \d+\) failed: EKF of landmark 2"):
        small(paper_config, tmp_path)


def test_process_pool_hands_over_runs_finished_during_an_interruption():
    from concurrent.futures import wait

    from gazefg.study import ProcessExecutor

    pool = ProcessExecutor(jobs=2)
    results = pool.imap(abs, [-1, -2, -3, -4])
    first = next(results)
    # the consumer "is interrupted" here, while the other three finish
    assert len(pool._unseen) == 3
    wait(pool._unseen, timeout=60)
    rest = sorted(pool.finished())
    pool.shutdown()
    assert sorted([first, *rest]) == [1, 2, 3, 4]
    with pytest.raises(StudyError, match="--jobs must be >= 1"):
        ProcessExecutor(jobs=0)


def test_bad_seeds_are_one_line_errors(paper_config, tmp_path):
    with pytest.raises(ConfigError, match="^--seed: must be an integer >= 0, got -1$"):
        run_study(paper_config, tmp_path, runs=1, seed=-1, executor="inline", progress=False)
    with pytest.raises(ConfigError, match=r"^--runs: must be an integer in \[1, 10000\], got 0$"):
        run_study(paper_config, tmp_path, runs=0, seed=1, executor="inline", progress=False)
    assert not (tmp_path / "study.json").exists()
    with pytest.raises(StudyError, match="seed must be >= 0"):
        RunSpec("prior-off", "active", "ekf", 0, -5)


def test_an_out_that_cannot_hold_a_study_is_a_one_line_error(paper_config, tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("mine")
    with pytest.raises(StudyError, match=r"--out .*a_file is a file, not a directory"):
        small(paper_config, a_file)
    with pytest.raises(StudyError, match=r"cannot write the study into --out .*a_file/sub: Not a directory"):
        small(paper_config, a_file / "sub")
    assert a_file.read_text() == "mine"
    for command in (["study", str(PAPER), "--runs", "1", "--no-progress"], ["run", str(PAPER), "--steps", "2"]):
        done = run_cli(*command, "--out", str(a_file / "sub"))
        assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
        assert "cannot write the study into --out" in done.stderr


def test_an_unwritable_out_is_a_study_error(paper_config, tmp_path, monkeypatch):
    import gazefg.study as study

    def refuse(path, text):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(study, "write_atomic", refuse)  # as root, chmod would not stop the write
    with pytest.raises(StudyError, match=r"cannot write the study into --out .*: Permission denied \(.*study\.json\)"):
        small(paper_config, tmp_path / "out")


@pytest.mark.parametrize("text", ['{"config": {', "[]", "\xff\xfe"])
def test_a_corrupt_study_json_is_named_and_the_runs_are_kept(paper_config, tmp_path, text):
    from gazefg.study import assemble

    run_study(paper_config, tmp_path, runs=1, executor="inline", progress=False)
    (tmp_path / "study.json").write_bytes(text.encode("latin-1"))
    before = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in (tmp_path / "runs").iterdir()}
    assert len(before) == 2 * 4
    pattern = r"study\.json: (cannot read the study's config and run plan|not a gazefg study file)"
    for read in (lambda: load_results(tmp_path), lambda: assemble(tmp_path),
                 lambda: run_study(paper_config, tmp_path, runs=1, executor="inline", progress=False, resume=True)):
        with pytest.raises(StudyError, match=pattern):
            read()
    assert {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in (tmp_path / "runs").iterdir()} == before
    for command in (["plot", str(tmp_path)], ["study", str(PAPER), "--out", str(tmp_path), "--resume"]):
        done = run_cli(*command)
        assert done.returncode == 2 and done.stderr.count("\n") == 1 and "study.json: " in done.stderr, done.stderr


def test_cli_study_reports_an_interruption_on_stderr(tmp_path, monkeypatch, capsys):
    import gazefg.study as study
    from gazefg.cli import main

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(study, "run_study", interrupted)
    assert main(["study", str(PAPER), "--out", str(tmp_path / "out")]) == 130
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith("gazefg: interrupted; finished runs are kept in ") and "--resume" in captured.err


def test_a_damaged_run_result_is_named_with_what_to_do(paper_config, tmp_path):
    from gazefg.study import assemble

    run_study(paper_config, tmp_path, runs=1, executor="inline", progress=False)
    damaged = sorted((tmp_path / "runs").glob("*.json"))[0]
    damaged.write_text('{"scenario": ')
    with pytest.raises(StudyError, match=rf"{damaged.name}: a damaged run result .*delete it and rerun with --resume"):
        assemble(tmp_path)


def test_a_file_the_cli_cannot_write_is_one_line_naming_it(paper_config, tmp_path, monkeypatch, capsys):
    import gazefg.reporting.tables as tables
    from gazefg.cli import main

    run_study(paper_config, tmp_path, runs=1, executor="inline", progress=False)

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied", str(tmp_path / "tables" / "summary.md"))

    monkeypatch.setattr(tables, "write_tables", refuse)  # as root, chmod would not stop the write
    assert main(["plot", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err == f"gazefg: error: {tmp_path / 'tables' / 'summary.md'}: Permission denied\n"


def test_figures_of_scenarios_whose_names_hold_a_dot_do_not_overwrite_each_other(tmp_path):
    """Scenario names may contain dots ("off.v1"): the extension is appended, not substituted."""
    from matplotlib.figure import Figure

    from gazefg.reporting.figures import save_figure

    written = []
    for name in ("off.v1", "off.v2"):
        fig = Figure()
        fig.subplots()
        written += save_figure(fig, tmp_path / f"entropy_{name}", pdf=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in written) == [
        "entropy_off.v1.pdf", "entropy_off.v1.png", "entropy_off.v2.pdf", "entropy_off.v2.png"]


def test_tables_of_scenarios_with_different_landmark_counts(mixed_landmark_study, capsys):
    """A two-landmark scenario beside the paper's four: its printed table has no L3/L4 columns, and
    the Markdown table pads its rows to the header, so every row has as many cells."""
    from gazefg.reporting import load_results
    from gazefg.reporting.tables import group_table, print_table, write_tables

    tmp_path = mixed_landmark_study
    results = load_results(tmp_path)
    rows = group_table(results)
    print_table(results, rows)
    printed = capsys.readouterr().out
    two_table, paper_table = printed.split("paper — prior-off")
    assert "L2 seen" in two_table and "L3 seen" not in two_table
    assert "L4 seen" in paper_table
    write_tables(results, rows)
    md_rows = [line for line in (tmp_path / "tables/summary.md").read_text().splitlines() if line.startswith("| ")]
    assert len(md_rows) == 3 and len({line.count("|") for line in md_rows}) == 1
