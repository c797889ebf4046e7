"""Reliability of the study runner and the command line under hostile input, signals, concurrency
and full disks (docs/reliability.md): each test is one way a careless or hostile user broke it."""

from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from gazefg.files import write_atomic

from conftest import PAPER, ROOT, run_cli
from small_disk import on_small_disk

pytestmark = pytest.mark.timeout(180)


def _study(out: Path, *extra: str, runs: int = 8) -> subprocess.Popen:
    """``gazefg study studies/paper.toml --out OUT`` in a subprocess (two workers, no progress bar)."""
    return subprocess.Popen([sys.executable, "-m", "gazefg.cli", "study", str(PAPER), "--out", str(out),
                             "--runs", str(runs), "--jobs", "2", "--no-progress", *extra],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for(predicate, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, f"timed out after {timeout_s:g} s waiting for {what}"
        time.sleep(0.05)


def _finished(out: Path) -> int:
    return len(list((out / "runs").glob("*.json"))) if (out / "runs").is_dir() else 0


def _children(pid: int) -> list[int]:
    """The child processes of ``pid`` (Linux /proc)."""
    found = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        found += [int(c) for c in (task / "children").read_text().split()]
    return found


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie waiting to be reaped has ended)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state not in ("Z", "X")


def _only_resumable_files(out: Path) -> None:
    """What an interrupted study leaves: every run with a summary has its complete steps file, no
    temporary files anywhere, and the combined table holds exactly the finished runs."""
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")], "temporary files left behind"
    from gazefg.study import read_run

    keys = [p.name[: -len(".json")] for p in (out / "runs").glob("*.json")]
    for key in keys:
        read_run(out, key)  # raises on a damaged run
    summary = (out / "summary.csv").read_text().splitlines()
    assert len(summary) - 1 == len(keys)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signalled_study_keeps_finished_runs_stops_its_workers_and_resumes(tmp_path, sig):
    out = tmp_path / "out"
    study = _study(out)
    try:
        _wait_for(lambda: _finished(out) >= 4, 120, "four finished runs")
        workers = _children(study.pid)
        assert len(workers) == 2, workers
        study.send_signal(sig)
        _, err = study.communicate(timeout=60)
    finally:
        study.kill()
    assert study.returncode == 128 + sig, err
    what = "terminated" if sig == signal.SIGTERM else "interrupted"
    assert err.strip().splitlines()[-1] == (f"gazefg: {what}; finished runs are kept in {out} — rerun with --resume "
                                            "to continue")
    _wait_for(lambda: not any(_alive(w) for w in workers), 10, "the workers to end")
    _only_resumable_files(out)
    resumed = run_cli("study", str(PAPER), "--out", str(out), "--runs", "8", "--resume", "--no-progress")
    assert resumed.returncode == 0, resumed.stderr
    assert len((out / "summary.csv").read_text().splitlines()) == 1 + 32


def _half_a_result_then_die(item: int) -> int:
    """A pool worker's task: item 0 returns at once; item 1 writes the first bytes of a result
    message into the pool's result pipe (a header announcing 1 MB, then 100 bytes), as a worker
    killed while sending its result leaves it, and ends; item 2 runs for a minute."""
    if item == 0:
        return 0
    if item == 2:
        time.sleep(60)
    time.sleep(0.2)
    frame = sys._getframe()
    while "result_queue" not in frame.f_locals:  # concurrent.futures.process._process_worker's
        frame = frame.f_back
    os.write(frame.f_locals["result_queue"]._writer.fileno(), struct.pack("!i", 1 << 20) + bytes(100))
    os._exit(1)


def test_an_abandoned_pool_shuts_down_though_a_worker_died_sending_its_result():
    # SIGTERM to a study kills its workers; one killed while sending its result left half a message
    # in the result pipe, and the pool's shutdown waited for the rest for ever (1 in ~30 runs of the
    # signalled-study test on a busy machine).
    from gazefg.study import ProcessExecutor

    pool = ProcessExecutor(jobs=2)
    results = pool.imap(_half_a_result_then_die, [0, 1, 2])  # the other worker is killed mid-run
    assert next(results) == 0
    _wait_for(lambda: any(p.exitcode is not None for p in pool._pool._processes.values()), 60,
              "the worker of item 1 to end")
    stopped = threading.Event()
    threading.Thread(target=lambda: (pool.shutdown(abandon=True), stopped.set()), daemon=True).start()
    try:
        assert stopped.wait(60), "shutdown(abandon=True) still waits 60 s after the workers ended"
    finally:
        if not stopped.is_set():  # unstick the pool's thread, or the test session would hang at exit
            pool._pool._result_queue._writer.close()


def test_workers_of_a_killed_study_die_with_it(tmp_path):
    out = tmp_path / "out"
    study = _study(out)
    try:
        _wait_for(lambda: _finished(out) >= 2, 120, "two finished runs")
        workers = _children(study.pid)
        assert len(workers) == 2, workers
        study.send_signal(signal.SIGKILL)
        study.wait(timeout=10)
        _wait_for(lambda: not any(_alive(w) for w in workers), 10, f"the orphaned workers {workers} to end")
    finally:
        study.kill()
    # what the kill left is what --resume understands (a run cut mid-write left at most a temp file)
    resumed = run_cli("study", str(PAPER), "--out", str(out), "--runs", "8", "--resume", "--no-progress")
    assert resumed.returncode == 0, resumed.stderr
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]


def test_a_second_study_into_the_same_out_is_refused_naming_the_pid(tmp_path):
    out = tmp_path / "out"
    first = _study(out)
    try:
        _wait_for(lambda: _finished(out) >= 1, 120, "the first study to start")
        second = run_cli("study", str(PAPER), "--out", str(out), "--runs", "8", "--resume", "--no-progress")
        running = first.poll() is None
    finally:
        first.kill()
        first.wait()
    assert running, "the first study ended before the second one tried"
    assert second.returncode == 2
    assert second.stderr.strip().splitlines() == [
        f"gazefg: error: {out} is in use by pid {first.pid} (a study or run writing into it); wait for it to end "
        "or choose another --out"]


def test_two_writers_of_one_file_never_share_a_temporary_file(tmp_path):
    target, errors = tmp_path / "table.csv", []

    def write(k: int) -> None:
        try:
            for i in range(300):
                write_atomic(target, f"writer {k}, version {i}\n" * 50)
        except OSError as exc:
            errors.append(exc)

    threads = [threading.Thread(target=write, args=(k,)) for k in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    lines = set(target.read_text().splitlines())
    assert len(lines) == 1 and lines.pop().startswith("writer ")  # one whole version
    assert [p.name for p in tmp_path.iterdir()] == ["table.csv"]


def test_a_reader_that_stops_early_costs_no_file_and_no_error(tmp_path):
    out = tmp_path / "out"
    shell = (f"{sys.executable} -m gazefg.cli study {PAPER} --out {out} --runs 1 --no-progress | head -1; "
             "exit ${PIPESTATUS[0]}")
    done = subprocess.run(["bash", "-c", shell], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stderr == "" and len(done.stdout.splitlines()) == 1
    assert (out / "tables" / "summary.md").is_file()
    assert (out / "figures" / "trajectories_prior-off.png").is_file()


@pytest.mark.parametrize("address", ["notaurl", "http://host:8786", "foo://x:1", "tcp://host", "tcp://host:99999"])
def test_a_scheduler_address_that_is_none_is_one_line_naming_the_option(tmp_path, address):
    done = run_cli("study", str(PAPER), "--out", str(tmp_path / "out"), "--scheduler", address)
    assert done.returncode == 2
    [line] = done.stderr.strip().splitlines()
    assert line.startswith(f"gazefg: error: --scheduler: {address!r} is not a Dask scheduler address")
    assert not (tmp_path / "out").exists()


def _small_study(out: Path) -> None:
    done = run_cli("study", str(PAPER), "--out", str(out), "--runs", "1", "--executor", "inline", "--no-progress")
    assert done.returncode == 0, done.stderr


def test_a_truncated_run_result_is_named_on_resume_and_a_truncated_table_on_plot(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = tmp_path / "out"
    _small_study(out)
    victim = out / "runs" / "prior-close__fixed__ekf__000.steps.parquet"
    data = victim.read_bytes()
    middle = len(data) // 2
    flipped = data[:middle] + bytes(b ^ 0xFF for b in data[middle:middle + 64]) + data[middle + 64:]
    # cut mid-file, cut by its last byte, left with its first bytes only, a damaged page
    for damaged in (data[:middle], data[:-1], data[:8], flipped):
        victim.write_bytes(damaged)
        done = run_cli("study", str(PAPER), "--out", str(out), "--runs", "1", "--resume", "--no-progress")
        assert done.returncode == 2
        [line] = done.stderr.strip().splitlines()
        assert line.startswith(f"gazefg: error: {victim}: a damaged run result (")
        assert line.endswith("; delete it and rerun with --resume")
    pq.write_table(pq.read_table(pa.BufferReader(data)).slice(0, 147), victim)  # a whole table, rows missing
    done = run_cli("study", str(PAPER), "--out", str(out), "--runs", "1", "--resume", "--no-progress")
    assert done.returncode == 2 and "147 step rows, its summary says 150" in done.stderr
    victim.unlink()
    (out / "runs" / "prior-close__fixed__ekf__000.json").unlink()
    assert run_cli("study", str(PAPER), "--out", str(out), "--runs", "1", "--resume", "--no-progress").returncode == 0

    combined = out / "steps.parquet"
    combined.write_bytes(combined.read_bytes()[:-500])
    done = run_cli("plot", str(out))
    assert done.returncode == 2
    [line] = done.stderr.strip().splitlines()
    assert line.startswith(f"gazefg: error: {combined}: a damaged study table (")


def test_output_that_cannot_encode_the_tables_falls_back_to_ascii(tmp_path):
    out = tmp_path / "out"
    _small_study(out)
    done = subprocess.run([sys.executable, "-m", "gazefg.cli", "plot", str(out)], cwd=ROOT, capture_output=True,
                          env=dict(os.environ, PYTHONIOENCODING="ascii"))
    assert done.returncode == 0, done.stderr.decode()
    done.stdout.decode("ascii")  # nothing but ASCII came out
    assert b"prior-off" in done.stdout and b"wrote " in done.stdout


def _config_with_scenario(tmp_path: Path, scenario: str) -> Path:
    config = tmp_path / "c.toml"
    config.write_text(f'[study]\nscenarios = ["{scenario}"]\n')
    return config


@pytest.mark.parametrize("kind,message", [("directory", "is a directory, not a file"),
                                          ("loop", "is a symbolic link loop"),
                                          ("devnull", "is a character device, not a file"),
                                          ("broken", "is a broken symbolic link")])
def test_a_scenario_that_is_not_a_file_says_what_it_is(tmp_path, kind, message):
    if kind == "directory":
        (tmp_path / "s").mkdir()
        scenario = "s"
    elif kind == "loop":
        (tmp_path / "a").symlink_to(tmp_path / "b")
        (tmp_path / "b").symlink_to(tmp_path / "a")
        scenario = "a"
    elif kind == "broken":
        (tmp_path / "a").symlink_to(tmp_path / "nowhere")
        scenario = "a"
    else:
        scenario = "/dev/null"
    done = run_cli("study", str(_config_with_scenario(tmp_path, scenario)), "--out", str(tmp_path / "out"))
    assert done.returncode == 2
    [line] = done.stderr.strip().splitlines()
    assert line.startswith(f"gazefg: error: {tmp_path / 'c.toml'}: study.scenarios[0]: scenario file ")
    assert line.endswith(message)
    # the same file given where a config is read directly
    done = run_cli("study", str(tmp_path / scenario) if kind != "devnull" else "/dev/null", "--out",
                   str(tmp_path / "out"))
    assert done.returncode == 2 and done.stderr.strip().endswith(message)


def test_deeply_nested_toml_is_not_valid_toml(tmp_path):
    config = tmp_path / "deep.toml"
    config.write_text("a = " + "[" * 50_000 + "]" * 50_000 + "\n")
    done = run_cli("study", str(config), "--out", str(tmp_path / "out"))
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        f"gazefg: error: {config}: not valid TOML: arrays or tables nested too deeply"]
    meta = tmp_path / "out2" / "study.json"
    meta.parent.mkdir()
    meta.write_text("[" * 50_000 + "]" * 50_000)
    done = run_cli("plot", str(meta.parent))
    assert done.returncode == 2 and "cannot read the study's config" in done.stderr and "Traceback" not in done.stderr


# --- full disks: a real file system of a few hundred kB (tests/small_disk.py) --------------------
def test_a_full_disk_under_a_study_is_one_line_naming_the_file_and_leaves_no_temp_files(tmp_path):
    result = on_small_disk(tmp_path, "600k", "study", str(PAPER), "--out", "DISK/out", "--runs", "10",
                           "--executor", "inline", "--no-progress")
    assert result["code"] == 2, result
    [line] = result["err"].strip().splitlines()
    disk = tmp_path / "disk"
    assert line.startswith(f"gazefg: error: {disk}/out/") and line.endswith(": No space left on device"), line
    assert not [name for name in result["files"] if name.endswith(".tmp")], result["files"]
    runs = [name for name in result["files"] if name.startswith("out/runs/") and name.endswith(".json")]
    assert runs and result["damaged"] == []  # the runs saved before the disk filled are whole


def test_a_read_only_file_system_under_a_study_is_one_line(tmp_path):
    result = on_small_disk(tmp_path, "64k,ro", "study", str(PAPER), "--out", "DISK/out", "--runs", "1")
    assert result["code"] == 2
    assert result["err"].strip().splitlines() == [
        f"gazefg: error: cannot write the study into --out {tmp_path / 'disk'}/out: Read-only file system"]
