"""Benchmark: one decision of the active policy (six modes, current and next landmark, EKF belief).

For K = 10, 100, 1000 Monte-Carlo draws it times ``ActivePolicy.choose`` — copy and predict the
belief, score all modes for both landmarks, add up the reward — and, in the same run and under the
same load, a straightforward decision that loops over every draw with a fresh filterpy EKF per
hypothetical update (``gazefg.testing.reference_kl_samples``, the loop the vectorised reward is
tested against). It also times a whole replication study (``gazefg study studies/paper.toml``).
Per-call figures are medians of this thread's CPU time with one BLAS thread (wall clock on a
shared machine mostly measures the other users); the ratios are measured in the same run. The study
is timed by wall clock, as a user waits for it.

    python bench/decision.py [--json FILE] [--no-study]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: CPU time = this thread's work

import argparse  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from gazefg import Control  # noqa: E402
from gazefg.config import load_config  # noqa: E402
from gazefg.policy import Decision, make_policy  # noqa: E402
from gazefg.reward import RewardWeights, total_reward  # noqa: E402
from gazefg.study import run_study  # noqa: E402
from gazefg.testing import reference_kl_samples  # noqa: E402

from _common import write_json  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CONTROL = Control(0.1, 0.05)
REPEATS = {10: (2000, 30), 100: (400, 6), 1000: (60, 2)}  # (vectorised, straightforward) repetitions


def straightforward_choose(belief, rig, samples, rng, weights, dt=1.0, current=0) -> Decision:
    """The same decision written plainly: predict a copy, one filterpy update per draw and mode."""
    predicted = belief.copy()
    predicted.predict(CONTROL, dt)
    means, covs = predicted.landmarks()
    gains = [reference_kl_samples(means[[j]], covs[[j]], rig, samples, rng)[0].mean(axis=0) for j in (current, current + 1)]
    scores = total_reward(gains[0], gains[1], np.zeros(len(rig.mode_names), bool), weights)
    best = int(np.argmax(scores))
    return Decision(rig.mode_names[best], scores, gains[0], gains[1])


def median_us(fn, repeats: int) -> float:
    """Median CPU time of one call, µs."""
    times = []
    for _ in range(repeats):
        t0 = time.thread_time()
        fn()
        times.append(time.thread_time() - t0)
    return 1e6 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", help="write the figures to this file")
    parser.add_argument("--no-study", action="store_true", help="skip timing the whole study")
    args = parser.parse_args()

    config = load_config(ROOT / "studies" / "paper.toml")
    rig = config.build_rig()
    belief = config.make_belief(config.scenario("prior-off"), "ekf")
    weights = RewardWeights()
    results: dict = {"decision": {}, "cpu_count": os.cpu_count(), "load_average": os.getloadavg()[0]}
    print(f"one decision, CPU time: {'K':>5} {'vectorised [µs]':>16} {'straightforward [µs]':>21} {'ratio':>7}")
    for k, (fast_n, slow_n) in REPEATS.items():
        policy = make_policy("active", rig, samples=k)
        policy.reset(np.random.default_rng(0))
        rng = np.random.default_rng(1)
        fast, slow = [], []
        for _ in range(3):  # interleave, so both see the same machine load
            fast.append(median_us(lambda: policy.choose(belief, CONTROL, 0), fast_n // 3 + 1))
            slow.append(median_us(lambda: straightforward_choose(belief, rig, k, rng, weights), slow_n // 3 + 1))
        f, s = statistics.median(fast), statistics.median(slow)
        results["decision"][str(k)] = {"vectorised_us": f, "straightforward_us": s, "ratio": s / f}
        print(f"{'':24}{k:>5} {f:>16.1f} {s:>21.1f} {s / f:>6.0f}×")

    if not args.no_study:
        times = []
        for _ in range(3):
            with tempfile.TemporaryDirectory() as out:
                t0 = time.perf_counter()
                run_study(config, out, progress=False)
                times.append(time.perf_counter() - t0)
        results["study_s"] = statistics.median(times)
        results["study_runs"] = len(config.scenarios) * len(config.study.policies) * len(config.study.estimators) * config.study.runs
        print(f"whole study ({results['study_runs']} runs × {config.study.steps} steps, process pool): "
              f"{results['study_s']:.1f} s median of 3")
    write_json(args.json, results)


if __name__ == "__main__":
    main()
