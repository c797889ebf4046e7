"""Pan servos: ROBOTIS Dynamixel X-series (XL430-W250, XM430-W350) on Protocol 2.0, via dynamixel-sdk.

One servo per camera. At start: ping every id, clear torque, set position mode and the position
limits of the configured gaze range, enable torque. Each step: all goals in one sync write, then
present positions (with each servo's hardware-error byte and moving flag) in one sync read until
settled — within tolerance of the goal *and* no longer moving, so the angle read is the one the next
frame is taken at. A failing serial port (the USB adapter unplugged: pyserial's ``SerialException``)
is a :class:`~gazefg.errors.DeviceError` naming the port and, where one servo was addressed, its id.

A lost or garbled status packet (noise on the bus, a servo busy for one packet time) is retried: every
transaction that expects an answer is repeated up to ``retries`` times before it counts as failed,
and :attr:`DynamixelPans.retried` counts the repeats (the robot logs them per step). A servo that
does not answer any attempt is a fault, as before: the bus did not recover.

Angles: the gaze of camera j is ``θ_j = (units − 2048)·2π/4096 − offset_j`` (rad, counter-clockwise
from the robot's x axis); ``offset_j`` is the calibrated shaft angle at which the camera looks
straight ahead (``gazefg calibrate-pan``).
"""

from __future__ import annotations

import termios
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError, DeviceError
from .devices import PanCommand, PanReading

__all__ = ["ADDR", "UNITS_PER_TURN", "CENTER_UNITS", "UNIT_RAD", "DynamixelPans", "hardware_error_text"]

UNITS_PER_TURN = 4096
CENTER_UNITS = 2048  # 0 rad
UNIT_RAD = 2 * np.pi / UNITS_PER_TURN  # one position unit, the servo's resolution (0.088°)
# What a failing port raises inside the SDK: pyserial's SerialException is an OSError; tcflush on a
# vanished device raises termios.error.
_SERIAL_ERRORS = (OSError, termios.error)


@dataclass(frozen=True)
class _ControlTable:
    """Addresses in the XL430-W250 / XM430-W350 control table (e-manual), bytes from 0."""

    operating_mode: int = 11  # 1 B; 3 = position control
    max_position_limit: int = 48  # 4 B
    min_position_limit: int = 52  # 4 B
    torque_enable: int = 64  # 1 B
    hardware_error: int = 70  # 1 B, bit field
    goal_position: int = 116  # 4 B
    moving: int = 122  # 1 B
    present_position: int = 132  # 4 B


ADDR = _ControlTable()
_POSITION_MODE = 3
# One sync read covers hardware error (70) … present position (132..135): one bus transaction a poll.
_BLOCK_START, _BLOCK_LEN = ADDR.hardware_error, ADDR.present_position + 4 - ADDR.hardware_error

_HARDWARE_ERROR_BITS = {
    0: "input voltage out of range",
    2: "overheating",
    3: "motor encoder fault",
    4: "electrical shock",
    5: "overload",
}


def hardware_error_text(bits: int) -> str:
    """The hardware-error status byte (address 70) in words."""
    words = [text for bit, text in _HARDWARE_ERROR_BITS.items() if bits & (1 << bit)]
    return ", ".join(words) or f"status 0x{bits:02x}"


def _port_handler(sdk, port: str, latency_timer_ms: float):
    """The SDK's ``PortHandler`` of ``port``, waiting for each status packet as the adapter's latency
    timer says (the SDK hard-codes 16 ms)."""

    class Port(sdk.PortHandler):
        def setPacketTimeout(self, packet_length):  # the SDK's formula with this latency timer
            self.packet_start_time = self.getCurrentTime()
            self.packet_timeout = self.tx_time_per_byte * packet_length + 2.0 * latency_timer_ms + 2.0

    return Port(port)


class DynamixelPans:
    """The pan mounts of the cameras, one Dynamixel each, in the order of the rig's cameras.

    Args:
        port: serial device of the bus adapter (``/dev/ttyUSB0``; a pty in tests).
        ids: servo id of each camera's mount, (C,).
        offsets_rad: calibrated shaft angle at zero gaze of each servo, (C,), rad.
        gaze_min_rad, gaze_max_rad: gaze range; commands outside are clamped, and the servos'
            own position limits are set to it as a second guard.
        baudrate: bus speed, bit/s.
        tolerance_rad: a pan is settled when within this of its goal and no longer moving.
        settle_timeout_s: default bound on :meth:`wait_settled`.
        retries: how often a transaction whose answer was lost is repeated before it counts as failed
            (each lost answer costs the packet timeout, ≈ 35 ms at 1 Mbit/s with a 16 ms latency timer).
        latency_timer_ms: the USB adapter's latency timer, ms: a status packet is waited for twice
            this + 2 ms + its transfer time (the SDK's rule; the SDK assumes 16 ms, the FTDI default
            — an adapter set to 1 ms answers sooner). An emulated bus in a busy process needs more.

    Attributes:
        retried: transactions repeated so far because their answer was lost (cumulative).
    """

    def __init__(self, port: str, ids: Sequence[int], offsets_rad: Sequence[float] | None = None,
                 gaze_min_rad: float = -np.pi / 2, gaze_max_rad: float = np.pi / 2, baudrate: int = 1_000_000,
                 tolerance_rad: float = np.deg2rad(1.0), settle_timeout_s: float = 0.5, retries: int = 3,
                 latency_timer_ms: float = 16.0):
        import dynamixel_sdk as sdk  # the [hw] extra

        self._sdk = sdk
        self.port_name = str(port)
        self.ids = tuple(int(i) for i in ids)
        self.offsets_rad = np.zeros(len(self.ids)) if offsets_rad is None else np.asarray(offsets_rad, dtype=float)
        if len(set(self.ids)) != len(self.ids) or self.offsets_rad.shape != (len(self.ids),):
            raise ConfigError(f"servo ids must be unique, one offset each; got ids {list(self.ids)}", key="servos")
        if not gaze_min_rad < gaze_max_rad:
            raise ConfigError("gaze_min_deg must be below gaze_max_deg", key="servos")
        self.gaze_min_rad, self.gaze_max_rad = float(gaze_min_rad), float(gaze_max_rad)
        self.tolerance_rad = float(tolerance_rad)
        self.settle_timeout_s = float(settle_timeout_s)
        if retries < 0:
            raise ConfigError(f"retries must be >= 0, got {retries}", key="servos.retries")
        self.retries = int(retries)
        self.retried = 0
        self._goal_rad = np.zeros(len(self.ids))
        self._port = _port_handler(sdk, self.port_name, float(latency_timer_ms))
        self._packets = sdk.PacketHandler(2.0)
        try:
            opened = self._port.openPort()
        except Exception as exc:  # pyserial raises SerialException (an OSError) for a missing device
            raise DeviceError(f"pan servos on {self.port_name}: cannot open the port ({exc})") from None
        if not opened or not self._bus("setting the baud rate", self._port.setBaudRate, int(baudrate)):
            raise DeviceError(f"pan servos on {self.port_name}: cannot open at {baudrate} bit/s")
        self._sync_write = sdk.GroupSyncWrite(self._port, self._packets, ADDR.goal_position, 4)
        self._sync_read = sdk.GroupSyncRead(self._port, self._packets, _BLOCK_START, _BLOCK_LEN)
        for dxl_id in self.ids:
            self._sync_read.addParam(dxl_id)
        try:  # the last thing the constructor does: once it returns, the caller owns closing
            self._setup()
        except BaseException:  # a fault or an interrupt halfway: servos already enabled must go limp too
            try:
                self._release()
            except Exception:  # the port itself may be what failed; the first error is the one to raise
                pass
            raise

    # --- conversions -------------------------------------------------------------------------------
    def to_units(self, gaze_rad: np.ndarray) -> np.ndarray:
        """Goal position units (C,) of gaze angles (C,), rad."""
        shaft = np.asarray(gaze_rad, dtype=float) + self.offsets_rad
        return np.rint(CENTER_UNITS + shaft * UNITS_PER_TURN / (2 * np.pi)).astype(int)

    def to_gaze(self, units: np.ndarray) -> np.ndarray:
        """Gaze angles (C,), rad, of present position units (C,)."""
        return (np.asarray(units, dtype=float) - CENTER_UNITS) * 2 * np.pi / UNITS_PER_TURN - self.offsets_rad

    # --- the PanServos protocol ----------------------------------------------------------------------
    def command(self, gaze_rad: np.ndarray) -> PanCommand:
        wanted = np.asarray(gaze_rad, dtype=float)
        goal = np.clip(wanted, self.gaze_min_rad, self.gaze_max_rad)
        self._sync_write.clearParam()
        for dxl_id, units in zip(self.ids, self.to_units(goal)):
            self._sync_write.addParam(dxl_id, int(units).to_bytes(4, "little", signed=True))
        result = self._bus("goal sync write", self._sync_write.txPacket)
        if result != self._sdk.COMM_SUCCESS:
            raise DeviceError(f"pan servos on {self.port_name}: goal sync write failed "
                              f"({self._packets.getTxRxResult(result)})")
        self._goal_rad = goal
        return PanCommand(goal_rad=goal, clamped=~np.isclose(goal, wanted))

    def read(self) -> PanReading:
        for _ in range(2):  # a second round when every servo answers its ping: the bus recovered
            result = self._answered("position sync read", self._sync_read.txRxPacket)
            if result == self._sdk.COMM_SUCCESS:
                break
            self._name_the_silent_servo()
        else:
            raise DeviceError(f"pan servos {list(self.ids)} on {self.port_name}: position sync read failed "
                              f"({self._packets.getTxRxResult(result)}) though every servo answers a ping")
        units, moving = [], []
        for dxl_id in self.ids:
            get = self._sync_read.getData
            error = get(dxl_id, ADDR.hardware_error, 1)
            if error:
                raise DeviceError(f"pan servo id {dxl_id} on {self.port_name}: hardware error "
                                  f"({hardware_error_text(error)}); torque is off until it is rebooted")
            position = get(dxl_id, ADDR.present_position, 4)
            units.append(position - (1 << 32) if position >= 1 << 31 else position)
            moving.append(bool(get(dxl_id, ADDR.moving, 1)))
        return PanReading(positions_rad=self.to_gaze(np.array(units)), goal_rad=self._goal_rad.copy(),
                          moving=np.array(moving))

    def wait_settled(self, timeout_s: float | None = None) -> tuple[PanReading, bool]:
        deadline = time.monotonic() + (self.settle_timeout_s if timeout_s is None else timeout_s)
        while True:
            reading = self.read()
            near = np.abs(reading.positions_rad - reading.goal_rad) <= self.tolerance_rad
            if np.all(near & ~reading.moving):
                return reading, True
            if time.monotonic() >= deadline:
                return reading, False
            time.sleep(0.005)

    def close(self) -> None:
        """Torque off (the mounts go limp, nothing is driven against a stuck camera) and release the port."""
        failed = self._release()
        if failed:
            raise DeviceError(f"pan servos {failed} on {self.port_name}: torque-off got no answer")

    def _release(self) -> list[int]:
        """Torque off every servo, then close the port; the ids that did not answer."""
        # A transaction cut short (Ctrl-C inside the SDK) leaves the port marked busy, and the SDK would
        # then refuse every packet: the bus is idle again by the time we get here.
        self._port.is_using = False
        failed = []
        try:
            for dxl_id in self.ids:
                result, _ = self._answered("torque off", self._packets.write1ByteTxRx, self._port, dxl_id,
                                           ADDR.torque_enable, 0, dxl_id=dxl_id)
                if result != self._sdk.COMM_SUCCESS:
                    failed.append(dxl_id)
        finally:
            self._bus("closing the port", self._port.closePort)
        return failed

    # --- internals -----------------------------------------------------------------------------------
    def _setup(self) -> None:
        for dxl_id in self.ids:
            model, result, error = self._answered("ping", self._packets.ping, self._port, dxl_id, dxl_id=dxl_id)
            if result != self._sdk.COMM_SUCCESS:
                raise DeviceError(f"pan servo id {dxl_id} on {self.port_name}: no answer to ping "
                                  f"({self._packets.getTxRxResult(result)}); check id, cable, power and baud rate")
            bits = self._read(dxl_id, ADDR.hardware_error, 1)
            if bits:
                raise DeviceError(f"pan servo id {dxl_id} on {self.port_name}: hardware error "
                                  f"({hardware_error_text(bits)}); power-cycle or reboot it")
        low, high = self.to_units(np.full(len(self.ids), self.gaze_min_rad)), self.to_units(
            np.full(len(self.ids), self.gaze_max_rad))
        for k, dxl_id in enumerate(self.ids):
            # EEPROM (mode, limits) is writable only with torque off.
            self._write(dxl_id, ADDR.torque_enable, 0, 1)
            self._write(dxl_id, ADDR.operating_mode, _POSITION_MODE, 1)
            self._write(dxl_id, ADDR.max_position_limit, int(high[k]), 4)
            self._write(dxl_id, ADDR.min_position_limit, int(low[k]), 4)
            self._write(dxl_id, ADDR.torque_enable, 1, 1)

    def _bus(self, what: str, call: Callable, *args, dxl_id: int | None = None):
        """``call(*args)``, one SDK transaction; a failing serial port becomes a DeviceError naming the
        port (and the servo addressed, if one was)."""
        try:
            return call(*args)
        except _SERIAL_ERRORS as exc:
            who = f"pan servo id {dxl_id}" if dxl_id is not None else f"pan servos {list(self.ids)}"
            raise DeviceError(f"{who} on {self.port_name}: {what}: serial port failed ({exc}); "
                              "is the bus adapter still connected?") from None

    def _answered(self, what: str, call: Callable, *args, dxl_id: int | None = None):
        """``call(*args)``, an SDK transaction that expects a status packet, repeated up to ``retries``
        times while the answer is lost or garbled (the result code: the value itself, or the second
        last of a tuple); what the last attempt returned."""
        lost = (self._sdk.COMM_RX_TIMEOUT, self._sdk.COMM_RX_CORRUPT, self._sdk.COMM_RX_FAIL)
        for attempt in range(self.retries + 1):
            out = self._bus(what, call, *args, dxl_id=dxl_id)
            result = out if isinstance(out, int) else out[-2] if len(out) == 3 else out[0]
            if result not in lost or attempt == self.retries:
                return out
            self.retried += 1

    def _read(self, dxl_id: int, address: int, size: int) -> int:
        read = {1: self._packets.read1ByteTxRx, 4: self._packets.read4ByteTxRx}[size]
        value, result, error = self._answered(f"read of address {address}", read, self._port, dxl_id, address,
                                              dxl_id=dxl_id)
        self._check(dxl_id, result, error, f"read of address {address}")
        return int(value)

    def _write(self, dxl_id: int, address: int, value: int, size: int) -> None:
        write = {1: self._packets.write1ByteTxRx, 4: self._packets.write4ByteTxRx}[size]
        result, error = self._answered(f"write to address {address}", write, self._port, dxl_id, address, value,
                                       dxl_id=dxl_id)
        self._check(dxl_id, result, error, f"write of {value} to address {address}")

    def _check(self, dxl_id: int, result: int, error: int, what: str) -> None:
        if result != self._sdk.COMM_SUCCESS:
            raise DeviceError(f"pan servo id {dxl_id} on {self.port_name}: {what} got no answer "
                              f"({self._packets.getTxRxResult(result)})")
        if error & 0x7F:
            raise DeviceError(f"pan servo id {dxl_id} on {self.port_name}: {what} refused "
                              f"({self._packets.getRxPacketError(error)})")

    def _name_the_silent_servo(self) -> None:
        """A failed sync read says only that the chain broke; ping each servo to say which one (a
        DeviceError naming it); returns if every servo answers."""
        for dxl_id in self.ids:
            _, ping, _ = self._answered("ping", self._packets.ping, self._port, dxl_id, dxl_id=dxl_id)
            if ping != self._sdk.COMM_SUCCESS:
                raise DeviceError(f"pan servo id {dxl_id} on {self.port_name}: stopped answering "
                                  f"({self._packets.getTxRxResult(ping)})")
