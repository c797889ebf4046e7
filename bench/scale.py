"""Benchmark: how each estimator's step and decision grow with the number of landmarks N, against
the straightforward dense version of each, measured in the same run; and a study's throughput with
one and with two worker processes.

The world is a ring of N landmarks 1.25 m apart along the robot's circle (alternately 0.45 m inside
and outside it; the smallest circle, 0.8 m in radius, holds 4), priors 0.3 m off with variance 0.09
m², so the robot has a few landmarks in range whatever N is and makes a few stereo observations a
step. It circles at v = 0.1 m/s with the paper's control noise, steered from its true pose; the
cameras cycle through the six modes. Per step it times, as CPU time of this process with one BLAS
thread (the machine is shared: wall time would mostly measure the other users):

- the **step**: ``update(observations)`` + ``predict(odometry)`` + ``landmarks()``;
- the **entropy** the loop also records each step (``entropy()``), apart: it is the joint
  estimators' one O(N³) read;
- a **decision** of the active policy on that belief (``ActivePolicy.choose``: copy, predict, six
  modes × current and next landmark) with K = 10 and K = 100 draws (timed only; it does not steer).

Variants: ``ekf``, ``ekf-slam``, ``smoother`` with full ISAM2 and with the fixed lag (10 poses).
The **dense** version of each, on the same world and seeds, is what the estimators did before they
were structured: EKF-SLAM as filterpy's dense ``ExtendedKalmanFilter`` over the whole state
(``gazefg.testing.DenseSlamFilter``), the robot-frame belief as the dense product ``J Σ Jᵀ``, the
smoother's summary from gtsam's joint marginal of *every* key, and decisions by the joint reward on
every landmark; the EKF's straightforward decision reads (settles) the whole predicted copy. It runs
fewer steps at large N (``--dense-steps``).

Reported: medians over the steps (and 95th percentiles of the step), the fitted exponent b of each
cost ~ N^b (least squares on log–log over N ≥ 16), the ratio dense / structured, and the targets.
With ``--study`` it also times ``gazefg study studies/paper-precise.toml`` end to end as a user runs
it (subprocess, wall clock), with ``--jobs 1`` and ``--jobs 2`` interleaved ``--study-repeats``
times, and reports the medians, their ratio and the load average.

    python bench/scale.py [--json FILE] [--sizes 4 16 64 256] [--big] [--steps 100] [--study]
    python bench/scale.py --study-only [--study-repeats 3] [--study-runs R] [--json FILE]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: CPU time = this thread's work

import argparse  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from gtsam.symbol_shorthand import X  # noqa: E402

from gazefg import Control, Rig  # noqa: E402
from gazefg.estimators import make_estimator  # noqa: E402
from gazefg.estimators.joint import initial_moments, robot_frame_joint  # noqa: E402
from gazefg.models import gaussian_entropy  # noqa: E402
from gazefg.policy import make_policy  # noqa: E402
from gazefg.reward import landmark_information_gains, total_reward  # noqa: E402
from gazefg.reward.joint import joint_information_gains  # noqa: E402
from gazefg.scenario import Scenario  # noqa: E402
from gazefg.sim.kinematic import KinematicWorld  # noqa: E402
from gazefg.testing import DenseSlamFilter  # noqa: E402

from _common import circling_control, ring_scenario, write_json  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
clock = time.process_time  # CPU seconds of this process (see the module docstring)

SPEED = 0.1  # m/s
DT = 1.0  # s
SPACING = 1.25  # m between neighbouring landmarks along the ring
MIN_RADIUS = 0.8  # m: the smallest ring (one lap in 50 steps)
CONTROL_COV = np.diag([0.01, 0.01])  # the paper's Q
SAMPLES = (10, 100)
LAG = 10
VARIANTS = [("ekf", "ekf", {}), ("ekf-slam", "ekf-slam", {}), ("smoother", "smoother (ISAM2)", {}),
            ("smoother", f"smoother (lag {LAG})", {"lag": LAG})]


def radius(n: int) -> float:
    return max(MIN_RADIUS, n * SPACING / (2 * np.pi))


def ring_world(n: int, seed: int = 0) -> Scenario:
    """N landmarks along a circle about (0, R) (see the module docstring)."""
    return ring_scenario(n, radius(n), seed)


# --- the dense versions ------------------------------------------------------------------------------
class DenseJoint:
    """A joint belief computed densely: filterpy's EKF over the whole state (or the smoother's
    summary taken from gtsam's joint marginal of every key), ``J Σ Jᵀ`` for the robot frame, and
    the joint reward on every landmark."""

    def __init__(self, name: str, params: dict, scenario: Scenario):
        means, covs = scenario.robot_frame_prior()
        self.smoother = make_estimator(name, means, covs, control_cov=CONTROL_COV, **params) \
            if name == "smoother" else None
        self.filter = DenseSlamFilter(*initial_moments(means, covs))

    def update(self, observations) -> None:
        if not observations:
            return
        if self.smoother is None:
            for obs in observations:
                self.filter.update_observation(obs)
            return
        self.smoother.update(observations)  # gtsam's update; then every key's joint marginal:
        n = self.smoother.n_landmarks
        pose, points, joint = self.smoother._graph.moments(X(self.smoother._pose), range(n))
        self.filter = DenseSlamFilter(np.concatenate((pose, points.reshape(-1))), joint)
        self.smoother._stale = False  # its own summary is not read here: do not take its marginals too

    def predict(self, control: Control, dt: float) -> None:
        if self.smoother is not None:
            self.smoother.predict(control, dt)
        if control.v != 0.0 or control.omega != 0.0 or self.smoother is None:
            self.filter.predict_control(control.v, control.omega, dt, CONTROL_COV)

    def landmarks(self):
        means, joint = robot_frame_joint(self.filter.x, self.filter.P)
        n = len(means)
        return means, joint.reshape(n, 2, n, 2)[np.arange(n), :, np.arange(n), :]

    def entropy(self) -> float:
        return float(gaussian_entropy(robot_frame_joint(self.filter.x, self.filter.P)[1]))

    def decide(self, control: Control, current: int, rig: Rig, samples: int, rng) -> str:
        twin = DenseSlamFilter(self.filter.x.copy(), self.filter.P.copy())
        twin.predict_control(control.v, control.omega, DT, CONTROL_COV)
        means, joint = robot_frame_joint(twin.x, twin.P)
        targets = [current, (current + 1) % len(means)]
        gains = joint_information_gains(means, joint, targets, rig, samples, rng)
        return _best(gains, rig)


class DenseEkf:
    """The per-landmark EKF with the straightforward decision: predict a copy, read all of it."""

    def __init__(self, scenario: Scenario):
        self.belief = make_estimator("ekf", *scenario.robot_frame_prior(), control_cov=CONTROL_COV)
        self.update, self.predict = self.belief.update, self.belief.predict
        self.landmarks, self.entropy = self.belief.landmarks, self.belief.entropy

    def decide(self, control: Control, current: int, rig: Rig, samples: int, rng) -> str:
        twin = self.belief.copy()
        twin.predict(control, DT)
        means, covs = twin.landmarks()  # every filter predicted by filterpy
        targets = [current, (current + 1) % len(means)]
        return _best(landmark_information_gains(means[targets], covs[targets], rig, samples, rng), rig)


def _best(gains: np.ndarray, rig: Rig) -> str:
    scores = total_reward(gains[0], gains[1], np.zeros(len(rig.mode_names)), _WEIGHTS)
    return rig.mode_names[int(scores.argmax())]


_WEIGHTS = make_policy("active", Rig.paper()).weights


# --- timing ------------------------------------------------------------------------------------------
def run(name: str, params: dict, n: int, steps: int, rig: Rig, dense: bool) -> dict[str, list[float]]:
    """Per-step CPU times (ms) of one variant on the N-landmark ring."""
    scenario = ring_world(n)
    world = KinematicWorld(scenario, rig, CONTROL_COV, dt=DT)
    world.reset(1)
    if dense:
        belief = DenseEkf(scenario) if name == "ekf" else DenseJoint(name, params, scenario)
    else:
        belief = make_estimator(name, *scenario.robot_frame_prior(), control_cov=CONTROL_COV, **params)
        policies = {k: make_policy("active", rig, dt=DT, samples=k) for k in SAMPLES}
        for k, policy in policies.items():
            policy.reset(np.random.default_rng(k))
    rngs = {k: np.random.default_rng(k) for k in SAMPLES}
    times: dict[str, list[float]] = {"step": [], "entropy": [], "n_obs": [], **{f"decide{k}": [] for k in SAMPLES}}
    modes = rig.mode_names
    for t in range(steps):
        observations = world.observe(rig.gaze(modes[t % len(modes)]))
        control = circling_control(world.truth().pose, radius(n), SPEED)
        tic = clock()
        belief.update(observations)
        belief.predict(control, DT)
        belief.landmarks()
        times["step"].append(clock() - tic)
        tic = clock()
        belief.entropy()
        times["entropy"].append(clock() - tic)
        for k in SAMPLES:
            tic = clock()
            if dense:
                belief.decide(control, t % n, rig, k, rngs[k])
            else:
                policies[k].choose(belief, control, t % n)
            times[f"decide{k}"].append(clock() - tic)
        times["n_obs"].append(len(observations))
        world.apply(control, rig.gaze(modes[(t + 1) % len(modes)]))
    return {key: [1e3 * v for v in values] if key != "n_obs" else values for key, values in times.items()}


METRICS = ("step", "entropy", "decide10", "decide100")


def summarise(times: dict[str, list[float]]) -> dict[str, float]:
    row = {f"{m}_p50_ms": float(np.median(times[m])) for m in METRICS}
    row["step_p95_ms"] = float(np.percentile(times["step"], 95))
    row["observations_per_step"] = float(np.mean(times["n_obs"]))
    row["steps"] = len(times["step"])
    return row


def exponent(sizes: list[int], values: list[float]) -> float | None:
    """b of values ~ N^b, least squares on log–log over N ≥ 16 (at least two sizes), else None."""
    pairs = [(n, v) for n, v in zip(sizes, values) if n >= 16 and v > 0]
    if len(pairs) < 2:
        return None
    x, y = np.log([p[0] for p in pairs]), np.log([p[1] for p in pairs])
    return float(np.polyfit(x, y, 1)[0])


def dense_steps(n: int, steps: int, cap: int) -> int:
    """Steps of the dense version at N: all of ``steps`` up to N = 16, then fewer, at least 4."""
    return max(4, min(steps, cap, (cap * 64) // n))


def study_throughput(config: Path, runs: int | None, repeats: int) -> dict:
    """Wall time of ``gazefg study`` with 1 and 2 worker processes, interleaved ``repeats`` times."""
    gazefg = Path(sys.executable).with_name("gazefg")
    walls: dict[int, list[float]] = {1: [], 2: []}
    loads = []
    for _ in range(repeats):
        for jobs in (1, 2):
            with tempfile.TemporaryDirectory() as out:
                command = [str(gazefg), "study", str(config), "--out", out, "--jobs", str(jobs), "--no-progress"]
                if runs is not None:
                    command += ["--runs", str(runs)]
                loads.append(os.getloadavg()[0])
                t0 = time.perf_counter()
                subprocess.run(command, check=True, stdout=subprocess.DEVNULL, env={**os.environ})
                walls[jobs].append(time.perf_counter() - t0)
            print(f"  study --jobs {jobs}: {walls[jobs][-1]:.1f} s (load {loads[-1]:.1f})", flush=True)
    one, two = statistics.median(walls[1]), statistics.median(walls[2])
    return {"config": str(config.relative_to(ROOT)), "runs": runs, "wall_s": {"1": walls[1], "2": walls[2]},
            "median_1_s": one, "median_2_s": two, "speedup": one / two, "load_average": loads}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", help="write the figures to this file")
    parser.add_argument("--sizes", type=int, nargs="+", default=[4, 16, 64, 256], help="numbers of landmarks N")
    parser.add_argument("--big", action="store_true", help="also N = 1024 (several minutes more)")
    parser.add_argument("--steps", type=int, default=100, help="steps per structured run")
    parser.add_argument("--dense-steps", type=int, default=30,
                        help="steps of the dense version up to N = 64 (fewer beyond, at least 4)")
    parser.add_argument("--no-dense", action="store_true", help="skip the dense versions")
    parser.add_argument("--study", action="store_true", help="also time studies/paper-precise.toml with 1 and 2 processes")
    parser.add_argument("--study-runs", type=int, help="runs per scenario and policy for --study (default: the config's)")
    parser.add_argument("--study-repeats", type=int, default=3, help="interleaved repetitions of --study")
    parser.add_argument("--study-only", action="store_true", help="time only the study (implies --study)")
    args = parser.parse_args()
    args.study = args.study or args.study_only
    sizes = sorted(set(args.sizes + ([1024] if args.big else [])))

    rig = Rig.paper()
    results: dict = {"sizes": sizes, "steps": args.steps, "cpu_count": os.cpu_count(),
                     "load_average_start": os.getloadavg()[0], "runs": {}}
    targets = []
    if not args.study_only:
        head = (f"{'N':>5} {'estimator':<18} {'version':<10} {'obs/st':>6} {'step':>8} {'p95':>8} {'entropy':>9} "
                f"{'K=10':>8} {'K=100':>8}")
        print(head + "\n" + "-" * len(head))
        for n in sizes:
            for name, label, params in VARIANTS:
                for dense in ([False] if args.no_dense else [False, True]):
                    steps = dense_steps(n, args.steps, args.dense_steps) if dense else args.steps
                    row = summarise(run(name, params, n, steps, rig, dense))
                    version = "dense" if dense else "structured"
                    results["runs"][f"{label} {version} N={n}"] = {"estimator": name, "label": label,
                                                                 "version": version,
                                                                 "n_landmarks": n, **row}
                    print(f"{n:>5} {label:<18} {version:<10} {row['observations_per_step']:>6.2f} "
                          f"{row['step_p50_ms']:>8.3f} "
                          f"{row['step_p95_ms']:>8.2f} {row['entropy_p50_ms']:>9.3f} {row['decide10_p50_ms']:>8.3f} "
                          f"{row['decide100_p50_ms']:>8.3f}", flush=True)
        print("(CPU milliseconds, medians over the steps; step = update + predict + landmarks(); decision = "
              "ActivePolicy.choose, six modes, current + next landmark)")

        def get(label: str, version: str, n: int, metric: str) -> float | None:
            row = results["runs"].get(f"{label} {version} N={n}")
            return None if row is None else row[f"{metric}_p50_ms"]

        print(f"\nfitted exponents b (cost ~ N^b, N ≥ 16; dense in brackets) and dense / structured at "
              f"N = {sizes[-1]}:")
        exponents: dict = {}

        def shown(b: float | None) -> str:
            return "  –  " if b is None else f"{b:5.2f}"

        for _, label, _ in VARIANTS:
            for version in ("structured", "dense"):
                for metric in METRICS:
                    values = [get(label, version, n, metric) for n in sizes]
                    if None not in values:
                        exponents[f"{label} {version} {metric}"] = exponent(sizes, values)
            cells = []
            for metric in METRICS:
                fast, slow = get(label, "structured", sizes[-1], metric), get(label, "dense", sizes[-1], metric)
                ratio = f"{slow / fast:6.1f}×" if fast and slow else "   –   "
                cells.append(f"{metric} {shown(exponents.get(f'{label} structured {metric}'))} "
                             f"({shown(exponents.get(f'{label} dense {metric}'))}) {ratio}")
            print(f"  {label:<18} " + " | ".join(cells))
        results["exponents"] = exponents

        if 256 in sizes:
            for label, limit in (("ekf-slam", 5.0), (f"smoother (lag {LAG})", 10.0)):
                targets.append((f"{label} step at N = 256 ≤ {limit:g} ms", get(label, "structured", 256, "step"),
                                limit))
            ekf = get("ekf", "structured", 256, "step")
            for _, label, _ in VARIANTS[1:]:
                targets.append((f"{label} step / ekf step at N = 256 ≤ 10",
                                get(label, "structured", 256, "step") / ekf, 10.0))
            if 4 in sizes:
                for _, label, _ in VARIANTS:
                    for k in SAMPLES:
                        ratio = get(label, "structured", 256, f"decide{k}") / get(label, "structured", 4, f"decide{k}")
                        targets.append((f"{label} decision K = {k}: N = 256 / N = 4 ≤ 2", ratio, 2.0))
        if 1024 in sizes:
            for _, label, _ in VARIANTS[1:]:
                targets.append((f"{label} step at N = 1024 ≤ 50 ms", get(label, "structured", 1024, "step"), 50.0))

    if args.study:
        print("\nstudy throughput (wall clock, gazefg study studies/paper-precise.toml):")
        results["study"] = study_throughput(ROOT / "studies" / "paper-precise.toml", args.study_runs,
                                            args.study_repeats)
        s = results["study"]
        print(f"  1 process {s['median_1_s']:.1f} s, 2 processes {s['median_2_s']:.1f} s (medians of "
              f"{args.study_repeats}): {s['speedup']:.2f}×")
        targets.append(("study: 2 processes ≥ 1.7× one (throughput)", s["speedup"], -1.7))

    print()
    for title, value, limit in targets:
        met = value >= -limit if limit < 0 else value <= limit
        print(f"target: {title:<52} {value:9.3f}  {'met' if met else 'MISSED'}")
    results["targets"] = [{"target": t, "value": v, "limit": abs(lim), "met": (v >= -lim if lim < 0 else v <= lim)}
                          for t, v, lim in targets]
    results["load_average_end"] = os.getloadavg()[0]
    write_json(args.json, results)


if __name__ == "__main__":
    main()
