"""The Dynamixel pan driver against the Protocol 2.0 emulator on a pty (the SDK runs unmodified)."""

from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("dynamixel_sdk")

from gazefg.errors import DeviceError  # noqa: E402
from gazefg.hw.dynamixel import ADDR, UNIT_RAD, UNITS_PER_TURN, DynamixelPans  # noqa: E402
from gazefg.hw.emulators.dynamixel import DynamixelEmulator, crc16  # noqa: E402

from .conftest import LATENCY_MS  # noqa: E402

pytestmark = pytest.mark.timeout(60)
IDS = (1, 2, 3)


@pytest.fixture
def bus():
    with DynamixelEmulator(ids=IDS, speed_rad_s=4.0) as emulator:
        yield emulator


def test_crc16_matches_the_protocol_reference_packet():
    # The ping instruction packet of the ROBOTIS e-manual (Protocol 2.0, id 1): CRC 0x4E19.
    assert crc16(bytes.fromhex("FFFFFD0001030001")) == 0x4E19


def test_setup_sets_position_mode_limits_of_the_gaze_range_and_torque(bus):
    offsets = np.deg2rad([0.0, 5.0, -5.0])
    pans = DynamixelPans(bus.port, IDS, offsets, gaze_min_rad=np.deg2rad(-90), gaze_max_rad=np.deg2rad(90),
                         latency_timer_ms=LATENCY_MS)
    try:
        for dxl_id, off in zip(IDS, offsets):
            assert bus.register(dxl_id, ADDR.operating_mode, 1) == 3
            assert bus.register(dxl_id, ADDR.torque_enable, 1) == 1
            quarter = UNITS_PER_TURN // 4
            shift = round(off * UNITS_PER_TURN / (2 * np.pi))
            assert bus.register(dxl_id, ADDR.min_position_limit, 4) == 2048 - quarter + shift
            assert bus.register(dxl_id, ADDR.max_position_limit, 4) == 2048 + quarter + shift
    finally:
        pans.close()
    assert all(bus.register(i, ADDR.torque_enable, 1) == 0 for i in IDS)  # released on close


def test_goals_are_reached_and_read_back_through_the_calibration_offsets(bus):
    offsets = np.deg2rad([0.0, 10.0, -10.0])
    pans = DynamixelPans(bus.port, IDS, offsets, latency_timer_ms=LATENCY_MS)
    try:
        goal = np.deg2rad([40.0, 0.0, -40.0])
        pans.command(goal)
        reading, settled = pans.wait_settled(2.0)
        assert settled
        np.testing.assert_allclose(reading.positions_rad, goal, atol=np.deg2rad(1.0))
        # the shaft itself is at gaze + offset
        np.testing.assert_allclose(bus.angles_rad(IDS), goal + offsets, atol=np.deg2rad(1.0))
    finally:
        pans.close()


def test_gaze_outside_the_range_is_clamped_and_flagged(bus):
    pans = DynamixelPans(bus.port, IDS, gaze_min_rad=np.deg2rad(-90), gaze_max_rad=np.deg2rad(90),
                         latency_timer_ms=LATENCY_MS)
    try:
        command = pans.command(np.deg2rad([120.0, 0.0, -95.0]))
        np.testing.assert_allclose(np.rad2deg(command.goal_rad), [90.0, 0.0, -90.0])
        assert command.clamped.tolist() == [True, False, True]
        reading, settled = pans.wait_settled(2.0)
        assert settled and abs(np.rad2deg(reading.positions_rad[0]) - 90.0) < 1.0
    finally:
        pans.close()


def test_settling_is_bounded_by_its_timeout():
    with DynamixelEmulator(ids=IDS, speed_rad_s=0.2) as slow:
        pans = DynamixelPans(slow.port, IDS, settle_timeout_s=0.2, latency_timer_ms=LATENCY_MS)
        try:
            tic = time.monotonic()
            pans.command(np.deg2rad([80.0, 0.0, 0.0]))
            reading, settled = pans.wait_settled()
            waited = time.monotonic() - tic
            # bounded by the 0.2 s timeout, not by the 7 s swing: it returns unsettled, on the way
            assert not settled, f"wait_settled waited for the swing ({waited:.2f} s) despite a 0.2 s timeout"
            # it was read on the way: moving at 0.2 rad/s for at most the time waited (+ one unit)
            assert 0.0 < reading.positions_rad[0] <= 0.2 * waited + UNIT_RAD, (reading.positions_rad[0], waited)
        finally:
            pans.close()


def test_settled_means_within_tolerance_and_no_longer_moving():
    # At 1 rad/s a pan is inside a 1° tolerance ~17 ms before it stops: the reading taken then is up to
    # 1° short of where the shaft comes to rest, and the frame grabbed next is taken there.
    with DynamixelEmulator(ids=IDS, speed_rad_s=1.0) as slow:
        pans = DynamixelPans(slow.port, IDS, tolerance_rad=np.deg2rad(1.0), latency_timer_ms=LATENCY_MS)
        try:
            goal = np.deg2rad([20.0, -10.0, 0.0])
            pans.command(goal)
            reading, settled = pans.wait_settled(2.0)
            assert settled and not reading.moving.any()
            # the angle read is where the shaft is (and stays), to the servo's one-unit resolution
            np.testing.assert_allclose(reading.positions_rad, slow.angles_rad(IDS), atol=UNIT_RAD)
            np.testing.assert_allclose(reading.positions_rad, goal, atol=UNIT_RAD)
        finally:
            pans.close()


def test_a_servo_that_stops_answering_is_named_with_its_port(bus):
    pans = DynamixelPans(bus.port, IDS, latency_timer_ms=LATENCY_MS)
    try:
        bus.silence(2)
        with pytest.raises(DeviceError, match=rf"pan servo id 2 on {bus.port}: stopped answering"):
            pans.read()
    finally:
        bus.silence(2, False)
        pans.close()


def test_a_hardware_error_is_read_and_reported(bus):
    pans = DynamixelPans(bus.port, IDS, latency_timer_ms=LATENCY_MS)
    try:
        bus.hardware_error(3, 1 << 5)
        with pytest.raises(DeviceError, match=rf"pan servo id 3 on {bus.port}: hardware error \(overload\)"):
            pans.read()
    finally:
        pans.close()


def test_a_bus_adapter_pulled_out_mid_run_is_a_device_error_naming_the_port(bus):
    pans = DynamixelPans(bus.port, IDS, latency_timer_ms=LATENCY_MS)
    try:
        pans.command(np.deg2rad([10.0, 0.0, 0.0]))
        bus.unplug()  # the pty's master side closes: pyserial's reads and writes fail from now on
        with pytest.raises(DeviceError, match=rf"pan servos \[1, 2, 3\] on {bus.port}: position sync read: "
                                              r"serial port failed \(.*\); is the bus adapter still connected"):
            pans.read()
    finally:
        with pytest.raises(DeviceError, match=rf"pan servo id 1 on {bus.port}: torque off: serial port failed"):
            pans.close()


def test_a_status_packet_is_waited_for_as_the_latency_timer_says(bus):
    """The SDK's rule — 2 × the adapter's latency timer + 2 ms + the packet's transfer time — with the
    configured timer instead of the SDK's fixed 16 ms; a lost answer is waited for that long before it is
    asked again (at least: a busy machine only adds to it)."""
    for timer_ms in (LATENCY_MS, 250.0):
        pans = DynamixelPans(bus.port, IDS, latency_timer_ms=timer_ms)
        try:
            pans._port.setPacketTimeout(14)
            assert pans._port.packet_timeout == pytest.approx(14 * pans._port.tx_time_per_byte + 2 * timer_ms + 2.0)
            bus.drop_status(1)
            tic = time.monotonic()
            pans.read()
            waited = time.monotonic() - tic
            assert waited >= 2e-3 * timer_ms, f"a lost answer given up after {waited:.3f} s ({timer_ms} ms timer)"
        finally:
            pans.close()


def test_a_missing_servo_or_port_is_rejected_at_start(bus):
    with pytest.raises(DeviceError, match=rf"pan servo id 4 on {bus.port}: no answer to ping"):
        DynamixelPans(bus.port, (1, 2, 4), latency_timer_ms=LATENCY_MS)
    with pytest.raises(DeviceError, match=r"/dev/nonexistent-gazefg: cannot open the port"):
        DynamixelPans("/dev/nonexistent-gazefg", IDS)


def test_a_setup_that_fails_halfway_leaves_no_servo_torqued(bus):
    """Servo 3's offset puts its position limit beyond one turn, which the servo refuses — after
    servos 1 and 2 were set up and enabled: the error names servo 3, and 1 and 2 are released again
    (and the port: it opens afresh)."""
    offsets = np.radians([0.0, 0.0, 150.0])  # + 90° of gaze range: 4778 units > 4095
    with pytest.raises(DeviceError, match=rf"pan servo id 3 on {bus.port}: write of 4779 to address {ADDR.max_position_limit} refused"):
        DynamixelPans(bus.port, IDS, offsets, latency_timer_ms=LATENCY_MS)
    assert [bus.register(i, ADDR.torque_enable, 1) for i in IDS] == [0, 0, 0]
    DynamixelPans(bus.port, IDS, latency_timer_ms=LATENCY_MS).close()


def test_emulator_locks_eeprom_while_torque_is_on(bus):
    import dynamixel_sdk as sdk

    port = sdk.PortHandler(bus.port)
    port.openPort()
    packets = sdk.PacketHandler(2.0)
    try:
        assert packets.write1ByteTxRx(port, 1, ADDR.torque_enable, 1) == (sdk.COMM_SUCCESS, 0)
        result, error = packets.write1ByteTxRx(port, 1, ADDR.operating_mode, 1)
        assert result == sdk.COMM_SUCCESS and error == 7  # access error, as the real servo answers
        assert bus.register(1, ADDR.operating_mode, 1) == 3
    finally:
        port.closePort()
