"""A fake rosbridge server with a simulated differential-drive base behind it.

It speaks the rosbridge v2 JSON protocol (advertise, publish, subscribe, unsubscribe) on a websocket
at 127.0.0.1 on a port the OS picks. ``cmd_vel`` (``geometry_msgs/msg/Twist`` or ``TwistStamped``)
drives a unicycle whose true pose integrates the commanded velocity plus noise; ``odom``
(``nav_msgs/msg/Odometry``) reports the wheel-odometry pose, which drifts from the truth by a small
per-tick error. Like a safe base driver (ros2_control's ``diff_drive_controller`` with its
``cmd_vel_timeout``), it stops by itself when no ``cmd_vel`` has come for ``cmd_timeout_s``.
Faults: :meth:`drop_clients` cuts every connection, ``available = False`` refuses new ones (the
bridge is down), ``odom_paused = True`` stops odometry while the link stays up, and ``delay_prob``
delays a random fraction of the messages in either direction by ``delay_s`` (a congested Wi-Fi
link: as on a TCP stream, a delayed message holds back those behind it — each message arrives at
its own due time or right after the one before it, whichever is later, so delays overlap instead of
adding up: a link that delays messages by ``delay_s`` is never silent for much longer than that).
"""

from __future__ import annotations

import asyncio
import json
import math
import threading
import time
from dataclasses import dataclass
from http import HTTPStatus

import numpy as np

__all__ = ["FakeRosbridge", "ReceivedCommand"]


@dataclass(frozen=True)
class ReceivedCommand:
    """A ``cmd_vel`` the base received: monotonic arrival time, s; (v, ω), m/s and rad/s; whether it
    was a ``TwistStamped``, and then ``age_s``, its arrival time minus its header stamp (how old it
    was when it came: a command queued during an outage arrives seconds old), s."""

    received_s: float
    v: float
    omega: float
    stamped: bool
    age_s: float | None = None


def _yaw_quaternion(theta: float) -> dict:
    return {"x": 0.0, "y": 0.0, "z": math.sin(theta / 2), "w": math.cos(theta / 2)}


class FakeRosbridge:
    """rosbridge + a TurtleBot-like base, for tests.

    Args:
        start_pose: true (and odometry) pose at the start, (x, y, θ), m and rad.
        tick_hz: integration rate of the base, Hz.
        odom_hz: publication rate of ``odom``, Hz.
        velocity_noise: standard deviations of the executed (v, ω) around the command, per tick.
        odom_noise: standard deviations of the odometry's (v, ω) around the executed ones, per tick.
        seed: seed of the noise.
        cmd_vel_topic, odom_topic: topic names.
        cmd_timeout_s: the base stops when no ``cmd_vel`` came for this long, s; ``None``: it keeps its
            last command forever (an unsafe base).
        delay_prob, delay_s: each message, sent or received, is held up by ``delay_s`` (s) with this
            probability (drawn from a generator seeded with ``seed``), holding back the ones behind it.

    Attributes:
        port: the port it listens on (127.0.0.1).
        tick_hz: the integration rate of the base, Hz (a timeout stops it at the first tick after it).
        commands: every ``cmd_vel`` received, in order.
        timeouts: how often the base stopped on its command timeout.
        delayed: messages delayed so far (injected).
    """

    def __init__(self, start_pose=(0.0, 0.0, 0.0), tick_hz: float = 50.0, odom_hz: float = 20.0,
                 velocity_noise=(0.0, 0.0), odom_noise=(0.0, 0.0), seed: int = 0,
                 cmd_vel_topic: str = "/cmd_vel", odom_topic: str = "/odom", cmd_timeout_s: float | None = 0.5,
                 delay_prob: float = 0.0, delay_s: float = 0.3):
        self._lock = threading.Lock()
        self._true = np.array(start_pose, dtype=float)
        self._odom = np.array(start_pose, dtype=float)
        self._command = (0.0, 0.0)
        self._command_s = time.monotonic()
        self.cmd_timeout_s = cmd_timeout_s
        self.timeouts = 0
        self.tick_hz = float(tick_hz)
        self._tick_s, self._odom_every = 1.0 / tick_hz, max(1, round(tick_hz / odom_hz))
        self._velocity_noise, self._odom_noise = np.asarray(velocity_noise), np.asarray(odom_noise)
        self._rng = np.random.default_rng(seed)
        self.cmd_vel_topic, self.odom_topic = cmd_vel_topic, odom_topic
        self.commands: list[ReceivedCommand] = []
        self.available = True
        self.odom_paused = False
        self.delay_prob, self.delay_s = float(delay_prob), float(delay_s)
        self._delay_rng = np.random.default_rng([seed, 1])
        self.delayed = 0
        self._outboxes: dict[object, asyncio.Queue] = {}
        self._subscribers: dict[object, str] = {}  # connection → subscription id of odom
        self._connections: set = set()
        self._loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fake-rosbridge", daemon=True)
        self.port = 0

    # --- lifecycle -----------------------------------------------------------------------------
    def start(self) -> FakeRosbridge:
        self._thread.start()
        if not self._ready.wait(10.0):
            raise RuntimeError("fake rosbridge did not start")
        return self

    def close(self) -> None:
        if self._loop.is_running():
            self._loop.call_soon_threadsafe(self._stop.set)
            self._thread.join(timeout=5.0)

    def __enter__(self) -> FakeRosbridge:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # --- state for tests and the camera emulator -----------------------------------------------
    def true_pose(self) -> np.ndarray:
        """The base's true pose (x, y, θ), world frame, m and rad."""
        with self._lock:
            return self._true.copy()

    def odom_pose(self) -> np.ndarray:
        with self._lock:
            return self._odom.copy()

    @property
    def clients(self) -> int:
        return len(self._connections)

    def drop_clients(self) -> None:
        """Cut every client connection (the network drops); clients may reconnect."""
        for connection in list(self._connections):
            self._loop.call_soon_threadsafe(lambda c=connection: asyncio.ensure_future(c.close()))

    # --- the server ------------------------------------------------------------------------------
    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        try:
            self._loop.run_until_complete(self._main())
        finally:  # as asyncio.run ends: what is still in flight (a client's handshake) is cancelled first
            pending = asyncio.all_tasks(self._loop)
            for task in pending:
                task.cancel()
            self._loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
            self._loop.close()

    async def _main(self) -> None:
        from websockets.asyncio.server import serve

        self._stop = asyncio.Event()

        def gate(connection, request):
            if not self.available:
                return connection.respond(HTTPStatus.SERVICE_UNAVAILABLE, "rosbridge is down\n")
            return None

        async with serve(self._client, "127.0.0.1", 0, process_request=gate) as server:
            self.port = server.sockets[0].getsockname()[1]
            self._ready.set()
            ticker = asyncio.ensure_future(self._tick())
            await self._stop.wait()
            ticker.cancel()

    def _due(self) -> float:
        """When a message sent or received now is due (monotonic, s): now, or ``delay_s`` later when a
        delay is injected."""
        if self.delay_prob and self._delay_rng.random() < self.delay_prob:
            self.delayed += 1
            return time.monotonic() + self.delay_s
        return time.monotonic()

    @staticmethod
    async def _until(due: float) -> None:
        await asyncio.sleep(max(0.0, due - time.monotonic()))

    async def _client(self, connection) -> None:
        self._connections.add(connection)
        outbox: asyncio.Queue = asyncio.Queue()
        self._outboxes[connection] = outbox
        inbox: asyncio.Queue = asyncio.Queue()
        sender = asyncio.ensure_future(self._sender(connection, outbox))
        receiver = asyncio.ensure_future(self._receiver(connection, inbox))
        try:
            async for raw in connection:
                inbox.put_nowait((self._due(), raw))
        except Exception:  # a dropped connection ends the handler like a closed one
            pass
        finally:
            # What came before the connection ended is still acted on, in order (a client's last zero
            # command, sent just before it closes); nothing more can be sent to it.
            sender.cancel()
            inbox.put_nowait(None)
            try:
                await receiver
            finally:
                self._connections.discard(connection)
                self._subscribers.pop(connection, None)
                self._outboxes.pop(connection, None)

    async def _receiver(self, connection, inbox: asyncio.Queue) -> None:
        """Act on ``connection``'s messages in order, each at its due time (a late one holds back
        those behind it), until ``None`` (the connection ended); a message that is not rosbridge JSON
        ends the connection."""
        while (item := await inbox.get()) is not None:
            due, raw = item
            await self._until(due)
            try:
                self._on_message(connection, json.loads(raw))
            except Exception:
                await connection.close()
                return

    async def _sender(self, connection, outbox: asyncio.Queue) -> None:
        """Send ``connection``'s messages in order, each at its due time."""
        while True:
            due, frame = await outbox.get()
            await self._until(due)
            await self._send(connection, frame)

    def _on_message(self, connection, message: dict) -> None:
        op, topic = message.get("op"), message.get("topic")
        if op == "subscribe" and topic == self.odom_topic:
            self._subscribers[connection] = message.get("id", "")
        elif op == "unsubscribe" and topic == self.odom_topic:
            self._subscribers.pop(connection, None)
        elif op == "publish" and topic == self.cmd_vel_topic:
            msg = message.get("msg", {})
            twist = msg.get("twist", msg)  # TwistStamped wraps the Twist
            v, omega = float(twist["linear"]["x"]), float(twist["angular"]["z"])
            stamp = msg.get("header", {}).get("stamp")
            age = None if stamp is None else time.time() - (stamp["sec"] + 1e-9 * stamp["nanosec"])
            with self._lock:
                self._command, self._command_s = (v, omega), time.monotonic()
                self.commands.append(ReceivedCommand(self._command_s, v, omega, stamp is not None, age))

    async def _tick(self) -> None:
        k = 0
        next_tick = time.monotonic()
        while True:
            next_tick += self._tick_s
            await asyncio.sleep(max(0.0, next_tick - time.monotonic()))
            with self._lock:
                if (self.cmd_timeout_s is not None and self._command != (0.0, 0.0)
                        and time.monotonic() - self._command_s > self.cmd_timeout_s):
                    self._command = (0.0, 0.0)
                    self.timeouts += 1
                v, omega = np.array(self._command) + self._velocity_noise * self._rng.standard_normal(2)
                ov, oomega = np.array([v, omega]) + self._odom_noise * self._rng.standard_normal(2)
                for pose, (lin, ang) in ((self._true, (v, omega)), (self._odom, (ov, oomega))):
                    pose[0] += lin * self._tick_s * math.cos(pose[2])
                    pose[1] += lin * self._tick_s * math.sin(pose[2])
                    pose[2] = (pose[2] + ang * self._tick_s + math.pi) % (2 * math.pi) - math.pi
                odom, twist = self._odom.copy(), (ov, oomega)
            k += 1
            if k % self._odom_every == 0 and not self.odom_paused:
                self._publish_odom(odom, twist)

    def _publish_odom(self, pose: np.ndarray, twist: tuple[float, float]) -> None:
        now = time.time()
        msg = {
            "header": {"stamp": {"sec": int(now), "nanosec": int((now % 1) * 1e9)}, "frame_id": "odom"},
            "child_frame_id": "base_footprint",
            "pose": {"pose": {"position": {"x": pose[0], "y": pose[1], "z": 0.0},
                              "orientation": _yaw_quaternion(pose[2])}, "covariance": [0.0] * 36},
            "twist": {"twist": {"linear": {"x": twist[0], "y": 0.0, "z": 0.0},
                                "angular": {"x": 0.0, "y": 0.0, "z": twist[1]}}, "covariance": [0.0] * 36},
        }
        for connection, sub_id in list(self._subscribers.items()):
            frame = json.dumps({"op": "publish", "id": sub_id, "topic": self.odom_topic, "msg": msg})
            outbox = self._outboxes.get(connection)
            if outbox is not None:
                outbox.put_nowait((self._due(), frame))

    @staticmethod
    async def _send(connection, frame: str) -> None:
        try:
            await connection.send(frame)
        except Exception:  # the client went away between the tick and the send
            pass
