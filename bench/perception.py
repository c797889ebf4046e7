"""Calibration: the perception pipeline's bearing and stereo range error against pybullet's ground truth.

One QR (or ArUco) plate stands at the origin facing −x. The robot is put (teleported, at rest) at
seeded random poses in front of it — range bins from 1 to 4 m, up to ±40° off the plate's normal,
cameras panned together by up to ±40°, the marker anywhere within ±15° of the optical axes — and the
world renders its three cameras and runs the perception pipeline. Against the true geometry it
measures, per range bin: how often each camera decoded the marker, each camera's bearing error, and
each stereo pair's range error (along the line of sight from the pair's midpoint) for the 0.15 m and
0.30 m baselines, and the normalised error (NEES) under the covariance the pipeline declares — of
each stereo point, and of each sighting's points fused as the EKF fuses them (independent pieces
of information); both are 2 when the declared noise is right.

The bearing noise the world declares by default (``DEFAULT_BEARING_SIGMA_DEG``) comes from this
script: the printed recommendation is the bearing error's 95th percentile / 1.96 over the ranges
decoded reliably, so a Gaussian of that σ covers the tail.

    python bench/perception.py [--resolution 640x480] [--marker qr] [--poses 20] [--blur 0] [--noise 0]
                               [--json FILE]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from gazefg.models import bearing, to_robot_frame, wrap_angle
from gazefg.scenario import scenario_from_dict
from gazefg.sim.bullet import DEFAULT_BEARING_SIGMA_DEG, BulletWorld, robot_rig

from _common import write_json

RANGES_M = (1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0)
MAX_OFF_NORMAL_DEG = 40.0
MAX_PAN_DEG = 40.0
MAX_OFF_AXIS_DEG = 15.0


def measure(world: BulletWorld, range_m: float, rng: np.random.Generator) -> dict:
    """One random pose at ``range_m`` from the plate: what each camera and pair measured vs truth."""
    off_normal = np.radians(rng.uniform(-MAX_OFF_NORMAL_DEG, MAX_OFF_NORMAL_DEG))
    pan = np.radians(rng.uniform(-MAX_PAN_DEG, MAX_PAN_DEG))
    off_axis = np.radians(rng.uniform(-MAX_OFF_AXIS_DEG, MAX_OFF_AXIS_DEG))
    # The plate faces −x, so the robot stands at angle π + off_normal from it and looks back at it.
    position = range_m * np.array([np.cos(np.pi + off_normal), np.sin(np.pi + off_normal)])
    heading = float(wrap_angle(off_normal - pan - off_axis))
    pans = np.full(3, pan)
    world.teleport(np.array([*position, heading]), pans)
    world.observe(pans)
    result = world.last_frame.result
    truth = to_robot_frame(np.zeros(2), np.array([*position, heading]))  # the landmark in the robot frame
    offsets = world.camera_offsets
    true_bearings = bearing(truth, offsets)
    seen = result.seen[0]
    bearing_err = np.degrees(wrap_angle(result.bearings[0] - true_bearings))[seen]
    stereo, information, weighted = [], np.zeros((2, 2)), np.zeros(2)
    for obs in result.observations:
        if obs.kind != "stereo":
            continue
        mid = offsets[list(obs.cameras)].mean(axis=0)
        sight = (truth - mid) / np.linalg.norm(truth - mid)
        err = obs.value - truth
        stereo.append({
            "baseline_m": float(np.linalg.norm(np.subtract(*offsets[list(obs.cameras)]))),
            "range_err_m": float(err @ sight),
            "nees": float(err @ np.linalg.solve(obs.noise, err)),
        })
        information += np.linalg.inv(obs.noise)
        weighted += np.linalg.solve(obs.noise, obs.value)
    fused = None
    if stereo:  # the sighting's pairs combined: what an EKF update with all of them gives on a flat prior
        err = np.linalg.solve(information, weighted) - truth
        fused = float(err @ information @ err)
    return {"seen": seen.tolist(), "bearing_err_deg": bearing_err.tolist(), "stereo": stereo, "fused_nees": fused}


def rms(x) -> float:
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(x**2))) if len(x) else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--resolution", default="640x480", help="W×H, e.g. 640x480")
    parser.add_argument("--marker", default="qr", help="qr or aruco")
    parser.add_argument("--marker-size", type=float, default=None, help="code side, m (default: the world's)")
    parser.add_argument("--poses", type=int, default=20, help="poses per range bin")
    parser.add_argument("--blur", type=float, default=0.0, help="image blur σ, px")
    parser.add_argument("--noise", type=float, default=0.0, help="pixel noise σ, grey levels")
    parser.add_argument("--seed", type=int, default=4)
    parser.add_argument("--json", help="write the figures to this file")
    args = parser.parse_args()
    width, height = (int(v) for v in args.resolution.lower().split("x"))

    scenario = scenario_from_dict({
        "name": "calibration", "start": {"x": -3.0, "y": 0.0},
        "landmark": [{"true": [0.0, 0.0], "prior_mean": [0.0, 0.0], "prior_var": 1.0}],
    })
    extra = {} if args.marker_size is None else {"marker_size_m": args.marker_size}
    world = BulletWorld(scenario, robot_rig(), resolution=[width, height], marker=args.marker, distractors=0,
                        blur_sigma_px=args.blur, noise_sigma=args.noise, **extra)
    world.reset(args.seed)
    rng = np.random.default_rng(args.seed)
    tic = time.perf_counter()
    bins = {r: [measure(world, r, rng) for _ in range(args.poses)] for r in RANGES_M}
    elapsed = time.perf_counter() - tic
    world.close()

    print(f"perception calibration: {args.marker.upper()} {world.marker_size_m:.2f} m, {width}×{height}, "
          f"blur {args.blur:g} px, noise {args.noise:g}; {args.poses} poses per range, up to "
          f"{MAX_OFF_NORMAL_DEG:.0f}° off the plate normal ({elapsed:.0f} s)")
    print(f"{'range':>6} {'decoded':>8} {'bearing err [deg]':>19} {'range err 0.15 m [mm]':>23} "
          f"{'range err 0.30 m [mm]':>23} {'NEES per pair':>14} {'fused':>6}")
    print(f"{'[m]':>6} {'[%]':>8} {'rms':>9} {'max':>9} {'rms':>11} {'max':>11} {'rms':>11} {'max':>11} {'mean':>14} "
          f"{'mean':>6}")
    rows = []
    for r, samples in bins.items():
        decoded = np.mean([s for m in samples for s in m["seen"]])
        berr = [e for m in samples for e in m["bearing_err_deg"]]
        pairs = [p for m in samples for p in m["stereo"]]
        near = [1e3 * p["range_err_m"] for p in pairs if p["baseline_m"] < 0.2]
        far = [1e3 * p["range_err_m"] for p in pairs if p["baseline_m"] >= 0.2]
        nees = float(np.mean([p["nees"] for p in pairs])) if pairs else float("nan")
        fused = [m["fused_nees"] for m in samples if m["fused_nees"] is not None]
        fused_nees = float(np.mean(fused)) if fused else float("nan")
        row = {"range_m": r, "decoded": float(decoded), "bearing_rms_deg": rms(berr),
               "bearing_max_deg": float(np.max(np.abs(berr))) if berr else float("nan"),
               "range_rms_mm_015": rms(near), "range_max_mm_015": float(np.max(np.abs(near))) if near else float("nan"),
               "range_rms_mm_030": rms(far), "range_max_mm_030": float(np.max(np.abs(far))) if far else float("nan"),
               "stereo_nees_mean": nees, "fused_nees_mean": fused_nees, "bearing_errors_deg": berr}
        rows.append(row)
        print(f"{r:>6.1f} {100 * decoded:>8.0f} {row['bearing_rms_deg']:>9.4f} {row['bearing_max_deg']:>9.4f} "
              f"{row['range_rms_mm_015']:>11.1f} {row['range_max_mm_015']:>11.1f} {row['range_rms_mm_030']:>11.1f} "
              f"{row['range_max_mm_030']:>11.1f} {nees:>14.2f} {fused_nees:>6.2f}")
    reliable = [row for row in rows if row["decoded"] >= 0.8]
    errors = np.abs([e for row in reliable for e in row["bearing_errors_deg"]])
    if len(errors):
        p95 = float(np.percentile(errors, 95))
        recommended = p95 / 1.96
        ranges = ", ".join(f"{row['range_m']:g}" for row in reliable)
        print(f"bearing error over the ranges decoded ≥ 80 % ({ranges} m): rms {rms(errors):.4f}°, 95th percentile "
              f"{p95:.4f}° → σβ ≈ {recommended:.4f}° (the world declares {DEFAULT_BEARING_SIGMA_DEG}° by default; "
              f"NEES is 2 when they agree)")
    else:
        recommended = float("nan")
        print("no range bin was decoded in ≥ 80 % of the images: no σβ recommendation")
    write_json(args.json, {
            "marker": args.marker, "marker_size_m": world.marker_size_m, "resolution": [width, height],
            "blur_sigma_px": args.blur, "noise_sigma": args.noise, "poses_per_range": args.poses,
            "bins": [{k: v for k, v in row.items() if k != "bearing_errors_deg"} for row in rows],
            "bearing_rms_deg": rms(errors), "recommended_sigma_deg": recommended,
            "declared_sigma_deg": DEFAULT_BEARING_SIGMA_DEG,
        })


if __name__ == "__main__":
    main()
