"""Transient loss on the servo bus and the base link: a lost status packet is asked for again and
counted, a late odometry message is waited for and counted, and neither stops the robot; persistent
loss still does (docs/reliability.md)."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest

from gazefg.cli import main
from gazefg.errors import DeviceError
from gazefg.hw.config import load_robot_config
from gazefg.hw.dynamixel import ADDR, DynamixelPans
from gazefg.hw.emulators.rosbridge import FakeRosbridge
from gazefg.hw.emulators.soak import sensed_s
from gazefg.hw.mcaplog import read_log, summarize
from gazefg.hw.setup import build_mission, make_detector, make_world, open_devices
from gazefg.loop import run_episode

from .conftest import LATENCY_MS, write_config

pytestmark = pytest.mark.timeout(90)
IDS = (1, 2, 3)


def test_one_lost_status_packet_in_a_sync_read_is_asked_again_and_counted(servo_bus):
    pans = DynamixelPans(servo_bus.port, IDS, latency_timer_ms=LATENCY_MS)
    try:
        before = pans.retried  # 0, unless a busy machine made an answer at setup late
        servo_bus.drop_status(2)  # servo 2's next answer never arrives: the chain stops there
        reading = pans.read()
        # (a busy machine can make an answer late too: at least the one lost was asked again)
        assert servo_bus.lost == 1 and pans.retried - before >= 1, (
            f"{pans.retried - before} retries for the one lost answer")
        np.testing.assert_allclose(reading.positions_rad, 0.0, atol=np.deg2rad(0.2))
    finally:
        pans.close()


def test_lost_answers_at_setup_and_at_torque_off_are_asked_again(servo_bus):
    servo_bus.drop_status(1)  # the first ping
    pans = DynamixelPans(servo_bus.port, IDS, latency_timer_ms=LATENCY_MS)
    at_setup = pans.retried  # the lost ping (and, on a busy machine, perhaps a late answer)
    assert servo_bus.lost == 1 and at_setup >= 1, f"{at_setup} retries at setup for the lost ping"
    servo_bus.drop_status(3)  # its torque-off answer
    pans.close()  # no "torque-off got no answer"
    assert servo_bus.lost == 2 and pans.retried - at_setup >= 1, "the lost torque-off answer was not asked again"
    assert [servo_bus.register(i, ADDR.torque_enable, 1) for i in IDS] == [0, 0, 0]


def test_a_servo_that_stays_silent_is_still_a_fault_naming_it(servo_bus):
    pans = DynamixelPans(servo_bus.port, IDS, retries=2, latency_timer_ms=LATENCY_MS)
    try:
        servo_bus.silence(3)
        with pytest.raises(DeviceError, match=f"pan servo id 3 on {servo_bus.port}: stopped answering"):
            pans.read()
        assert pans.retried >= 2  # the sync read was asked again twice before the pings named servo 3
    finally:
        servo_bus.silence(3, False)
        pans.close()


def test_more_lost_answers_in_a_row_than_retries_is_a_fault(servo_bus):
    pans = DynamixelPans(servo_bus.port, IDS, retries=1, latency_timer_ms=LATENCY_MS)
    try:
        servo_bus.drop_status(2, count=4)  # sync read twice, then the naming ping twice
        with pytest.raises(DeviceError, match="pan servo id 2 .*stopped answering"):
            pans.read()
    finally:
        pans.close()


class _Every:
    """Calls ``action`` every ``period_s`` on a thread until stopped."""

    def __init__(self, period_s: float, action):
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(period_s, action), daemon=True)
        self._thread.start()

    def _run(self, period_s, action):
        while not self._stop.wait(period_s):
            action()

    def stop(self):
        self._stop.set()
        self._thread.join()


def test_a_robot_run_with_lost_servo_answers_completes_and_logs_them(tmp_path, servo_bus, rosbridge, capsys):
    config = write_config(tmp_path, servo_bus, rosbridge)
    rng, issued, served = np.random.default_rng(7), [], []

    def lose_one() -> None:
        # One answer lost at a time, once the robot is stepping, never two in a row: the next only after
        # the bus has served 3 more instructions since the last loss (its retry among them), however long
        # a retry waits.
        if len(rosbridge.commands) < 2 or servo_bus.lost < len(issued):
            return
        if len(served) == len(issued):  # the last loss has happened: count from here
            served.append(servo_bus.packets)
        if servo_bus.packets >= served[-1] + 3:
            issued.append(int(rng.integers(1, 4)))
            servo_bus.drop_status(issued[-1])

    drops = _Every(0.1, lose_one)
    try:
        code = main(["robot", str(config), "--log", str(tmp_path / "run.mcap"), "--quiet", "--steps", "8"])
    finally:
        drops.stop()
    assert code == 0, capsys.readouterr().err
    log = read_log(tmp_path / "run.mcap")
    assert log.status == "step limit (8) reached"
    # no fault of the bus (a busy machine may add deadline misses and unsettled pans: those are not it)
    assert not [f for f in log.faults if f["fatal"] or "answer" in f["message"] or "sync read" in f["message"]]
    # every answer lost before the last step sensed was asked again by then (one lost at the shutdown's
    # torque-off is retried after the last count: the faults above would name it otherwise)
    lost = sum(t <= sensed_s(log.steps[-1]) for t in servo_bus.lost_at_s)
    retried = log.steps[-1]["bus_retries"]
    assert lost >= 1 and retried >= lost, (
        f"{lost} answers lost while stepping ({servo_bus.lost} in all), {retried} asked again")
    assert "servo answers asked again" in summarize(log)


def test_late_odometry_is_waited_for_and_counted_not_a_stop(tmp_path, servo_bus, rosbridge):
    """At one period's end the odometry is late: it stopped ~0.45 s before (odom_timeout_s = 0.3) and comes back 0.1 s after
    (a delayed message). Before, that was an "odometry gap" and a stop of the base."""
    config = load_robot_config(write_config(tmp_path, servo_bus, rosbridge, dt=0.5))
    mission, reports = build_mission(config), []
    from contextlib import ExitStack

    with ExitStack() as stack:
        devices = open_devices(config, stack)
        world = make_world(config, devices, mission.rig, make_detector(config),
                           report=lambda device, message: reports.append((device, message)))
        stack.pop_all()
        try:
            def on_step(record) -> None:
                if record.t == 2:  # odometry stops now and resumes 0.1 s after this period's end
                    rosbridge.odom_paused = True
                    resume = world._step_start + world.dt + 0.1 - time.monotonic()
                    threading.Timer(resume, lambda: setattr(rosbridge, "odom_paused", False)).start()

            run_episode(world, mission.belief, mission.policy, mission.navigator, mission.rig, 5, 0, config.dt,
                        on_step=on_step)
        finally:
            world.close()
    # (a busy machine can make another period's odometry late too: each one is counted)
    assert world.odom_late >= 1, "the late odometry was not counted"
    assert not [r for r in reports if "odometry gap" in r[1]], reports
    assert rosbridge.timeouts == 0, "the base stopped on its own command timeout"  # it never went without commands


def test_delayed_rosbridge_messages_keep_their_order_and_their_delays_overlap():
    """The fake rosbridge's congested link (``delay_prob``): every message here is held up 0.2 s. Each
    arrives no sooner than that after it was sent, in the order sent, the last ones too (sent just before
    the client closed); and the delays overlap, as on a TCP stream, instead of adding up — 20 delays of
    0.2 s one after the other would take at least 4 s, the lower bound of that model."""
    from websockets.sync.client import connect

    n, delay_s = 20, 0.2
    with FakeRosbridge(delay_prob=1.0, delay_s=delay_s) as fake:
        sent = []
        with connect(f"ws://127.0.0.1:{fake.port}") as client:
            for k in range(n):
                sent.append(time.monotonic())
                client.send(json.dumps({"op": "publish", "topic": "/cmd_vel",
                                        "msg": {"linear": {"x": k / 100}, "angular": {"z": 0.0}}}))
        deadline = time.monotonic() + 30.0  # a bound on waiting only
        while len(fake.commands) < n and time.monotonic() < deadline:
            time.sleep(0.05)
        commands = list(fake.commands)
    assert fake.delayed == n and [c.v for c in commands] == [k / 100 for k in range(n)], [c.v for c in commands]
    held = [round(c.received_s - s, 3) for c, s in zip(commands, sent)]
    assert min(held) >= delay_s, f"a message arrived sooner than its {delay_s} s delay: {held} s"
    assert commands[-1].received_s - sent[0] < n * delay_s, f"the delays added up: held {held} s"
