"""A soak of the robot stack on the emulators with random transient loss: a fraction of the servos'
status packets lost, a fraction of the rosbridge messages (both directions) delayed. The run must
end at its step limit with every loss retried or waited for and counted, and no spurious stop (no
odometry gap, no fault). ``bench/soak.py`` runs the long version; ``tests/hw/test_soak.py`` a short one.

Cameras are OpenCV image sequences of small synthetic frames and the detector is off (a dry run on the
priors): the soak is about the links, not perception.
"""

from __future__ import annotations

import tempfile
import textwrap
from pathlib import Path

import cv2
import numpy as np

from .dynamixel import LATENCY_TIMER_MS, DynamixelEmulator
from .rosbridge import FakeRosbridge

__all__ = ["sensed_s", "soak"]

_COURSE = """\
name = "soak"
start = { x = 0.0, y = 0.0, heading_deg = 0.0 }
[[landmark]]
true = [100.0, 0.0]
prior_mean = [100.0, 0.1]
prior_var = 0.05
marker_id = 1
"""


#: The robot's cmd_vel repeat in the soak, s: with one message delayed by the default 0.3 s, commands
#: reach the base at most 0.4 s apart, inside the emulated base's 0.5 s command timeout.
_REPEAT_S = 0.1


def sensed_s(step: dict) -> float:
    """When a logged step of a run on the emulators had sensed, s since the epoch: the latest arrival of
    its frames (``frame_<camera>_stamp_s``; −inf if it got none). A servo answer lost before then
    (:attr:`DynamixelEmulator.lost_at_s`) was asked for again before the step counted ``bus_retries``:
    the step's settling reads come before its grab, and the bus and the cameras are used in turn."""
    stamps = [v for k, v in step.items() if k.startswith("frame_") and k.endswith("_stamp_s") and v == v]
    return max(stamps, default=-np.inf)


def soak(steps: int = 1000, dt: float = 0.2, servo_loss: float = 0.01, delay_prob: float = 0.01,
         delay_s: float = 0.3, seed: int = 0, folder: str | Path | None = None) -> dict:
    """Run ``steps`` steps of period ``dt`` (s) against emulators that lose each servo status packet with
    probability ``servo_loss`` and delay each rosbridge message by ``delay_s`` (s) with probability
    ``delay_prob``; what happened, as a dict: ``status``, ``code``, ``steps``, the injected
    ``servo_lost`` / ``messages_delayed`` (and ``servo_lost_stepping``: the servo answers lost before
    the last step sensed, which its ``bus_retries`` must cover — the shutdown's come after it), the
    counted ``bus_retries`` / ``odom_late`` / ``cmd_dropped``, ``deadline_misses``, ``faults`` (the log's
    fault messages), ``base_timeouts`` (times the emulated base stopped on its own command timeout),
    ``longest_command_gap_s`` (the longest time between two commands reaching the base, s) and
    ``latency_max_ms`` (the slowest step's latency).

    The robot repeats its command every 0.1 s: with one command delayed by 0.3 s the commands still
    reach the base at most 0.4 s apart, within its 0.5 s command timeout."""
    from ..config import load_robot_config
    from ..mcaplog import read_log
    from ..run import run_robot

    with tempfile.TemporaryDirectory() as scratch:
        work = Path(folder or scratch)
        work.mkdir(parents=True, exist_ok=True)
        patterns = []
        for k in range(3):
            for i in range(steps + 2):
                cv2.imwrite(str(work / f"cam{k}_{i:05d}.png"), np.full((48, 64), (40 * k + i) % 256, np.uint8))
            patterns.append(str(work / f"cam{k}_%05d.png"))
        (work / "course.toml").write_text(_COURSE)
        with DynamixelEmulator(ids=(1, 2, 3), speed_rad_s=6.0, status_loss=servo_loss, seed=seed) as bus, \
                FakeRosbridge(tick_hz=50.0, odom_hz=20.0, delay_prob=delay_prob, delay_s=delay_s, seed=seed) as fake:
            cameras = "\n".join(f'[[camera]]\nname = "{name}"\ndevice = "{device}"\nservo_id = {k + 1}\n'
                                for k, (name, device) in enumerate(zip(("left", "middle", "right"), patterns)))
            (work / "robot.toml").write_text(textwrap.dedent(f"""\
                scenario = "course.toml"
                steps = {steps}
                dt = {dt}
                [policy]
                name = "random"
                [navigator]
                speed = 0.1
                [perception]
                detector = "none"
                [cameras]
                backend = "opencv"
                timeout_s = 0.5
                [servos]
                port = "{bus.port}"
                settle_timeout_s = 0.2
                latency_timer_ms = {LATENCY_TIMER_MS}
                [base]
                host = "127.0.0.1"
                port = {fake.port}
                odom_timeout_s = 0.3
                reconnect_timeout_s = 2.0
                command_repeat_s = {_REPEAT_S}
                """) + cameras)
            log_path = work / "soak.mcap"
            try:
                status, code = run_robot(load_robot_config(work / "robot.toml"), log_path, quiet=True)
            except Exception as exc:  # a fault: reported in the result, not raised
                status, code = f"fault: {exc}", 2
            log = read_log(log_path)
            last = log.steps[-1] if log.steps else {}
            arrivals = [c.received_s for c in fake.commands]
            stepping = sum(t <= sensed_s(last) for t in bus.lost_at_s) if last else 0
            return {"status": status, "code": code, "steps": len(log.steps), "servo_lost": bus.lost,
                    "servo_lost_stepping": stepping,
                    "messages_delayed": fake.delayed, "bus_retries": last.get("bus_retries", 0),
                    "odom_late": last.get("odom_late", 0), "cmd_dropped": last.get("cmd_dropped", 0),
                    "deadline_misses": sum(bool(s.get("deadline_miss")) for s in log.steps),
                    "faults": [f"{f['device']}: {f['message']}" for f in log.faults], "base_timeouts": fake.timeouts,
                    "longest_command_gap_s": float(max(np.diff(arrivals), default=0.0)),
                    "latency_max_ms": max((s.get("latency_ms", 0.0) for s in log.steps), default=0.0)}
