"""A stateful Dynamixel Protocol 2.0 bus on a pseudo-terminal: XL430-W250 pan servos.

The SDK opens the pty's slave side as if it were a USB2Dynamixel adapter; this emulator answers on
the master side with real status packets (CRC-16, byte stuffing). It implements what a pan mount
uses — ping, read, write, sync read, sync write, reboot — over an XL430 control table, and moves each
servo toward its goal at a configured speed while torque is on. Faults can be injected: a servo that
stops answering (a cut cable, a brown-out), a lost status packet (one answer that never arrives —
noise on the bus — or a random fraction of all answers), a hardware-error status (overload,
overheating), and the bus adapter pulled out (the host's serial port fails).

Example::

    with DynamixelEmulator(ids=(1, 2, 3)) as bus:
        port = PortHandler(bus.port)   # "/dev/pts/N"
"""

from __future__ import annotations

import os
import pty
import select
import struct
import threading
import time
import tty
from dataclasses import dataclass, field

import numpy as np

from ..dynamixel import ADDR, CENTER_UNITS, UNITS_PER_TURN

__all__ = ["LATENCY_TIMER_MS", "DynamixelEmulator"]

#: The ``[servos] latency_timer_ms`` to talk to the emulator with, ms. It answers from a thread of the
#: calling process, which a busy machine can hold up for tens of ms — past the 34 ms the SDK's 16 ms
#: timer waits for a status packet, so late answers would pass for lost ones (four in a row: a fault).
#: With 100 ms an answer is waited for ~200 ms, which is also what an injected loss costs.
LATENCY_TIMER_MS = 100.0

_INST_PING, _INST_READ, _INST_WRITE, _INST_REBOOT = 0x01, 0x02, 0x03, 0x08
_INST_SYNC_READ, _INST_SYNC_WRITE, _INST_STATUS = 0x82, 0x83, 0x55
_ERR_INSTRUCTION, _ERR_DATA_LIMIT, _ERR_ACCESS, _ALERT = 0x02, 0x06, 0x07, 0x80
_TABLE_SIZE = 256  # the XL430's table runs further (indirect data); a pan mount needs none of that
_EEPROM_END = 64  # addresses below the torque-enable byte are EEPROM: writable only with torque off
_BROADCAST = 0xFE


def crc16(data: bytes) -> int:
    """CRC-16/BUYPASS (polynomial 0x8005, no reflection), the checksum of Protocol 2.0 packets.

    Computed bit by bit here, independently of the SDK's table, so a packet the SDK builds is
    checked against a second implementation.
    """
    crc = 0
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def _stuff(body: bytes) -> bytes:
    """Protocol 2.0 byte stuffing: a 0xFD after 0xFF 0xFF inside a packet gets a second 0xFD."""
    out = bytearray()
    for b in body:
        out.append(b)
        if b == 0xFD and out[-3:-1] == b"\xff\xff":
            out.append(0xFD)
    return bytes(out)


def _unstuff(body: bytes) -> bytes:
    out = bytearray()
    i = 0
    while i < len(body):
        out.append(body[i])
        if body[i] == 0xFD and i + 1 < len(body) and body[i + 1] == 0xFD and out[-3:-1] == b"\xff\xff":
            i += 1  # drop the stuffed byte
        i += 1
    return bytes(out)


def _status(dxl_id: int, error: int, params: bytes = b"") -> bytes:
    body = _stuff(bytes([_INST_STATUS, error]) + params)
    packet = b"\xff\xff\xfd\x00" + bytes([dxl_id]) + struct.pack("<H", len(body) + 2) + body
    return packet + struct.pack("<H", crc16(packet))


@dataclass
class _Servo:
    table: bytearray
    position: float  # actual shaft position, servo units (float: it moves continuously)
    silent: bool = False
    dies_at_torque_off: bool = False
    updated: float = field(default_factory=time.monotonic)


class DynamixelEmulator:
    """XL430-W250 servos on one Protocol 2.0 bus behind a pseudo-terminal.

    Args:
        ids: servo ids on the bus.
        speed_rad_s: how fast a servo with torque on moves toward its goal, rad/s.
        initial_rad: shaft angle of every servo at power-on, rad from the centre (2048).
        model: model number answered to a ping (1060 = XL430-W250).
        status_loss: probability that any one status packet is lost (the instruction was executed, its
            answer never arrives), drawn from a generator seeded with ``seed``.

    Attributes:
        port: the device path to give the SDK's ``PortHandler``.
        packets: instruction packets received; lost: status packets dropped (injected).
        lost_at_s: the host time (s since the epoch, the clock of a :class:`Frame`'s ``stamp_s``) of each
            one dropped, in order — which of them came before a given step of a run.
    """

    def __init__(self, ids: tuple[int, ...] = (1, 2, 3), speed_rad_s: float = 3.0, initial_rad: float = 0.0,
                 model: int = 1060, status_loss: float = 0.0, seed: int = 0):
        self._speed_units = speed_rad_s * UNITS_PER_TURN / (2 * np.pi)
        self._lock = threading.Lock()
        self._servos: dict[int, _Servo] = {}
        for dxl_id in ids:
            table = bytearray(_TABLE_SIZE)
            table[0:2] = struct.pack("<H", model)
            table[6] = 52  # firmware version
            table[7] = dxl_id
            table[ADDR.operating_mode] = 3
            struct.pack_into("<I", table, ADDR.max_position_limit, UNITS_PER_TURN - 1)
            struct.pack_into("<I", table, ADDR.min_position_limit, 0)
            start = CENTER_UNITS + initial_rad * UNITS_PER_TURN / (2 * np.pi)
            struct.pack_into("<I", table, ADDR.goal_position, int(round(start)))
            self._servos[dxl_id] = _Servo(table, start)
        self._master, self._slave = pty.openpty()
        tty.setraw(self._slave)  # no echo, no line discipline: a serial line, not a terminal
        self.port = os.ttyname(self._slave)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="dynamixel-emulator", daemon=True)
        self.packets = 0  # instruction packets received, for tests
        self.status_loss = float(status_loss)
        self._rng = np.random.default_rng(seed)
        self._drop: dict[int, int] = {}  # servo id → status packets still to lose
        self.lost = 0
        self.lost_at_s: list[float] = []

    # --- lifecycle -----------------------------------------------------------------------------
    def start(self) -> DynamixelEmulator:
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        for fd in (self._master, self._slave):
            if fd is None:
                continue
            try:
                os.close(fd)
            except OSError:
                pass
        self._master = self._slave = None

    def __enter__(self) -> DynamixelEmulator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # --- what tests and the camera emulator look at --------------------------------------------
    def angles_rad(self, ids: tuple[int, ...]) -> np.ndarray:
        """Actual shaft angles of ``ids`` now, rad from the centre position."""
        with self._lock:
            now = time.monotonic()
            return np.array([(self._advance(self._servos[i], now) - CENTER_UNITS) * 2 * np.pi / UNITS_PER_TURN
                             for i in ids])

    def register(self, dxl_id: int, address: int, size: int) -> int:
        """The control-table value at ``address`` (``size`` bytes, little-endian) of servo ``dxl_id``."""
        with self._lock:
            self._advance(self._servos[dxl_id], time.monotonic())
            return int.from_bytes(self._servos[dxl_id].table[address:address + size], "little")

    # --- fault injection -------------------------------------------------------------------------
    def silence(self, dxl_id: int, silent: bool = True) -> None:
        """Make servo ``dxl_id`` stop answering (or answer again)."""
        with self._lock:
            self._servos[dxl_id].silent = silent

    def drop_status(self, dxl_id: int, count: int = 1) -> None:
        """Lose the next ``count`` status packets of servo ``dxl_id`` (it executes the instructions but
        its answers never arrive, as with noise on the bus); in a sync read the chain of answers
        stops there, as the SDK sees it."""
        with self._lock:
            self._drop[dxl_id] = self._drop.get(dxl_id, 0) + int(count)

    def fail_at_torque_off(self, dxl_id: int) -> None:
        """Make servo ``dxl_id`` stop answering when its torque is next switched off after being on —
        the torque-off a driver sends at the end of a run goes unanswered (a brown-out)."""
        with self._lock:
            self._servos[dxl_id].dies_at_torque_off = True

    def unplug(self) -> None:
        """Pull the USB adapter out: the emulator stops and the pty's master side closes, so the host's
        port fails from now on (pyserial raises ``SerialException``, as for a vanished device)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        os.close(self._master)
        self._master = None  # never closed twice: the number may belong to another file by then

    def hardware_error(self, dxl_id: int, bits: int) -> None:
        """Raise hardware-error ``bits`` (address 70) on ``dxl_id``; like the real servo, it drops torque."""
        with self._lock:
            servo = self._servos[dxl_id]
            self._advance(servo, time.monotonic())
            servo.table[ADDR.hardware_error] = bits
            servo.table[ADDR.torque_enable] = 0

    # --- the bus ---------------------------------------------------------------------------------
    def _serve(self) -> None:
        buffer = bytearray()
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._master], [], [], 0.05)
                if not ready:
                    continue
                buffer += os.read(self._master, 4096)
            except OSError:
                return  # the pty was closed
            while True:
                packet, buffer = self._take_packet(buffer)
                if packet is None:
                    break
                self.packets += 1
                for reply in self._handle(packet):
                    os.write(self._master, reply)

    @staticmethod
    def _take_packet(buffer: bytearray) -> tuple[bytes | None, bytearray]:
        start = buffer.find(b"\xff\xff\xfd\x00")
        if start < 0:
            return None, buffer[-3:]
        buffer = buffer[start:]
        if len(buffer) < 7:
            return None, buffer
        length = struct.unpack_from("<H", buffer, 5)[0]
        if len(buffer) < 7 + length:
            return None, buffer
        packet, rest = bytes(buffer[:7 + length]), buffer[7 + length:]
        if crc16(packet[:-2]) != struct.unpack_from("<H", packet, len(packet) - 2)[0]:
            return b"", rest  # a corrupt packet is dropped, as on the real bus (no answer)
        return packet, rest

    def _handle(self, packet: bytes) -> list[bytes]:
        if not packet:
            return []
        dxl_id = packet[4]
        body = _unstuff(packet[7:-2])
        inst, params = body[0], body[1:]
        with self._lock:
            now = time.monotonic()
            for servo in self._servos.values():
                self._advance(servo, now)
            if inst == _INST_SYNC_WRITE:
                address, size = struct.unpack_from("<HH", params)
                data = params[4:]
                for k in range(0, len(data) - size + 1, size + 1):
                    servo = self._servos.get(data[k])
                    if servo is not None and not servo.silent:
                        self._write(servo, address, data[k + 1:k + 1 + size])
                return []
            if inst == _INST_SYNC_READ:
                address, size = struct.unpack_from("<HH", params)
                replies = []
                for target in params[4:]:
                    servo = self._servos.get(target)
                    if servo is None or servo.silent or self._loses(target):
                        break  # the chain of answers stops at a silent servo (or a lost answer)
                    replies.append(_status(target, self._error(servo), bytes(servo.table[address:address + size])))
                return [b"".join(replies)] if replies else []
            servo = self._servos.get(dxl_id)
            if servo is None or servo.silent or dxl_id == _BROADCAST:
                return []
            replies = self._answer(servo, dxl_id, inst, params)
            return [] if replies and self._loses(dxl_id) else replies

    def _loses(self, dxl_id: int) -> bool:
        """Whether the status packet of ``dxl_id`` about to go out is lost (injected); under the lock."""
        if self._drop.get(dxl_id, 0) > 0:
            self._drop[dxl_id] -= 1
        elif not (self.status_loss and self._rng.random() < self.status_loss):
            return False
        self.lost += 1
        self.lost_at_s.append(time.time())
        return True

    def _answer(self, servo: _Servo, dxl_id: int, inst: int, params: bytes) -> list[bytes]:
        """The status packets of one instruction addressed to ``servo`` (under the lock)."""
        if inst == _INST_PING:
            return [_status(dxl_id, self._error(servo), bytes(servo.table[0:2]) + bytes([servo.table[6]]))]
        if inst == _INST_READ:
            address, size = struct.unpack_from("<HH", params)
            return [_status(dxl_id, self._error(servo), bytes(servo.table[address:address + size]))]
        if inst == _INST_WRITE:
            address = struct.unpack_from("<H", params)[0]
            if (servo.dies_at_torque_off and address == ADDR.torque_enable and params[2:3] == b"\x00"
                    and servo.table[ADDR.torque_enable]):
                servo.silent = True
                return []
            error = self._write(servo, address, params[2:])
            return [_status(dxl_id, error | self._error(servo))]
        if inst == _INST_REBOOT:
            servo.table[ADDR.hardware_error] = 0
            servo.table[ADDR.torque_enable] = 0
            return [_status(dxl_id, 0)]
        return [_status(dxl_id, _ERR_INSTRUCTION | self._error(servo))]

    @staticmethod
    def _error(servo: _Servo) -> int:
        return _ALERT if servo.table[ADDR.hardware_error] else 0

    def _write(self, servo: _Servo, address: int, data: bytes) -> int:
        torque_on = servo.table[ADDR.torque_enable] == 1
        if address < _EEPROM_END and torque_on:
            return _ERR_ACCESS  # EEPROM is locked while torque is on (the servo's rule)
        if address == ADDR.goal_position and len(data) == 4:
            goal = struct.unpack("<i", data)[0]
            low = struct.unpack_from("<I", servo.table, ADDR.min_position_limit)[0]
            high = struct.unpack_from("<I", servo.table, ADDR.max_position_limit)[0]
            if not low <= goal <= high:
                return _ERR_DATA_LIMIT  # rejected, as the real servo does
        if address in (ADDR.min_position_limit, ADDR.max_position_limit) and len(data) == 4 \
                and not 0 <= struct.unpack("<i", data)[0] < UNITS_PER_TURN:
            return _ERR_DATA_LIMIT  # the limits' range is one turn, 0 … 4095 (the real servo's rule)
        if address == ADDR.torque_enable and data[:1] == b"\x01" and servo.table[ADDR.hardware_error]:
            return _ERR_ACCESS  # a servo in a hardware-error state refuses torque until rebooted
        servo.table[address:address + len(data)] = data
        return 0

    def _advance(self, servo: _Servo, now: float) -> float:
        """Move the shaft toward the goal for the time since the last update; refresh present/moving."""
        dt = max(0.0, now - servo.updated)
        servo.updated = now
        goal = struct.unpack_from("<i", servo.table, ADDR.goal_position)[0]
        if servo.table[ADDR.torque_enable]:
            step = self._speed_units * dt
            servo.position += float(np.clip(goal - servo.position, -step, step))
        struct.pack_into("<i", servo.table, ADDR.present_position, int(round(servo.position)))
        servo.table[ADDR.moving] = int(servo.table[ADDR.torque_enable] == 1 and abs(goal - servo.position) > 0.5)
        return servo.position
