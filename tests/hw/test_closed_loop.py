"""The whole stack closed loop against the emulators: pybullet renders the three cameras from the true
state the emulators hold → marker detection → EKF → active gaze decision → servo goals over the pty →
base commands over the websocket → the emulated base moves and the pans turn → the next frames.

A short mission on the paper's "prior off" course — to its first landmark (``mission = [1]``), 320×240
frames, dt = 1 s of wall time at 0.075 m/s (7.5 cm a step): the 1 s deadline leaves room for a busy
machine (docs/reliability.md#the-suite-on-a-busy-machine), and a step over it stops the base for that
step while the run goes on. The run ends when the landmark is reached; the step limit only bounds a run
that never gets there, and the MCAP log says how. The truth everything is judged by is the pose each
step's frames were rendered at (``BulletCameras.poses``): the base drives on while a step senses, later
in the step on a busy machine.
"""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from gazefg.cli import main
from gazefg.hw.config import load_robot_config
from gazefg.hw.emulators.cameras import BulletCameras
from gazefg.hw.mcaplog import read_log
from gazefg.hw.run import run_robot
from gazefg.models import to_robot_frame
from gazefg.rig import PAPER_MODES_DEG, DetectionModel

from .conftest import MOUNTS, TRUE_OFFSETS_DEG, closed_loop_config

pytestmark = pytest.mark.timeout(420)

# A bound: the landmark is reached at step ~25 when every step meets its deadline. A step that misses
# it (a busy machine) stops the base for that step, so the bound leaves room for 7 of 8 steps missing.
STEPS = 200


def _timing(log, deadline_ms: float) -> str:
    """What a run's steps took: deadline misses, latencies, the first faults (for failure messages)."""
    latency = np.array([s["latency_ms"] for s in log.steps] or [np.nan])
    misses = int(sum(s["deadline_miss"] for s in log.steps))
    return (f"{misses} of {len(log.steps)} steps missed the {deadline_ms:.0f} ms deadline (a miss stops the base "
            f"for that step; latency median {np.median(latency):.0f} ms, max {np.max(latency):.0f} ms); "
            f"first faults: {log.faults[:3]}")


def test_a_short_mission_reaches_the_first_landmark_closed_loop(tmp_path, servo_bus, rosbridge, capsys):
    config = load_robot_config(closed_loop_config(tmp_path, servo_bus, rosbridge, dt=1.0, speed=0.075,
                                                  extra="mission = [1]"))
    landmark = config.scenario.landmarks[0]
    cameras = BulletCameras(config.scenario, servo_bus, rosbridge, true_offsets_rad=np.radians(TRUE_OFFSETS_DEG),
                            resolution=[320, 240], distractors=2)
    log_path = tmp_path / "run.mcap"
    status, code = run_robot(config, log_path, steps=STEPS, cameras=cameras, quiet=True)
    log = read_log(log_path)
    timing = _timing(log, 1000)
    assert (status, code) == ("completed: last landmark reached", 0), timing
    n = len(log.steps)
    assert log.finalized and log.status == status
    assert [s["t"] for s in log.steps] == list(range(n))
    # one grab per step, after run_robot's start-up grab that checks the frames' size
    assert len(cameras.poses) == n + 1 and log.counts["/camera/middle/image"] == n
    poses = cameras.poses[1:]  # the true pose each step's frames were rendered at

    # The landmark was reached: the navigator said so, and the true robot (the fake base's pose, which
    # the frames were rendered from) passed within 0.3 m of it.
    reached = n - 1
    assert log.steps[reached]["done"]
    true_xy = np.array(poses)[:, :2]
    assert np.min(np.hypot(*(true_xy[:reached + 2] - landmark).T)) < 0.3, timing

    # It was reached by seeing it: landmark 1 decoded in many steps before, with bearings that match
    # the true geometry (the measured pans carry the calibrated offsets; a 1–2° error would show).
    seen_before = [s for s in log.steps[:reached + 1] if 0 in s["seen"]]
    assert len(seen_before) >= 5
    errors_deg = []
    for s in log.steps:
        pose = poses[s["t"]]
        truth = to_robot_frame(landmark[None], pose)[0]
        for d in s["detections"]:
            assert d["marker_id"] in config.scenario.marker_ids and d["camera"] in ("left", "middle", "right")
            if d["marker_id"] == config.scenario.marker_ids[0]:
                mount = MOUNTS[("left", "middle", "right").index(d["camera"])]
                expected = np.degrees(np.arctan2(truth[1] - mount[1], truth[0] - mount[0]))
                errors_deg.append(d["bearing_deg"] - expected)
                assert d["range_from_size_m"] == pytest.approx(np.hypot(*(truth - mount)), rel=0.25)
    assert len(errors_deg) >= 10 and np.max(np.abs(errors_deg)) < 0.3, errors_deg

    # The estimate the robot drove by was corrected by those observations: at the switch the belief
    # of landmark 1 (robot frame) is closer to the truth than the prior's 0.2 m error.
    at_switch = log.steps[reached]
    truth = to_robot_frame(landmark[None], poses[reached])[0]
    assert np.hypot(*(np.array(at_switch["means"][0]) - truth)) < 0.05

    # Every step's mode was a rig mode and the pans really went there (over the pty); the base was
    # driven (the websocket) and got zero velocity at the end.
    def pans_deg(step: dict) -> list[float]:
        return [step[f"pan_{name}_deg"] for name in ("left", "middle", "right")]

    for s in log.steps:
        assert s["observed_mode"] in PAPER_MODES_DEG and s["mode"] in PAPER_MODES_DEG
        if s["pans_settled"]:
            np.testing.assert_allclose(pans_deg(s), PAPER_MODES_DEG[s["observed_mode"]], atol=1.5)
    # the angles the bearings used are the pans' at the grab (read at rest), to the servo's resolution
    np.testing.assert_allclose(np.degrees(cameras.gazes_rad[-1]), pans_deg(log.steps[-1]), atol=0.1)
    moving = [c for c in rosbridge.commands if c.v > 0]
    assert len(moving) >= n // 2 and max(c.v for c in moving) == pytest.approx(0.075), timing
    assert rosbridge.commands[-1].v == 0.0 and rosbridge.commands[-1].omega == 0.0

    assert main(["log", "summary", str(log_path)]) == 0
    summary = capsys.readouterr().out
    assert f"{n} steps, ended: completed: last landmark reached" in summary
    assert "landmarks observed (steps; first at t): 1: " in summary and "detections: 0;" not in summary


def test_the_search_aware_parts_run_the_robot_closed_loop(tmp_path, servo_bus, rosbridge):
    """robot.toml selects the joint particle belief, the lookahead planner and the search-aware
    navigator by name: the same closed loop reaches landmark 1 with them, the belief seeded from the
    config's seed, and the robot's rig carries the detection model of [noise]. (dt = 1 s at 0.075 m/s:
    the same 7.5 cm a step, with a deadline a loaded machine meets with the planner's rollouts.)"""
    extra = textwrap.dedent("""\
        mission = [1]
        seed = 3
        [noise]
        p_detect = 0.8
        p_detect_near_m = 0.5
        [estimator]
        name = "particles-joint"
        poses = 16
        particles = 64
        [policy]
        name = "lookahead"
        samples = 8
        horizon = 2
        outcomes = 1
        branch = 2
        """)
    # Reached when half the belief is within 0.3 m (and landmark 1 was seen in the last 10 steps). Once no
    # camera can decode the code (nearer than ~0.45 m) the belief only spreads; at 0.2 m, whether half of
    # it got that near before it had spread was a race the trajectory decided — lost, the robot circled
    # the landmark unseen until the step bound.
    navigator = 'target = "peak"\nreach = "mass"\nsteer = "pursuit"\nswitch_radius = 0.3'
    config = load_robot_config(closed_loop_config(tmp_path, servo_bus, rosbridge, dt=1.0, speed=0.075, extra=extra,
                                                  navigator=navigator))
    assert config.rig().detection == DetectionModel(0.8, near_m=0.5) and config.estimator.name == "particles-joint"
    cameras = BulletCameras(config.scenario, servo_bus, rosbridge, true_offsets_rad=np.radians(TRUE_OFFSETS_DEG),
                            resolution=[320, 240], distractors=2)
    log_path = tmp_path / "run.mcap"
    status, code = run_robot(config, log_path, steps=STEPS, cameras=cameras, quiet=True)
    log = read_log(log_path)
    last_seen = max((s["t"] for s in log.steps if 0 in s["seen"]), default=None)
    assert (status, code) == ("completed: last landmark reached", 0), (
        f"{_timing(log, 1000)}; landmark 1 last seen at t = {last_seen}, its belief's mean at the end "
        f"{np.round(log.steps[-1]['means'][0], 2).tolist() if log.steps else None} m (robot frame)")
    reached = len(log.steps) - 1
    landmark = config.scenario.landmarks[0]
    true_xy = np.array(cameras.poses)[:, :2]
    # The switch comes on the belief (half of it within 0.3 m; no detection is needed in the last steps: the
    # detector reads the code down to ~0.45 m, the model says 0.5 m): the true robot passes within
    # 0.55 m — the switch radius, the dead reckoning since the last detection and that mismatch.
    nearest = float(np.min(np.hypot(*(true_xy[:reached + 2] - landmark).T)))
    assert nearest < 0.55, f"the true robot came no nearer than {nearest:.3f} m to landmark 1"
    seen = [s for s in log.steps if 0 in s["seen"]]
    assert len(seen) >= 5, f"landmark 1 was seen in only {len(seen)} of {len(log.steps)} steps"
    # While the landmark is seen from beyond 0.75 m the belief is on it. Measured in stereo (two or more
    # cameras decoded it: range and bearing), once the prior's 0.2 m error is corrected (within 0.05 m, by
    # t ~ 6–11: when depends on the looks the planner chose) it stays within 0.1 m of the truth. A precise
    # bearing must not leave one particle carrying the range (the kernel update of the particle beliefs):
    # such a belief is never corrected. A step where one camera alone decoded it (a bearing, 0.1°) pins the
    # bearing (within 1°) but not the range: the bearing weighs the 16 pose particles, and the few that
    # agree with it carry their own range of the landmark — 0.13 m off for one step, then corrected by the
    # next stereo look, was seen. Nearer, the detection model no longer matches the detector: the side
    # cameras stop decoding the 0.30 m code below ~0.7 m (right) and ~0.6 m (left), the middle one only below
    # 0.45 m, but the model's one near limit (0.5 m) expects every camera to see it — their misses then push
    # the belief away (0.17–0.35 m measured at 0.46–0.61 m). Whether a run meets that depends on the modes
    # chosen near the landmark, that is on the trajectory, which a busy machine changes (the base runs on
    # wall-clock time).
    judged, bearings = [], []  # (t, true range, error m) of each stereo step; (t, bearing error °) of the others
    for s in seen:
        truth = to_robot_frame(landmark[None], cameras.poses[s["t"] + 1])[0]
        if s["t"] < 10 or np.hypot(*truth) < 0.75:
            continue
        mean = np.array(s["means"][0])
        if len({d["camera"] for d in s["detections"] if d["landmark"] == 0}) >= 2:
            judged.append((s["t"], round(float(np.hypot(*truth)), 2), round(float(np.hypot(*(mean - truth))), 3)))
        else:
            off = np.degrees(np.arctan2(mean[1], mean[0]) - np.arctan2(truth[1], truth[0]))
            bearings.append((s["t"], round(float((off + 180.0) % 360.0 - 180.0), 2)))
    # (t = 10 … ~17 is beyond 0.75 m at 7.5 cm a step; the planner looks elsewhere in some of them)
    assert len(judged) >= 3, (f"landmark 1 seen in stereo from beyond 0.75 m at t >= 10 in only {len(judged)} "
                              f"steps: {judged}")
    corrected = next((k for k, j in enumerate(judged) if j[2] < 0.05), None)
    assert corrected is not None, f"the belief of landmark 1 never came within 0.05 m (t, range m, error m): {judged}"
    wrong = [j for j in judged[corrected:] if j[2] >= 0.1]
    assert not wrong, (f"the belief of landmark 1 was 0.1 m or more off after it was corrected (t, range m, error m): "
                       f"{wrong} of {judged}")
    assert all(abs(b) < 1.0 for _, b in bearings), f"a bearing alone left the belief 1° or more off (t, °): {bearings}"
