"""Benchmark: search-aware gaze — the particle beliefs' step, the full-MI decision, the lookahead decision.

In one run and under the same load, medians of this thread's CPU time with one BLAS thread:

- **a myopic decision on ``particles``** (M = 512 particles per landmark, K = 32 detected outcomes per
  landmark and mode, six modes × the current and the next landmark): ``ActivePolicy.choose`` — copy,
  predict, the full mutual information of :mod:`gazefg.reward.particles` — against a straightforward
  decision that scores the same belief one drawn outcome at a time
  (:func:`gazefg.testing.reference_particle_gains`, the loop the vectorised MI is tested against);
  the same for ``particles-joint`` (its 512-point marginal);
- **a ``lookahead`` decision** at the horizon the search study ships (see ``studies/search.toml``), on
  both particle beliefs, against the myopic decision of the same belief;
- **one estimator step** (update with the step's look, then predict; N = 4 landmarks) of
  ``particles`` and ``particles-joint`` (at its defaults, and at ``studies/search.toml``'s settings),
  against the EKF's: with what the world sees after 24 steps
  in mode a (three stereo pairs of one landmark, the non-detection of the others), and a *recovery
  step* with the view from the course's start, which no particle explains (half a set redrawn);
- **start-up**: the CPU seconds of importing the MI's compiled kernel (numba) in a fresh interpreter,
  with an empty numba cache (compiled) and again (loaded from that cache), against importing the
  estimators alone.

The beliefs are the prior-off scenario's prior after 20 (24 for the step) steps of driving with a few
observations.
Targets: myopic decision ≤ 3 ms and ≥ 30× the loop; lookahead ≤ 100 ms; particles step ≤ 1 ms.

    python bench/search.py [--json FILE] [--quick]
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
import tomllib  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from gazefg import Control  # noqa: E402
from gazefg.config import load_config  # noqa: E402
from gazefg.estimators import make_estimator  # noqa: E402
from gazefg.navigation import Navigator  # noqa: E402
from gazefg.policy import make_policy  # noqa: E402
from gazefg.reward import RewardWeights, total_reward  # noqa: E402
from gazefg.rig import Look  # noqa: E402
from gazefg.testing import reference_particle_gains  # noqa: E402

from _common import write_json  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CONTROL = Control(0.1, 0.05)


def median_ms(fn, repeats: int) -> float:
    """Median CPU time of one call, ms."""
    times = []
    for _ in range(repeats):
        t0 = time.thread_time()
        fn()
        times.append(time.thread_time() - t0)
    return 1e3 * statistics.median(times)


def driven_belief(config, name: str, params: dict, seed: int = 3, steps: int = 20):
    """``name``'s belief of prior-off after ``steps`` steps (the world's observations in mode a, b, …
    in turn), its rig, and what the world then sees in mode a."""
    scenario = config.scenario("prior-off")
    rig = config.build_rig()
    world = config.make_world(scenario, rig)
    means, covs = scenario.robot_frame_prior()
    belief = make_estimator(name, means, covs, control_cov=config.motion.control_cov,
                            rng=np.random.default_rng(seed), **params)
    world.reset(seed)
    for t in range(steps):
        gaze = rig.gazes[t % len(rig.mode_names)]
        belief.update(world.observe(gaze), Look(rig, gaze))
        belief.predict(world.apply(CONTROL, gaze), 1.0)
    observations = world.observe(rig.gaze("a"))
    world.close()
    return belief, rig, observations


def start_up_seconds() -> dict[str, float]:
    """CPU seconds (this process and its children) of importing the MI's compiled kernel in a fresh
    interpreter: once with an empty numba cache (the compilation a fresh checkout pays once), then
    again (loading it from that cache, what every later process pays), and the bare import of the
    package for comparison."""
    code = ("import time; t = time.process_time(); import {m}; print(time.process_time() - t)")
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for key, module in (("package_import_s", "gazefg.estimators"), ("kernel_compile_s", "gazefg.reward._particle_kl"),
                            ("kernel_cached_s", "gazefg.reward._particle_kl")):
            run = subprocess.run([sys.executable, "-c", code.format(m=module)], env=env, check=True,
                                 capture_output=True, text=True)
            out[key] = float(run.stdout.strip())
    return out


def straightforward_choose(belief, rig, samples: int, rng, weights: RewardWeights):
    """The same myopic decision written plainly: predict a copy, score each drawn outcome alone."""
    predicted = belief.copy()
    predicted.predict(CONTROL, 1.0)
    points, w = predicted.weighted_points([0, 1])
    gains = reference_particle_gains(points, np.log(w), rig, samples, rng)
    scores = total_reward(gains[0], gains[1], np.zeros(len(rig.mode_names)), weights)
    return rig.mode_names[int(np.argmax(scores))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", help="write the figures to this file")
    parser.add_argument("--quick", action="store_true", help="fewer repetitions (a smoke run)")
    args = parser.parse_args()
    reps = 3 if args.quick else 1

    config = load_config(ROOT / "studies" / "paper.toml")
    search = tomllib.loads((ROOT / "studies" / "search.toml").read_text())
    lookahead_params = search["policies"]["lookahead"]
    results: dict = {"cpu_count": os.cpu_count(), "load_average": os.getloadavg()[0], "decision": {}, "lookahead": {},
                     "step": {}, "lookahead_params": lookahead_params}
    weights = RewardWeights()
    estimators = {"particles": {"particles": 512}, "particles-joint": {}}

    print(f"myopic decision, K = 32, CPU time: {'estimator':>16} {'vectorised [ms]':>16} {'per-draw loop [ms]':>19} {'ratio':>7}")
    for name, params in estimators.items():
        belief, rig, _ = driven_belief(config, name, params)
        policy = make_policy("active", rig, samples=32)
        policy.reset(np.random.default_rng(0))
        rng = np.random.default_rng(1)
        fast, slow = [], []
        for _ in range(3):  # interleaved, so both see the same load
            fast.append(median_ms(lambda: policy.choose(belief, CONTROL, 0), 30 // reps))
            slow.append(median_ms(lambda: straightforward_choose(belief, rig, 32, rng, weights), max(1, 3 // reps)))
        f, s = statistics.median(fast), statistics.median(slow)
        results["decision"][name] = {"vectorised_ms": f, "loop_ms": s, "ratio": s / f}
        print(f"{'':36}{name:>16} {f:>16.2f} {s:>19.1f} {s / f:>6.0f}×")

    print(f"lookahead decision ({lookahead_params}), CPU time: {'estimator':>16} {'lookahead [ms]':>15} {'myopic [ms]':>12}")
    for name, params in estimators.items():
        belief, rig, _ = driven_belief(config, name, params)
        navigator = Navigator(4, **search["navigation"])
        planner = make_policy("lookahead", rig, **lookahead_params)
        myopic = make_policy("active", rig, **{k: v for k, v in lookahead_params.items()
                                               if k in ("samples", "gamma", "xi", "zeta")})
        planner.reset(np.random.default_rng(0))
        myopic.reset(np.random.default_rng(0))
        plan = median_ms(lambda: planner.choose(belief, CONTROL, 0, navigator), 15 // reps)
        one = median_ms(lambda: myopic.choose(belief, CONTROL, 0, navigator), 30 // reps)
        results["lookahead"][name] = {"lookahead_ms": plan, "myopic_ms": one}
        print(f"{'':60}{name:>16} {plan:>15.1f} {one:>12.2f}")

    print(f"one step (update with the look + predict, N = 4), CPU time: {'estimator':>16} {'step [ms]':>10} "
          f"{'recovery step [ms]':>19}")
    # the joint belief at its defaults (32 poses × 128 points) and at studies/search.toml's settings
    shipped = {"particles-joint@search.toml": search["estimators"]["particles-joint"]}
    for label, params in {"ekf": {}, **estimators, **shipped}.items():
        name = label.split("@")[0]
        # after 24 steps mode a sees the fourth landmark in all three cameras (three stereo pairs), the
        # others not; the world's view at its start, 24 steps away from the belief, no particle explains
        belief, rig, observations = driven_belief(config, name, params, steps=24)
        look = Look(rig, rig.gaze("a"))
        start = config.make_world(config.scenario("prior-off"), rig)
        start.reset(5)
        far = start.observe(rig.gaze("a"))
        start.close()

        def step(obs):
            b = belief.copy()
            b.update(obs, look)
            b.predict(CONTROL, 1.0)
            b.landmarks()

        copy_only = median_ms(lambda: belief.copy(), 200 // reps)
        t = median_ms(lambda: step(observations), 100 // reps) - copy_only
        t_far = median_ms(lambda: step(far), 100 // reps) - copy_only
        results["step"][label] = {"step_ms": t, "recovery_step_ms": t_far, "params": params,
                                  "observed": [[o.landmark, o.kind] for o in observations]}
        print(f"{'':47}{label:>28} {t:>10.3f} {t_far:>19.3f}")

    results["start_up"] = start_up_seconds()
    print("start-up, CPU seconds: import gazefg.estimators {package_import_s:.2f}, the MI kernel compiled "
          "{kernel_compile_s:.2f}, loaded from its cache {kernel_cached_s:.2f}".format(**results["start_up"]))
    write_json(args.json, results)


if __name__ == "__main__":
    main()
