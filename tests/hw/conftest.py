"""Fixtures of the hardware tests: the device emulators (started by the tests themselves, on a pty
and an OS-chosen port) and robot configs that point at them — with image-sequence cameras, or with
the pybullet-rendered ``emulated`` cameras on the paper's "prior off" course (closed loop)."""

from __future__ import annotations

import textwrap
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("dynamixel_sdk")
pytest.importorskip("roslibpy")

from gazefg.hw.emulators.dynamixel import LATENCY_TIMER_MS, DynamixelEmulator  # noqa: E402
from gazefg.hw.emulators.cameras import bullet_intrinsics  # noqa: E402
from gazefg.hw.emulators.rosbridge import FakeRosbridge  # noqa: E402
from gazefg.sim.bullet import robot_rig  # noqa: E402

SCENARIO = """\
name = "short"
start = { x = 0.0, y = 0.0, heading_deg = 0.0 }
[[landmark]]
true = [1.0, 0.0]
prior_mean = [1.0, 0.1]
prior_var = 0.05
marker_id = 1
[[landmark]]
true = [2.0, 0.5]
prior_mean = [2.0, 0.4]
prior_var = 0.05
marker_id = 2
"""


#: ``[servos] latency_timer_ms`` of the tests (the emulated bus answers from a thread of the test
#: process: see :data:`~gazefg.hw.emulators.dynamixel.LATENCY_TIMER_MS`).
LATENCY_MS = LATENCY_TIMER_MS


@pytest.fixture
def servo_bus():
    with DynamixelEmulator(ids=(1, 2, 3), speed_rad_s=6.0) as bus:
        yield bus


@pytest.fixture
def rosbridge():
    with FakeRosbridge(tick_hz=50.0, odom_hz=20.0) as fake:
        yield fake


def image_sequences(folder: Path, counts=(40, 40, 40), size=(64, 48)) -> list[str]:
    """Grey PNG sequences, one per camera, ``counts`` frames each; their ``%03d`` patterns."""
    patterns = []
    for k, n in enumerate(counts):
        for i in range(n):
            cv2.imwrite(str(folder / f"cam{k}_{i:03d}.png"), np.full(size[::-1], 40 * k + i, np.uint8))
        patterns.append(str(folder / f"cam{k}_%03d.png"))
    return patterns


def write_config(folder: Path, bus: DynamixelEmulator, fake: FakeRosbridge, cameras: str | None = None,
                 extra: str = "", servos_extra: str = "", devices: list[str] | None = None, dt: float = 0.25,
                 scenario: str = SCENARIO, perception: str = 'detector = "none"',
                 camera_extra: tuple[str, str, str] = ("", "", ""), navigator: str = "speed = 0.2") -> Path:
    """A robot config for the emulators: OpenCV image-sequence cameras unless ``cameras`` says otherwise;
    ``camera_extra`` adds lines to each ``[[camera]]`` table."""
    (folder / "course.toml").write_text(scenario)
    devices = devices or image_sequences(folder)
    cams = cameras or 'backend = "opencv"\ntimeout_s = 0.5\nmax_consecutive_failures = 3'
    camera_tables = "\n".join(
        f'[[camera]]\nname = "{name}"\ndevice = "{device}"\nservo_id = {k + 1}\n{more}\n'
        for k, (name, device, more) in enumerate(zip(("left", "middle", "right"), devices, camera_extra)))
    text = textwrap.dedent(f"""\
        scenario = "course.toml"
        steps = 12
        dt = {dt}
        {extra}
        [navigator]
        {navigator}

        [perception]
        {perception}

        [cameras]
        {cams}

        [servos]
        port = "{bus.port}"
        settle_timeout_s = 0.2
        latency_timer_ms = {LATENCY_MS}
        {servos_extra}

        [base]
        host = "127.0.0.1"
        port = {fake.port}
        reconnect_timeout_s = 2.0
        odom_timeout_s = 0.3

        [log]
        dir = "runs"
        """) + camera_tables
    path = folder / "robot.toml"
    path.write_text(text)
    return path


PRIOR_OFF = (Path(__file__).parents[2] / "studies/scenarios/prior-off.toml").read_text()
MOUNTS = robot_rig().camera_offsets.tolist()  # the pybullet robot's cameras, [x, y] m (0.15 m baseline)
TRUE_OFFSETS_DEG = (1.5, -1.0, 2.0)  # the servos' shaft angle at zero gaze, as calibrate-pan would find


def _camera_tables(width: int, height: int) -> tuple[str, ...]:
    intr = bullet_intrinsics(width, height)
    table = ", ".join(f"{k} = {v}" for k, v in intr.items())
    # range_m: how far the policy expects a 0.30 m QR code to decode in such small frames
    return tuple(f"mount_m = {m}\npan_offset_deg = {o}\nrange_m = 2.0\nintrinsics = {{ {table} }}"
                 for m, o in zip(MOUNTS, TRUE_OFFSETS_DEG))


def closed_loop_config(tmp_path, bus, fake, width: int = 320, height: int = 240, dt: float = 0.25,
                       speed: float = 0.3, extra: str = "", navigator: str = ""):
    """A robot config for the emulators and :class:`BulletCameras` of ``width``×``height`` px, period
    ``dt`` (s) and navigator ``speed`` (m/s); ``extra`` adds top-level keys (``mission = [1]``) or
    tables before ``[navigator]``, ``navigator`` more ``[navigator]`` keys."""
    return write_config(tmp_path, bus, fake, cameras='backend = "emulated"\ntimeout_s = 0.5', devices=["0", "1", "2"],
                        scenario=PRIOR_OFF, navigator=f"speed = {speed}\n{navigator}",
                        camera_extra=_camera_tables(width, height),
                        perception='marker = "qr"\nmarker_size_m = 0.30\nbearing_sigma_deg = 0.1', dt=dt,
                        extra=extra)
