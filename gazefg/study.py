"""Studies: a grid of scenarios × policies × estimators × runs, each run an independent seeded episode.

Runs go through a pluggable executor (in-process, a local process pool, …). Each finished run is
written at once, atomically, under ``OUT/runs/``; the combined ``summary.csv`` and
``steps.parquet`` (:mod:`gazefg.steptable`) are rebuilt from those files, so a study stopped at
any point keeps every finished run and ``--resume`` continues it. Seeds: run r of every scenario,
policy and estimator gets the same seed (common random numbers), derived from the study seed.
"""

from __future__ import annotations

import fcntl
import functools
import json
import multiprocessing
import multiprocessing.connection
import os
import shutil
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import ExitStack, contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .config import StudyConfig, StudySection
from .errors import GazefgError, StudyError
from .estimators import belief_rng
from .files import TEMP_SUFFIX, csv_text, write_atomic
from .loop import StepRecord, run_episode
from .parts import build_parts
from .registry import Registry
from .rig import Rig
from .scenario import Scenario
from .schema import check_value
from .signals import die_with_parent, worker_signals
from .steptable import (
    CSV_FILE,
    CSV_RUN_SUFFIX,
    RUN_SUFFIX,
    STEPS_FILE,
    DamagedTable,
    combine,
    csv_bytes,
    parquet_bytes,
    read_csv_table,
    read_table,
    table_of,
)
from .world import Truth, World

if TYPE_CHECKING:
    import pyarrow as pa

__all__ = ["RunSpec", "RunResult", "Episode", "run_seed", "plan_runs", "episode", "run_one", "run_study", "EXECUTORS",
           "InlineExecutor", "ProcessExecutor", "Unseen", "assemble", "finished_keys", "read_meta", "read_run",
           "locked"]

RUNS_DIR = "runs"
META_FILE = "study.json"
#: held (``flock``) by the process writing into a study's output directory; holds its pid
LOCK_FILE = ".lock"


@dataclass(frozen=True)
class RunSpec:
    """One episode of a study."""

    scenario: str
    policy: str
    estimator: str
    run: int
    seed: int

    def __post_init__(self) -> None:
        if self.seed < 0:
            raise StudyError(f"a run's seed must be >= 0, got {self.seed}")

    @property
    def key(self) -> str:
        """File stem of the run's results."""
        return f"{self.scenario}__{self.policy}__{self.estimator}__{self.run:03d}"


@dataclass(frozen=True)
class RunResult:
    """What a finished run hands back: its summary row and its per-step rows (:func:`step_row`)."""

    spec: RunSpec
    summary: dict[str, Any]
    steps: list[dict[str, Any]]


@dataclass(frozen=True)
class SavedRun:
    """A finished run as the files it is saved as: its summary (JSON) and its step table (the bytes
    of a Parquet file). Rendered where the run ran, so the process writing a study's results does no
    per-step work."""

    spec: RunSpec
    summary_json: str
    steps_parquet: bytes

    @classmethod
    def of(cls, result: RunResult) -> SavedRun:
        table = table_of(result.steps)
        return cls(result.spec, json.dumps(result.summary), parquet_bytes(table))


def run_seed(study_seed: int, run: int) -> int:
    """The seed of run ``run`` (0-based) of a study seeded with ``study_seed``."""
    return int(np.random.SeedSequence([int(study_seed), int(run)]).generate_state(1)[0])


def plan_runs(config: StudyConfig, runs: int | None = None, seed: int | None = None) -> list[RunSpec]:
    """Every run of the study, in the order results are reported."""
    n = config.study.runs if runs is None else check_value(StudySection, "runs", runs, "--runs")
    base = config.study.seed if seed is None else check_value(StudySection, "seed", seed, "--seed")
    return [
        RunSpec(s.name, p, e, r, run_seed(base, r))
        for s in config.scenarios
        for p in config.study.policies
        for e in config.study.estimators
        for r in range(n)
    ]


# --- one run ----------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Episode:
    """What one played episode leaves: its scenario and rig, the step records, the world's final truth
    (``None`` without ground truth)."""

    scenario: Scenario
    rig: Rig
    records: list[StepRecord]
    truth: Truth | None


def episode(config: StudyConfig, spec: RunSpec,
            on_step: Callable[[StepRecord, World], None] | None = None) -> Episode:
    """Play the episode of ``spec``: the rig, world, belief, policy and navigator ``config`` builds,
    seeded by ``spec.seed``. ``on_step(record, world)`` is called after every step, with the world
    still live (e.g. to grab its camera frames). The one place a run's episode is set up, so any
    re-run of a study's run (``studies/paper_bullet.py``) is the same episode."""
    scenario = config.scenario(spec.scenario)
    rig = config.build_rig()
    parts = build_parts(config.settings, scenario, rig, config.choice("estimators", spec.estimator),
                        config.choice("policies", spec.policy), config.choice("worlds", config.study.world),
                        belief_rng(spec.seed))
    world = parts.world
    hook = None if on_step is None else (lambda record: on_step(record, world))
    try:
        records, final = run_episode(
            world,
            parts.belief,
            parts.policy,
            parts.navigator,
            rig,
            steps=config.study.steps,
            seed=spec.seed,
            dt=config.study.dt,
            initial_mode=config.study.initial_mode,
            on_step=hook,
        ), world.truth()
    except GazefgError as exc:
        raise StudyError(f"run {spec.key} (seed {spec.seed}) failed: {exc}") from exc
    finally:
        world.close()
    return Episode(scenario, rig, records, final)


def run_one(config: StudyConfig, spec: RunSpec) -> RunResult:
    """Run one episode of ``spec`` and turn its records into table rows."""
    played = episode(config, spec)
    steps = [step_row(config.study.name, spec, r, played.rig.mode_names) for r in played.records]
    visited = None if played.truth is None else played.truth.visited
    return RunResult(spec, summary_row(spec, played.records, played.scenario, visited), steps)


def run_saved(config: StudyConfig, spec: RunSpec) -> SavedRun:
    """:func:`run_one`, rendered to its files' contents (what the study's workers run)."""
    return SavedRun.of(run_one(config, spec))


def _f(x: float | None) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)


def step_row(study: str, spec: RunSpec, r: StepRecord, mode_names: tuple[str, ...]) -> dict[str, Any]:
    """One row of the step table: the columns docs/studies.md lists (landmarks 1-based), as Python
    values — floats, ints, bools, text, and ``None`` where there is no value (no ground truth, a
    policy that scores nothing)."""
    d = r.decision
    chosen = mode_names.index(d.mode) if d.mode in mode_names else None
    row: dict[str, Any] = {
        "study": study, "scenario": spec.scenario, "estimator": spec.estimator, "policy": spec.policy,
        "run": spec.run, "seed": spec.seed, "t": r.t,
    }
    pose = r.true_pose if r.true_pose is not None else np.full(3, np.nan)
    row.update(true_x=_f(pose[0]), true_y=_f(pose[1]), true_theta_rad=_f(pose[2]),
               odom_x=float(r.odom_pose[0]), odom_y=float(r.odom_pose[1]), odom_theta_rad=float(r.odom_pose[2]),
               v=r.control[0], omega=r.control[1], observed_mode=r.observed_mode or "", mode=d.mode or "",
               n_obs=r.n_obs, seen=";".join(str(j + 1) for j in r.seen), current=r.current + 1,
               done=bool(r.done), entropy=_f(r.entropy))
    if r.gaze is not None:
        row.update({f"gaze{c + 1}_deg": float(np.degrees(g)) for c, g in enumerate(r.gaze.tolist())})
    has_scores = len(d.scores) == len(mode_names) and chosen is not None
    row.update(gain_current=_f(d.gain_current[chosen]) if has_scores else None,
               gain_next=_f(d.gain_next[chosen]) if has_scores else None,
               switch_cost=d.switch_cost,
               reward=_f(d.scores[chosen]) if has_scores else None)
    for m, name in enumerate(mode_names):
        row[f"score_{name}"] = _f(d.scores[m]) if has_scores else None
    for j, (mu, cov) in enumerate(zip(r.means, r.covs), start=1):
        row.update({f"l{j}_x": float(mu[0]), f"l{j}_y": float(mu[1]), f"l{j}_sxx": float(cov[0, 0]),
                    f"l{j}_sxy": float(cov[0, 1]), f"l{j}_syy": float(cov[1, 1])})
        true = r.true_landmarks_robot[j - 1] if r.true_landmarks_robot is not None else (np.nan, np.nan)
        row.update({f"l{j}_true_x": _f(true[0]), f"l{j}_true_y": _f(true[1])})
        row[f"visited_{j}"] = None if r.visited is None else bool(r.visited[j - 1])
    row.update(t_estimate_ms=r.t_estimate_ms, t_decide_ms=r.t_decide_ms)
    row.update(r.info)
    return row


def summary_row(spec: RunSpec, records: list[StepRecord], scenario: Scenario,
                visited: np.ndarray | None) -> dict[str, Any]:
    """One row of ``summary.csv``: visits (at the end of the run; empty without ground truth), first
    sightings (step, empty if never), final entropy."""
    n = scenario.n_landmarks
    first_seen = {}
    for r in records:
        for j in r.seen:
            first_seen.setdefault(j, r.t)
    row: dict[str, Any] = {"scenario": spec.scenario, "policy": spec.policy, "estimator": spec.estimator,
                           "run": spec.run, "seed": spec.seed,
                           "visited": "" if visited is None else int(visited.sum()),
                           "visited_all": "" if visited is None else str(bool(visited.all())).lower()}
    row.update({f"first_seen_{j + 1}": first_seen.get(j, "") for j in range(n)})
    final = _f(records[-1].entropy) if records else None
    row["final_entropy"] = "" if final is None else final
    row["steps"] = len(records)
    row["pan_travel_deg"] = pan_travel_deg(records)
    return row


def pan_travel_deg(records: list[StepRecord]) -> float:
    """How far the pans turned over a run, summed over the cameras, degrees (the paper's rig: 40°
    per camera that changes between the modes)."""
    travel = sum(float(np.abs(r.gaze - r.observed_gaze).sum()) for r in records
                 if r.gaze is not None and r.observed_gaze is not None)
    return float(np.degrees(travel))


# --- executors --------------------------------------------------------------------------------
class InlineExecutor:
    """Runs everything in this process, in order (tests, debugging)."""

    def __init__(self, jobs: int | None = None):
        del jobs  # one process, whatever is asked

    def imap(self, fn: Callable, items: Iterable) -> Iterator:
        for item in items:
            yield fn(item)

    def finished(self) -> Iterator:
        return iter(())

    def shutdown(self, abandon: bool = False) -> None:
        pass


class Unseen:
    """An executor's submitted runs whose results it has not handed out yet: what ``finished`` owes
    the runner after an interruption (a run may complete while the interrupt arrives)."""

    def __init__(self) -> None:
        self._futures: set = set()

    def __len__(self) -> int:
        return len(self._futures)

    def __iter__(self) -> Iterator:
        return iter(list(self._futures))

    def hand_out(self, futures: Iterable, completed: Iterable) -> Iterator:
        """Yield the results of ``futures`` in the order ``completed`` gives them as they finish."""
        self._futures = set(futures)
        for future in completed:
            self._futures.discard(future)
            yield future.result()

    def finished(self, succeeded: Callable[[Any], bool]) -> Iterator:
        """Yield the results not handed out of the futures for which ``succeeded(future)`` holds."""
        for future in self:
            if succeeded(future):
                self._futures.discard(future)
                yield future.result()


def _worker_init(parent_pid: int) -> None:
    """Initializer of a pool worker: it dies with the study process whatever ends that (SIGKILL
    included; :func:`gazefg.signals.die_with_parent`), and leaves Ctrl-C to it
    (:func:`gazefg.signals.worker_signals`)."""
    worker_signals()
    die_with_parent(parent_pid if multiprocessing.get_start_method() == "fork" else None)


#: The most worker processes a local pool starts per core: a run is CPU-bound, so more workers than
#: cores only share the cores and add a process's memory each (64 workers took 4.8 GB).
WORKERS_PER_CORE = 2


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity where the OS says, else all of them)."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def worker_count(jobs: int | None, n_runs: int, cores: int | None = None) -> tuple[int, str | None]:
    """The worker processes a local pool starts for ``n_runs`` runs when ``jobs`` are asked for
    (``None``: one per core): at most one per run and :data:`WORKERS_PER_CORE` per core (``cores``:
    default :func:`usable_cores`), at least one; and, when that is fewer than asked, why."""
    cores = usable_cores() if cores is None else cores
    if jobs is None:
        return max(1, min(cores, n_runs)), None
    n = max(1, min(jobs, n_runs, WORKERS_PER_CORE * cores))
    if n == jobs:
        return n, None
    runs, on = f"{n_runs} run{'s' if n_runs != 1 else ''}", f"{cores} core{'s' if cores != 1 else ''}"
    return n, (f"{runs} on {on}; using {n} worker process{'es' if n != 1 else ''} "
               f"(at most one per run and {WORKERS_PER_CORE} per core)")


class ProcessExecutor:
    """A local process pool (default: one worker per core; at most one per run and
    :data:`WORKERS_PER_CORE` per core, :func:`worker_count`); yields results as runs finish. Its
    workers die with the study process, whatever kills it."""

    def __init__(self, jobs: int | None = None):
        if jobs is not None and jobs < 1:
            raise StudyError(f"--jobs must be >= 1, got {jobs}")
        self.jobs = jobs
        self._pool: ProcessPoolExecutor | None = None
        self._unseen = Unseen()

    def imap(self, fn: Callable, items: Iterable) -> Iterator:
        items = list(items)
        self._pool = ProcessPoolExecutor(max_workers=worker_count(self.jobs, len(items))[0],
                                         initializer=_worker_init, initargs=(os.getpid(),))
        futures = [self._pool.submit(fn, item) for item in items]
        yield from self._unseen.hand_out(futures, as_completed(futures))

    def finished(self) -> Iterator:
        """Results of runs that completed but were not handed out yet (after an interruption)."""
        yield from self._unseen.finished(lambda f: f.done() and not f.cancelled() and f.exception() is None)

    def shutdown(self, abandon: bool = False) -> None:
        """Wait for the pool to finish; with ``abandon``, kill the runs in progress first (their
        results would be thrown away: an interrupted or failed study keeps only finished runs)."""
        if self._pool is None:
            return
        if abandon:
            workers = list((self._pool._processes or {}).values())
            for process in workers:
                process.kill()
            # A worker killed while it was sending its result leaves half a message in the result
            # pipe, and the pool's manager thread waits for the rest for ever: CPython's pool keeps
            # the pipe's write end open in this process too. Once every worker has ended, closing
            # that end makes the thread read end-of-file: it marks the pool broken, fails the runs
            # still pending and ends, so that the shutdown below returns.
            running = [process.sentinel for process in workers]  # ready once the process has ended
            deadline = time.monotonic() + 30.0
            while running and deadline > time.monotonic():  # wait() returns when any one is ready
                ended = multiprocessing.connection.wait(running, timeout=deadline - time.monotonic())
                running = [sentinel for sentinel in running if sentinel not in ended]
            writer = getattr(getattr(self._pool, "_result_queue", None), "_writer", None)
            if writer is not None and not running:
                writer.close()
        self._pool.shutdown(wait=True, cancel_futures=True)


#: name → "module:Class"; an executor takes ``jobs`` and offers ``imap(fn, items)`` (results as runs
#: finish), ``finished()`` (results completed but not yet handed out) and ``shutdown(abandon=False)``
#: (``abandon``: runs still in progress are not waited for).
EXECUTORS = Registry(
    "executor",
    {
        "inline": "gazefg.study:InlineExecutor",
        "process": "gazefg.study:ProcessExecutor",
        "distributed": "gazefg.cluster:DaskExecutor",
    },
)


# --- files ------------------------------------------------------------------------------------
def _save_run(out: Path, result: SavedRun | RunResult) -> None:
    saved = result if isinstance(result, SavedRun) else SavedRun.of(result)
    runs = out / RUNS_DIR
    write_atomic(runs / f"{saved.spec.key}{RUN_SUFFIX}", saved.steps_parquet)
    # the summary goes last: its presence marks the run as finished
    write_atomic(runs / f"{saved.spec.key}.json", saved.summary_json)


def finished_keys(out: Path) -> set[str]:
    """Keys of the runs whose results are complete in ``out``."""
    runs = out / RUNS_DIR
    return {p.name[: -len(".json")] for p in runs.glob("*.json")} if runs.is_dir() else set()


def read_meta(out: str | Path) -> dict[str, Any]:
    """The study's ``OUT/study.json`` (resolved config and run plan); a missing, unreadable or
    malformed one is a :class:`StudyError` naming the file."""
    file = Path(out) / META_FILE
    if not file.is_file():
        raise StudyError(f"{out} holds no study results ({META_FILE} not found)")
    try:
        meta = json.loads(file.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise StudyError(f"{file}: cannot read the study's config and run plan ({exc})") from None
    except RecursionError:
        raise StudyError(f"{file}: cannot read the study's config and run plan (nested too deeply)") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("config"), dict) or not isinstance(meta.get("plan"), list):
        raise StudyError(f"{file}: not a gazefg study file (no config and run plan)")
    return meta


def _damaged(file: Path, why: object) -> StudyError:
    return StudyError(f"{file}: a damaged run result ({why}); delete it and rerun with --resume")


def _run_files(out: Path, key: str) -> tuple[dict[str, Any], pa.Table]:
    """The summary row of the finished run ``key`` and its step table, checked: a file that is cut
    short, not UTF-8 JSON or Parquet, or a table not the length its summary says is a
    :class:`StudyError` naming it. A run saved by an older gazefg, whose step table is
    ``<key>.steps.csv``, is read from that (checked the same way)."""
    file = out / RUNS_DIR / f"{key}.json"
    try:
        summary = json.loads(file.read_text(encoding="utf-8"))
        if not isinstance(summary, dict):
            raise ValueError("not a JSON object")
    except (ValueError, RecursionError) as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise _damaged(file, exc) from None
    file = out / RUNS_DIR / f"{key}{RUN_SUFFIX}"
    try:
        try:
            table = read_table(file)
        except FileNotFoundError:
            legacy = out / RUNS_DIR / f"{key}{CSV_RUN_SUFFIX}"
            if not legacy.is_file():
                raise
            file = legacy
            table = read_csv_table(file)
    except FileNotFoundError:
        raise _damaged(file, "missing") from None
    except DamagedTable as exc:
        raise _damaged(file, exc) from None
    if isinstance(summary.get("steps"), int) and table.num_rows != summary["steps"]:
        raise _damaged(file, f"{table.num_rows} step rows, its summary says {summary['steps']}")
    return summary, table


def read_run(out: Path, key: str) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The summary row and the step rows (as :func:`step_row` wrote them, ``None`` where there is
    no value) of the finished run ``key``, checked as :func:`_run_files` does."""
    summary, table = _run_files(out, key)
    return summary, table.to_pylist()


def assemble(out: str | Path) -> list[dict[str, Any]]:
    """Rebuild ``summary.csv`` and ``steps.parquet`` from the finished runs, in the study's order;
    and ``steps.csv`` if there is one (a ``--csv`` export, or an older gazefg's table), so that it
    never shows fewer runs than the Parquet table."""
    out = Path(out)
    meta = read_meta(out)
    done = finished_keys(out)
    summaries, tables = [], []
    for spec in (RunSpec(**s) for s in meta["plan"]):
        if spec.key not in done:
            continue
        summary, table = _run_files(out, spec.key)
        summaries.append(summary)
        tables.append(table)
    write_atomic(out / "summary.csv", csv_text(summaries) if summaries else "")
    try:
        combined = combine(tables)
    except DamagedTable as exc:
        raise StudyError(f"{out / RUNS_DIR}: {exc}") from None
    write_atomic(out / STEPS_FILE, parquet_bytes(combined))
    if (out / CSV_FILE).is_file():
        write_atomic(out / CSV_FILE, csv_bytes(combined))
    return summaries


#: what a study writes into its output directory besides study.json (and all --overwrite removes)
_OUTPUTS = (RUNS_DIR, "summary.csv", STEPS_FILE, CSV_FILE, "figures", "tables")


def _first_difference(old: Any, new: Any, at: str) -> str | None:
    """Where two JSON-like values first differ, as ``"key: old → new"``; None if equal."""
    if isinstance(old, dict) and isinstance(new, dict):
        for key in sorted(set(old) | set(new)):
            found = _first_difference(old.get(key), new.get(key), f"{at}.{key}")
            if found is not None:
                return found
        return None
    return None if old == new else f"{at}: {old!r} there, {new!r} now"


def _prepare(out: Path, config: StudyConfig, plan: list[RunSpec], resume: bool, overwrite: bool) -> set[str]:
    meta = {"config": config.to_dict(), "config_path": config.path, "plan": [asdict(s) for s in plan]}
    meta_file = out / META_FILE
    if out.exists() and not out.is_dir():
        raise StudyError(f"--out {out} is a file, not a directory; choose another --out")
    ours = [name for name in _OUTPUTS if (out / name).exists()]
    if ours and not meta_file.exists():
        raise StudyError(f"{out} holds {', '.join(ours)} but no {META_FILE}: it is not a gazefg study; "
                         f"choose another --out")
    if meta_file.exists() and not overwrite:
        old = read_meta(out)
        if not resume:
            raise StudyError(
                f"{out} already holds a study ({len(finished_keys(out))} finished runs); pass --resume to "
                f"continue it or --overwrite to start again"
            )
        for key in finished_keys(out):  # a damaged run is reported now, not after the rest has run
            _run_files(out, key)
        differs = _first_difference(old["config"], json.loads(json.dumps(meta["config"])), "config")
        if differs is None and old["plan"] != meta["plan"]:
            differs = (f"the plan has {len(old['plan'])} runs there, {len(plan)} now" if len(old["plan"]) != len(plan)
                       else "the runs' seeds differ (another --seed)")
        if differs is not None:
            raise StudyError(f"{out} holds a study with another config, seed or run count ({differs}); "
                             f"--resume needs the same")
    try:
        if overwrite and meta_file.exists():
            for name in (*_OUTPUTS, META_FILE):
                target = out / name
                if target.is_dir():
                    shutil.rmtree(target)
                elif target.exists():
                    target.unlink()
        (out / RUNS_DIR).mkdir(parents=True, exist_ok=True)
        # Left by a writer that was killed outright (the lock says none is writing now).
        for folder in (out, *(out / name for name in _OUTPUTS)):
            for stale in folder.glob(f".*{TEMP_SUFFIX}") if folder.is_dir() else ():
                stale.unlink()
        write_atomic(meta_file, json.dumps(meta, indent=1))
    except OSError as exc:
        where = f" ({exc.filename})" if exc.filename else ""
        raise StudyError(f"cannot write the study into --out {out}: {exc.strerror or exc}{where}") from None
    return finished_keys(out)


@contextmanager
def locked(out: str | Path) -> Iterator[None]:
    """Hold ``OUT/.lock`` (an ``flock``, released whenever the process ends, however): one process at a
    time writes into a study's output directory. Creates ``out`` if need be; a directory already held
    is a :class:`StudyError` naming the pid that holds it."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise StudyError(f"--out {out} is a file, not a directory; choose another --out")
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd = os.open(out / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError as exc:
        raise StudyError(f"cannot write the study into --out {out}: {exc.strerror or exc}") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "?"
            raise StudyError(f"{out} is in use by pid {holder} (a study or run writing into it); wait for it "
                             f"to end or choose another --out") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock


def run_study(
    config: StudyConfig,
    out: str | Path,
    *,
    runs: int | None = None,
    seed: int | None = None,
    resume: bool = False,
    overwrite: bool = False,
    executor: str = "process",
    jobs: int | None = None,
    progress: bool = True,
    specs: list[RunSpec] | None = None,
    scheduler: str | None = None,
) -> list[dict[str, Any]]:
    """Run (or continue) a study into ``out``; returns the summary rows of every finished run.

    ``specs`` replaces the planned runs (``gazefg run`` passes one run with its own seed).
    ``scheduler`` is a Dask scheduler's address, for the ``distributed`` executor.
    Interrupted (Ctrl-C, SIGTERM) or failing (a run's error, a full disk), it stops the runs in
    progress, keeps the finished ones, rebuilds the combined tables and re-raises. One process at a
    time writes into ``out`` (:func:`locked`).
    """
    out = Path(out)
    plan = plan_runs(config, runs, seed) if specs is None else list(specs)
    # the executor first: one that cannot start (no scheduler answers, ...) leaves --out untouched
    pool = EXECUTORS.make(executor, jobs=jobs, **({} if scheduler is None else {"scheduler": scheduler}))
    with ExitStack() as stack:
        try:
            stack.enter_context(locked(out))
            done = _prepare(out, config, plan, resume, overwrite)
        except BaseException:
            pool.shutdown()
            raise
        todo = [spec for spec in plan if spec.key not in done]
        bar = _Bar(progress, len(plan), len(plan) - len(todo))
        abandon = True
        try:
            for result in pool.imap(functools.partial(run_saved, config), todo):
                _save_run(out, result)
                bar.advance()
            abandon = False
        except BaseException as exc:
            try:  # runs that completed while the last one was being written, then the combined tables
                for result in pool.finished():
                    _save_run(out, result)
                assemble(out)  # whatever finished stays readable in the combined tables
            except OSError:
                if not isinstance(exc, OSError):  # a full disk while saving after an interrupt: say so
                    raise
            raise
        finally:
            pool.shutdown(abandon=abandon)
            bar.close()
        return assemble(out)


class _Bar:
    """A rich progress bar over runs, or nothing."""

    def __init__(self, enabled: bool, total: int, completed: int):
        self._progress = None
        if enabled:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

            self._progress = Progress("[progress.description]{task.description}", BarColumn(),
                                      MofNCompleteColumn(), TimeRemainingColumn(), transient=False)
            self._progress.start()
            self._task = self._progress.add_task("runs", total=total, completed=completed)

    def advance(self) -> None:
        if self._progress is not None:
            self._progress.advance(self._task)

    def close(self) -> None:
        if self._progress is not None:
            self._progress.stop()

