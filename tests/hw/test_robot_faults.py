"""`gazefg robot` against the emulators: each fault the robot must survive, and what the log says afterwards.

The CLI runs in-process (the emulators are threads of the test), with dt = 0.25 s to keep it short.
"""

from __future__ import annotations

import re
import threading
import time

import numpy as np
import pytest

from gazefg.cli import main
from gazefg.hw.devices import UNDELIVERED
from gazefg.hw.mcaplog import read_log

from .conftest import image_sequences, write_config

pytestmark = pytest.mark.timeout(90)


def _run(config, tmp_path, *extra) -> tuple[int, object]:
    log = tmp_path / "run.mcap"
    code = main(["robot", str(config), "--log", str(log), "--quiet", *extra])
    return code, read_log(log)


class _OnceRunning(threading.Thread):
    """Runs ``action`` once the robot has sent ``commands`` base commands (it is stepping), so a fault
    lands mid-run however slowly the devices opened."""

    def __init__(self, fake, action, commands: int = 2):
        super().__init__(daemon=True)
        self.fake, self.action, self.commands = fake, action, commands
        self.stopped = threading.Event()
        self.start()

    def run(self):
        while not self.stopped.is_set():
            if len(self.fake.commands) >= self.commands:
                self.action()
                return
            time.sleep(0.01)

    def cancel(self):
        self.stopped.set()


def _base_stopped(fake) -> bool:
    """The last command the base got is zero velocity."""
    last = fake.commands[-1]
    return last.v == 0.0 and last.omega == 0.0


def test_a_clean_run_drives_steps_and_logs_them(tmp_path, servo_bus, rosbridge, capsys):
    # dt = deadline = 0.5 s: room for a busy machine (docs/reliability.md#the-suite-on-a-busy-machine)
    config = write_config(tmp_path, servo_bus, rosbridge, dt=0.5)
    code, log = _run(config, tmp_path, "--steps", "4")
    assert code == 0
    assert log.finalized and log.status == "step limit (4) reached"
    assert [s["t"] for s in log.steps] == [0, 1, 2, 3]
    # latency is recorded, and a miss is exactly a latency over the deadline (how often that happens
    # depends on the machine's load: the deadline tests below make their misses on purpose)
    assert all(s["deadline_miss"] == (s["latency_ms"] > 500) for s in log.steps)
    latency = [round(s["latency_ms"]) for s in log.steps]
    misses = sum(s["deadline_miss"] for s in log.steps)
    assert misses < 4, f"all 4 steps missed the 500 ms deadline ({latency} ms): the base was never driven"
    assert log.counts["/camera/left/image"] == 4
    # the base moved forward (a step on time drives it ≥ 0.5 s at 0.2 m/s) and was stopped at the end
    assert rosbridge.true_pose()[0] > 0.05 and _base_stopped(rosbridge), (rosbridge.true_pose(), latency)
    # the odometry the belief was predicted with is the base's own odometry, step by step (to the motion
    # model's arc error)
    drift = [float(np.hypot(s["odom_pose"][0] - s["odom_x_m"], s["odom_pose"][1] - s["odom_y_m"])) for s in log.steps]
    assert max(drift) < 0.01, f"dead reckoning off the base's odometry by {np.round(drift, 3).tolist()} m"
    assert "4 steps" in capsys.readouterr().out


def test_servo_that_stops_answering_stops_the_base_and_names_id_and_port(tmp_path, servo_bus, rosbridge, capsys):
    config = write_config(tmp_path, servo_bus, rosbridge)
    timer = _OnceRunning(rosbridge, lambda: servo_bus.silence(2))
    try:
        code, log = _run(config, tmp_path)
    finally:
        timer.cancel()
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert code == 2
    assert f"pan servo id 2 on {servo_bus.port}: stopped answering" in err
    assert _base_stopped(rosbridge)
    assert log.finalized and log.status.startswith("fault: pan servo id 2")
    fatal = [f for f in log.faults if f["fatal"]]
    assert len(fatal) == 1 and "id 2" in fatal[0]["message"]
    # shutting down still released the other pans; the silent one is reported, not hidden
    assert servo_bus.register(1, 64, 1) == 0 and servo_bus.register(3, 64, 1) == 0
    assert any(f["device"] == "close" and "[2]" in f["message"] for f in log.faults)
    assert 1 <= len(log.steps) < 12


def test_camera_timeouts_are_flagged_then_stop_the_robot(tmp_path, servo_bus, rosbridge, capsys):
    # The right camera's sequence ends after 3 frames: steps 4 and 5 flagged, the 3rd miss in a row stops.
    devices = image_sequences(tmp_path, counts=(40, 40, 3))
    config = write_config(tmp_path, servo_bus, rosbridge, devices=devices)
    code, log = _run(config, tmp_path)
    assert code == 2
    assert "camera right: 3 consecutive frames missing; stopping the robot" in capsys.readouterr().err
    flagged = [f for f in log.faults if f["device"] == "camera right" and not f["fatal"]]
    assert [f["t"] for f in flagged] == [3, 4]
    assert len(log.steps) == 5 and log.steps[3]["frame_right_id"] == -1 and log.steps[3]["frame_right_stamp_s"] is None
    assert log.steps[3]["frame_left_id"] >= 0  # the other cameras carried on
    assert _base_stopped(rosbridge) and log.finalized


def test_rosbridge_loss_stops_commands_reconnects_and_integrates_the_gap(tmp_path, servo_bus, rosbridge):
    config = write_config(tmp_path, servo_bus, rosbridge)
    outage = {}  # monotonic times the bridge went down and came back, s

    def cut():
        outage["down"] = time.monotonic()
        rosbridge.available = False
        rosbridge.drop_clients()
        # Nothing reaches the base meanwhile, a zero command neither: it drives on until its own command
        # timeout (0.5 s) stops it — ~0.1 m that the odometry must account for.
        time.sleep(1.0)
        outage["up"] = time.monotonic()
        rosbridge.available = True

    timer = _OnceRunning(rosbridge, cut)
    try:
        code, log = _run(config, tmp_path, "--steps", "8")
    finally:
        timer.join()
    assert code == 0, log.status
    gap = next(f["message"] for f in log.faults if "odometry gap" in f["message"])
    assert f"{UNDELIVERED}: only its own cmd_vel timeout stops it" in gap  # not a claim that it stopped
    before = [c for c in rosbridge.commands if c.received_s < outage["down"]]
    if before[-1].v != 0.0:  # it was driving when the link went (not stopped for a late step just then)
        assert rosbridge.timeouts >= 1, "the base drove on through the outage: its own timeout did not stop it"
    # No command reached the base while the link was down, and none was delivered stale afterwards: a
    # TwistStamped stamped while the bridge was down (queued by roslibpy) would arrive after it came back.
    arrivals = np.array([c.received_s for c in rosbridge.commands])
    assert np.diff(arrivals).max() >= outage["up"] - outage["down"], "a command reached the base during the outage"
    stale = [(round(c.received_s - outage["up"], 3), round(c.age_s, 3)) for c in rosbridge.commands
             if c.received_s > outage["up"] and c.received_s - c.age_s < outage["up"]]
    assert all(c.stamped for c in rosbridge.commands) and not stale, (
        f"commands stamped during the outage were delivered after it (s after, age s): {stale}")
    # The motion during the outage is in the odometry the belief was predicted with, not dropped: every
    # step's dead-reckoned pose is the base's own odometry at that step (to the motion model's arc error),
    # while the outage alone moved the base ~0.1 m.
    drift = [float(np.hypot(s["odom_pose"][0] - s["odom_x_m"], s["odom_pose"][1] - s["odom_y_m"])) for s in log.steps]
    assert max(drift) < 0.01, f"dead reckoning off the base's odometry by {np.round(drift, 3).tolist()} m"


def test_rosbridge_gone_for_good_is_a_fault_naming_host_and_port(tmp_path, servo_bus, rosbridge, capsys):
    config = write_config(tmp_path, servo_bus, rosbridge)
    config.write_text(config.read_text().replace("reconnect_timeout_s = 2.0", "reconnect_timeout_s = 1.0"))

    def gone():
        rosbridge.available = False
        rosbridge.drop_clients()

    timer = _OnceRunning(rosbridge, gone)
    try:
        code, log = _run(config, tmp_path)
    finally:
        timer.cancel()
    assert code == 2
    err = capsys.readouterr().err
    assert f"base at ws://127.0.0.1:{rosbridge.port}: no odometry for 1 s (rosbridge connection lost)" in err
    assert log.finalized and log.status.startswith("fault: base at ws://127.0.0.1")
    # the shutdown says the truth: the zero command had no way to the base
    assert f"base at ws://127.0.0.1:{rosbridge.port}: {UNDELIVERED}" in err
    assert any(f["device"] == "close" and UNDELIVERED in f["message"] for f in log.faults)


def test_a_run_that_ends_but_cannot_shut_a_device_down_is_not_a_success(tmp_path, servo_bus, rosbridge, capsys):
    """The step limit is reached, but pan servo 2 does not answer the torque-off at the end: the base
    is still stopped first, and the run exits 2 with a status that says why — not 0."""
    config = write_config(tmp_path, servo_bus, rosbridge)
    servo_bus.fail_at_torque_off(2)
    code, log = _run(config, tmp_path, "--steps", "3")
    assert code == 2
    assert log.finalized and log.status.startswith("step limit (3) reached; shutdown fault: ")
    assert "pan servos [2]" in log.status and "torque-off got no answer" in log.status
    assert _base_stopped(rosbridge)
    assert any(f["device"] == "close" and "torque-off got no answer" in f["message"] for f in log.faults)
    assert "torque-off got no answer" in capsys.readouterr().err


def test_gaze_outside_the_servo_range_is_clamped_and_reported_once(tmp_path, servo_bus, rosbridge):
    config = write_config(tmp_path, servo_bus, rosbridge, servos_extra="gaze_max_deg = 30.0",
                          extra='initial_mode = "d"\n[policy]\nname = "fixed"\nmode = "d"')
    code, log = _run(config, tmp_path, "--steps", "3")
    assert code == 0
    # mode d looks left with two cameras (40°, 40°, 0°): each is clamped every step, reported once
    clamped = [f for f in log.faults if "clamped" in f["message"]]
    assert [f["device"] for f in clamped] == ["pan left", "pan middle"] and all(f["t"] == 0 for f in clamped)
    assert "gaze 40.0° outside [-90°, 30°]: clamped to 30.0°" in clamped[0]["message"]
    assert all(abs(s["pan_left_deg"] - 30.0) < 1.5 for s in log.steps)  # it really went to the limit, every step


@pytest.mark.parametrize("change, message", [
    (lambda t: t.replace("[servos]", "[servo_bus]"), r"robot.toml: servo_bus: unknown key \(did you mean 'servos'\?\)"),
    (lambda t: re.sub(r"\[servos\]\n(.+\n)+", "", t), r"robot.toml: servos: is missing \(a device section the robot needs\)$"),
    (lambda t: t.replace("servo_id = 3", "servo_id = 2"), r"duplicated servo id 2 \(camera\[2\] and camera\[3\]\)"),
    (lambda t: t.replace('steps = 12', 'steps = 12\nmission = [2, 1, 9]'), r"mission\[3\]: unknown landmark id 9"),
    (lambda t: t.replace("[base]", "[base]\nreconect_timeout_s = 3"), r"did you mean 'reconnect_timeout_s'"),
    (lambda t: t.replace('backend = "opencv"', 'backend = "emulated"'),
     r"cameras.backend: 'emulated' cameras are rendered by the device emulators: run with --emulate"),
    (lambda t: t.replace('backend = "opencv"', 'backend = "genicam"'),  # never the simulated producer by default
     r"cameras.cti: is missing \(the GenTL producer \(.cti\) of the cameras, .*; \"viky\" for the genicam wheel's"),
    # typed like a study config's sections (gazefg.config's loader): one line naming file and key, no traceback
    (lambda t: t.replace("[navigator]", '[noise]\ncontrol_var = ["a", 1]\n[navigator]'),
     r"robot.toml: noise.control_var\[0\]: must be float, got 'a'$"),
    (lambda t: t.replace("[navigator]", '[noise]\nstereo_var = [-0.01, 0.02]\n[navigator]'),
     r"robot.toml: noise.stereo_var: must be in \[1e-10, 10000\], got \[-0.01, 0.02\]$"),
    (lambda t: t.replace("[navigator]", '[modes_deg]\na = [0, "x", 0]\n[navigator]'),
     r"robot.toml: modes_deg.a\[1\]: must be float, got 'x'$"),
    (lambda t: t.replace("speed = 0.2", 'speed = "fast"'), r"robot.toml: navigator.speed: must be float, got 'fast'$"),
    (lambda t: t.replace("speed = 0.2", "sped = 0.2"),
     r"robot.toml: navigator.sped: unknown key \(did you mean 'speed'\?\); allowed: speed, switch_radius"),
    (lambda t: t.replace("servo_id = 1", "servo_id = 1\nfov_deg = 400"),
     r"robot.toml: camera\[1\].fov_deg: must be in \(0, 360\] degrees, got 400$"),
    (lambda t: t.replace("[navigator]", "[estimator]\nbogus = 1\n[navigator]"),
     r"robot.toml: estimator.bogus: estimator 'ekf' has no parameter 'bogus'"),
    # a NaN or an infinity would reach the servos' position limits; a part's parameter is typed
    (lambda t: t.replace("servo_id = 1", "servo_id = 1\npan_offset_deg = nan"),
     r"robot.toml: camera\[1\].pan_offset_deg: must be finite, got nan$"),
    (lambda t: t.replace("[servos]", "[servos]\ngaze_min_deg = -inf"),
     r"robot.toml: servos.gaze_min_deg: must be finite, got -inf$"),
    (lambda t: t.replace("servo_id = 2", "servo_id = 2\nmount_m = [0.1, inf]"),
     r"robot.toml: camera\[2\].mount_m\[1\]: must be finite, got inf$"),
    (lambda t: t.replace("servo_id = 1", "servo_id = 1\nintrinsics = { fx = 500.0, fy = 500.0, cx = 32.0, cy = 24.0, "
                                         "dist = [0.1, 0.2, 0.3] }"),
     r"robot.toml: camera\[1\].intrinsics.dist: must hold 0, 4, 5, 8, 12 or 14 coefficients .*, got \[0.1, 0.2, 0.3\]$"),
    (lambda t: t.replace("[navigator]", '[policy]\nsamples = "ten"\n[navigator]'),
     r"robot.toml: policy.samples: must be int, got 'ten'$"),
    (lambda t: t.replace("[navigator]", "[estimator]\ncontrol_cov = 1\n[navigator]"),
     r"robot.toml: estimator.control_cov: estimator 'ekf' takes 'control_cov' from \[noise\] control_var"),
])
def test_a_bad_config_is_rejected_before_anything_moves(tmp_path, servo_bus, rosbridge, capsys, change, message):
    config = write_config(tmp_path, servo_bus, rosbridge)
    config.write_text(change(config.read_text()))
    packets = servo_bus.packets
    assert main(["robot", str(config), "--log", str(tmp_path / "run.mcap")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    import re
    assert re.search(message, err[0]), err[0]
    assert servo_bus.packets == packets and rosbridge.clients == 0 and not rosbridge.commands
    assert not (tmp_path / "run.mcap").exists()


@pytest.mark.parametrize("steps", ["0", "-3"])
def test_a_step_limit_below_one_is_refused_naming_steps(tmp_path, servo_bus, rosbridge, capsys, steps):
    # not the config's limit in its place (0 is falsy), nor a run of no steps
    config = write_config(tmp_path, servo_bus, rosbridge)
    assert main(["robot", str(config), "--log", str(tmp_path / "run.mcap"), "--steps", steps]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [f"gazefg: error: --steps: must be an integer in [1, 100000], got {steps}"]
    assert servo_bus.packets == 0 and rosbridge.clients == 0 and not (tmp_path / "run.mcap").exists()


def test_check_validates_without_opening_anything(tmp_path, servo_bus, rosbridge, capsys):
    config = write_config(tmp_path, servo_bus, rosbridge)
    assert main(["robot", str(config), "--check"]) == 0
    assert "ok (3 cameras, 2 landmarks" in capsys.readouterr().out
    assert servo_bus.packets == 0 and rosbridge.clients == 0


def test_a_missed_deadline_stops_the_base_and_never_drives_it(tmp_path, servo_bus, rosbridge):
    from contextlib import ExitStack

    from gazefg.hw.config import load_robot_config
    from gazefg.hw.robot import Detected
    from gazefg.hw.setup import build_mission, make_world, open_devices
    from gazefg.types import Control

    config = load_robot_config(write_config(tmp_path, servo_bus, rosbridge))  # dt = deadline = 0.25 s
    mission = build_mission(config)
    reports = []

    def slow_detector(frames, pans_rad):  # perception that overruns the step's deadline
        time.sleep(0.3)
        return Detected([])

    with ExitStack() as opening:
        devices = open_devices(config, opening)
        world = make_world(config, devices, mission.rig, slow_detector,
                           report=lambda device, message: reports.append((device, message)))
        opening.pop_all()
    gaze = mission.rig.gaze("a")
    try:
        world.reset(0)
        for ask_step_info in (True, False):  # apply decides on its own: step_info is only a report
            world.observe(gaze)
            if ask_step_info:
                info = world.step_info()
                assert info["deadline_miss"] and info["latency_ms"] > 250 and world.step_info()["t"] == info["t"]
                assert all(isinstance(v, (str, int, float)) for v in info.values())  # flat, as World says
                assert not [r for r in reports if r[0] == "loop"]  # reading it reported nothing
            sent = len(rosbridge.commands)
            world.apply(Control(0.2, 0.0), gaze)
            deadline = time.monotonic() + 2.0
            while len(rosbridge.commands) == sent and time.monotonic() < deadline:
                time.sleep(0.01)
            time.sleep(0.05)  # a command sent with (or after) the stop would be in by now: the link keeps order
            late = rosbridge.commands[sent:]
            assert late and all((c.v, c.omega) == (0.0, 0.0) for c in late)  # stopped, the command never sent
    finally:
        world.close()
    loop = [message for device, message in reports if device == "loop"]
    assert len(loop) == 2 and all("over the 250 ms deadline; base stopped for this step" in m for m in loop)


def test_a_step_that_overruns_its_period_does_not_make_the_next_ones_late(tmp_path, servo_bus, rosbridge):
    """One step's perception takes 2 s (dt = deadline = 0.25 s): that step misses its deadline, and the
    next period starts when it ended — the next steps' latencies are their own, not the 1.75 s the loop
    would otherwise run behind (and catch up on over 7 more missed steps, the base stopped throughout)."""
    from contextlib import ExitStack

    from gazefg.hw.config import load_robot_config
    from gazefg.hw.robot import Detected
    from gazefg.hw.setup import build_mission, make_world, open_devices
    from gazefg.types import Control

    config = load_robot_config(write_config(tmp_path, servo_bus, rosbridge))  # dt = deadline = 0.25 s
    mission = build_mission(config)
    slow = [2.0]

    def detector(frames, pans_rad):  # the first step's perception is slow, the rest are not
        if slow:
            time.sleep(slow.pop())
        return Detected([])

    with ExitStack() as opening:
        devices = open_devices(config, opening)
        world = make_world(config, devices, mission.rig, detector)
        opening.pop_all()
    gaze, latency_ms = mission.rig.gaze("a"), []
    try:
        world.reset(0)
        for _ in range(3):
            world.observe(gaze)
            latency_ms.append(round(world.step_info()["latency_ms"]))
            world.apply(Control(0.0, 0.0), gaze)
    finally:
        world.close()
    assert latency_ms[0] > 2000, latency_ms
    # (the overrun carried on would make the next latency over 1750 ms)
    assert max(latency_ms[1:]) < 1000, f"step latencies {latency_ms} ms: the 2 s step made the next ones late"


class _CrashingCameras:
    """A camera driver that raises an unexpected exception (not a GazefgError) at its third grab."""

    names = ("left", "middle", "right")

    def __init__(self):
        self.grabs = 0

    def grab(self, timeout_s):
        from gazefg.hw.devices import Frame

        self.grabs += 1
        if self.grabs == 3:
            raise RuntimeError("driver bug: buffer pointer is NULL")
        return [Frame(k, np.zeros((48, 64), np.uint8), self.grabs, time.time()) for k in range(3)]

    def close(self):
        pass


def test_a_driver_crashing_mid_run_stops_the_base_releases_the_pans_and_finishes_the_log(
        tmp_path, servo_bus, rosbridge):
    from gazefg.hw.config import load_robot_config
    from gazefg.hw.run import run_robot

    config = load_robot_config(write_config(tmp_path, servo_bus, rosbridge, cameras='backend = "emulated"'))
    with pytest.raises(RuntimeError, match="buffer pointer is NULL"):
        run_robot(config, tmp_path / "run.mcap", cameras=_CrashingCameras(), quiet=True)
    log = read_log(tmp_path / "run.mcap")
    assert log.finalized and log.status == "crash: RuntimeError: driver bug: buffer pointer is NULL"
    assert len(log.steps) == 2 and [f["device"] for f in log.faults if f["fatal"]] == ["run"]
    assert _base_stopped(rosbridge) and rosbridge.commands[0].v > 0  # it had been driving
    assert all(servo_bus.register(i, 64, 1) == 0 for i in (1, 2, 3))
