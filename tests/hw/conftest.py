"""Fixtures of the hardware tests: the device emulators (started by the tests themselves, on a pty
and an OS-chosen port) and robot configs that point at them."""

from __future__ import annotations

import textwrap
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("dynamixel_sdk")
pytest.importorskip("roslibpy")

from gazefg.hw.emulators.dynamixel import DynamixelEmulator  # noqa: E402
from gazefg.hw.emulators.rosbridge import FakeRosbridge  # noqa: E402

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
                 extra: str = "", servos_extra: str = "", devices: list[str] | None = None, dt: float = 0.25) -> Path:
    """A robot config for the emulators: OpenCV image-sequence cameras unless ``cameras`` says otherwise."""
    (folder / "course.toml").write_text(SCENARIO)
    devices = devices or image_sequences(folder)
    cams = cameras or 'backend = "opencv"\ntimeout_s = 0.5\nmax_consecutive_failures = 3'
    camera_tables = "\n".join(
        f'[[camera]]\nname = "{name}"\ndevice = "{device}"\nservo_id = {k + 1}\n'
        for k, (name, device) in enumerate(zip(("left", "middle", "right"), devices)))
    text = textwrap.dedent(f"""\
        scenario = "course.toml"
        steps = 12
        dt = {dt}
        {extra}
        [navigator]
        speed = 0.2

        [perception]
        detector = "none"

        [cameras]
        {cams}

        [servos]
        port = "{bus.port}"
        settle_timeout_s = 0.2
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
