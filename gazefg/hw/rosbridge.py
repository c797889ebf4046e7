"""The base: a ROS 2 differential drive (TurtleBot 3) through rosbridge, with roslibpy's asyncio
transport.

Publishes ``cmd_vel`` (``geometry_msgs/msg/Twist``, or ``TwistStamped`` as current TurtleBot 3
configs expect), subscribes to ``odom`` (``nav_msgs/msg/Odometry``). Every command is a lease: a
watchdog thread sends zero velocity when a lease runs out without a new command (the loop missed its
deadline, hung, or died). While the link is down nothing is published — roslibpy would otherwise
queue the commands and deliver them, stale, on reconnection — and roslibpy reconnects with
exponential backoff.
"""

from __future__ import annotations

import math
import threading
import time

from ..errors import DeviceError
from ..types import Control
from .devices import OdomSample

__all__ = ["RosbridgeBase", "yaw_of"]


def yaw_of(q: dict) -> float:
    """Heading (rad) of a ROS quaternion ``{x, y, z, w}`` about z."""
    return math.atan2(2.0 * (q["w"] * q["z"] + q["x"] * q["y"]), 1.0 - 2.0 * (q["y"] ** 2 + q["z"] ** 2))


class RosbridgeBase:
    """A base behind a rosbridge websocket.

    Args:
        host, port: the rosbridge server (``rosbridge_server``'s default port is 9090).
        cmd_vel_topic, odom_topic: topic names.
        stamped: publish ``TwistStamped`` (else ``Twist``).
        connect_timeout_s: how long to wait for the first connection.
        reconnect_initial_s, reconnect_max_s: backoff of reconnection attempts after a loss, s.
    """

    def __init__(self, host: str = "localhost", port: int = 9090, cmd_vel_topic: str = "/cmd_vel",
                 odom_topic: str = "/odom", stamped: bool = True, connect_timeout_s: float = 5.0,
                 reconnect_initial_s: float = 0.5, reconnect_max_s: float = 5.0):
        import roslibpy  # the [hw] extra
        from roslibpy.comm.comm_asyncio import AsyncioRosBridgeClientFactory

        self.address = f"ws://{host}:{port}"
        self.stamped = bool(stamped)
        # Class-level settings of roslibpy's asyncio factory: its backoff between reconnection attempts.
        AsyncioRosBridgeClientFactory.set_initial_delay(reconnect_initial_s)
        AsyncioRosBridgeClientFactory.set_max_delay(reconnect_max_s)
        self._ros = roslibpy.Ros(host=host, port=int(port), transport="asyncio")
        try:
            self._ros.run(timeout=connect_timeout_s)
        except Exception:
            self._give_up()
            raise DeviceError(f"base: no rosbridge answering at {self.address} within {connect_timeout_s:g} s; "
                              "is rosbridge_server running and the address right?") from None
        kind = "geometry_msgs/msg/TwistStamped" if self.stamped else "geometry_msgs/msg/Twist"
        self._cmd = roslibpy.Topic(self._ros, cmd_vel_topic, kind)
        self._odom_topic = roslibpy.Topic(self._ros, odom_topic, "nav_msgs/msg/Odometry")
        self._odom: OdomSample | None = None
        self._odom_topic.subscribe(self._on_odom)
        self._lock = threading.Condition()
        self._lease_until = 0.0
        self._moving = False
        self._closed = False
        self.watchdog_stops = 0  # leases that ran out (the loop was late)
        self.dropped_commands = 0  # commands not sent because the link was down
        self._watchdog = threading.Thread(target=self._watch, name="base-watchdog", daemon=True)
        self._watchdog.start()

    # --- the Base protocol -------------------------------------------------------------------------
    @property
    def connected(self) -> bool:
        return bool(self._ros.is_connected)

    def drive(self, control: Control, until_s: float) -> None:
        with self._lock:
            self._lease_until = float(until_s)
            self._moving = control.v != 0.0 or control.omega != 0.0
            self._publish(control)
            self._lock.notify()

    def stop(self) -> None:
        with self._lock:
            self._moving = False
            self._publish(Control(0.0, 0.0))

    def odometry(self) -> OdomSample | None:
        return self._odom

    def close(self) -> None:
        with self._lock:
            self._closed = True
            self._lock.notify()
        try:
            self.stop()
            if self.connected:
                time.sleep(0.05)  # the zero command is queued on roslibpy's loop: let it go out first
                self._ros.close()
        finally:
            self._give_up()
            self._watchdog.join(timeout=1.0)

    # --- internals ---------------------------------------------------------------------------------
    def _publish(self, control: Control) -> None:
        import roslibpy

        if not self.connected:
            self.dropped_commands += 1
            return
        twist = {"linear": {"x": float(control.v), "y": 0.0, "z": 0.0},
                 "angular": {"x": 0.0, "y": 0.0, "z": float(control.omega)}}
        if self.stamped:
            now = time.time()
            header = {"stamp": {"sec": int(now), "nanosec": int((now % 1.0) * 1e9)}, "frame_id": "base_link"}
            message = {"header": header, "twist": twist}
        else:
            message = twist
        self._cmd.publish(roslibpy.Message(message))

    def _on_odom(self, message: dict) -> None:
        pose = message["pose"]["pose"]
        position = pose["position"]
        self._odom = OdomSample((float(position["x"]), float(position["y"]), yaw_of(pose["orientation"])),
                                time.monotonic())

    def _watch(self) -> None:
        with self._lock:
            while not self._closed:
                if self._moving and time.monotonic() >= self._lease_until:
                    self.watchdog_stops += 1
                    self._moving = False
                    self._publish(Control(0.0, 0.0))
                timeout = max(0.0, self._lease_until - time.monotonic()) if self._moving else None
                self._lock.wait(timeout)

    def _give_up(self) -> None:
        # roslibpy has no public way to cancel reconnection attempts of a link that is down; without
        # this a closed base would keep reconnecting (and re-subscribing) in the background.
        self._ros.factory._stop = True
