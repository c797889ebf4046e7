"""Calibrations: pan zero offsets by centring a marker (servo emulator + a synthetic camera), chessboard
intrinsics (views rendered with a known camera matrix), and writing results into the config."""

from __future__ import annotations

import math
import os

import cv2
import numpy as np
import pytest

from gazefg.errors import ConfigError, DeviceError
from gazefg.hw.calibration import calibrate_intrinsics, calibrate_pans, set_camera_key
from gazefg.hw.config import IntrinsicsConfig
from gazefg.hw.devices import Frame

pytestmark = pytest.mark.timeout(60)

FX, CX, W, H = 500.0, 320.0, 640, 480


class _BarCameras:
    """Cameras that see the marker as a bright vertical bar, where a pinhole camera with the emulated
    servo's true gaze (shaft angle − true offset) would image it."""

    names = ("left", "middle", "right")

    def __init__(self, bus, true_offsets, mounts, marker, missing=None):
        self.bus, self.true_offsets, self.mounts, self.marker = bus, np.asarray(true_offsets), mounts, marker
        self.missing = missing  # a camera whose frame never arrives

    def grab(self, timeout_s):
        gaze = self.bus.angles_rad((1, 2, 3)) - self.true_offsets
        frames = []
        for k, (mount, g) in enumerate(zip(self.mounts, gaze)):
            bearing = math.atan2(self.marker[1] - mount[1], self.marker[0] - mount[0])
            u = CX - FX * math.tan(bearing - g)
            image = np.zeros((H, W), np.uint8)
            column = np.arange(W)
            image[:, :] = (255 * np.clip(1.5 - np.abs(column - u), 0, 1)).astype(np.uint8)  # sub-pixel bar
            frames.append(None if k == self.missing else Frame(k, image, 0, 0.0))
        return frames

    def close(self):
        pass


def _bar_direction(k, image):
    """The bar's direction off the optical axis (the bar cameras' pinhole model)."""
    weights = image[0].astype(float)
    if not weights.sum():
        return None
    return math.atan2(CX - (weights * np.arange(image.shape[1])).sum() / weights.sum(), FX)


def test_pan_offsets_are_found_by_centring_the_marker(servo_bus):
    from gazefg.hw.dynamixel import DynamixelPans

    from .conftest import LATENCY_MS

    true_offsets = np.deg2rad([3.0, -2.0, 5.5])
    mounts = [(0.0, 0.075), (0.0, 0.0), (0.0, -0.075)]
    marker = (2.0, 0.0)
    pans = DynamixelPans(servo_bus.port, (1, 2, 3), latency_timer_ms=LATENCY_MS)
    try:
        offsets = calibrate_pans(pans, _BarCameras(servo_bus, true_offsets, mounts, marker), _bar_direction,
                                 mounts, marker)
        with pytest.raises(ConfigError, match=r"tolerance 0\.100° is below 2 servo units \(0\.176°\)"):
            calibrate_pans(pans, _BarCameras(servo_bus, true_offsets, mounts, marker), _bar_direction, mounts,
                           marker, tolerance_rad=np.deg2rad(0.1))
        # a camera without a frame is said to be one, not a camera that sees no marker
        with pytest.raises(DeviceError, match=r"camera middle: no frame within 2 s at pan .*; check its cable"):
            calibrate_pans(pans, _BarCameras(servo_bus, true_offsets, mounts, marker, missing=1), _bar_direction,
                           mounts, marker, timeout_s=2.0)
        with pytest.raises(DeviceError, match=r"camera left: no marker seen at pan .*; place it at \[2\.0, 0\.0\] m"):
            calibrate_pans(pans, _BarCameras(servo_bus, true_offsets, mounts, marker), lambda k, image: None, mounts,
                           marker, timeout_s=2.0)
    finally:
        pans.close()
    # The shaft stops on whole servo units (0.088°), off the marker by up to 2 of them; the residual the
    # camera sees is part of the offset, so it is recovered to the bar's sub-pixel centroid, well below a unit.
    np.testing.assert_allclose(np.rad2deg(offsets), np.rad2deg(true_offsets), atol=0.01)


def test_calibrate_pan_decodes_the_marker_in_rendered_frames_and_recovers_the_offsets(tmp_path, servo_bus, rosbridge):
    # The robot at the start of the paper's "prior off" course; its first QR code stands 2 m ahead, the
    # second (id 2) is in view of the left camera too — the marker id singles out the calibration one.
    from gazefg.hw.calibration import calibrate_pan_offsets
    from gazefg.hw.config import load_robot_config
    from gazefg.hw.emulators.cameras import BulletCameras

    from .conftest import closed_loop_config

    true_offsets_deg = np.array([3.0, -2.0, 1.5])
    config = load_robot_config(closed_loop_config(tmp_path, servo_bus, rosbridge, 640, 480))
    cameras = BulletCameras(config.scenario, servo_bus, rosbridge, true_offsets_rad=np.radians(true_offsets_deg),
                            resolution=[640, 480], distractors=0)
    offsets = calibrate_pan_offsets(config, (2.0, 0.0), marker_id=1, cameras=cameras)
    # the driver's resolution is one servo unit, 0.088°
    np.testing.assert_allclose(np.degrees(offsets), true_offsets_deg, atol=0.15)
    assert servo_bus.register(1, 64, 1) == 0  # torque released when the calibration closed the devices


def _chessboard_views(K, board=(9, 6), square=0.03, n=8):
    cell = 40
    rows, cols = board[1] + 1, board[0] + 1
    pattern = np.kron((np.indices((rows, cols)).sum(axis=0) % 2) * 255, np.ones((cell, cell))).astype(np.uint8)
    pattern = cv2.copyMakeBorder(pattern, cell, cell, cell, cell, cv2.BORDER_CONSTANT, value=255)
    # board-image pixel → board metres: corner (i, j) of the squares sits at pixel cell·(1 + j, 1 + i)
    src = np.float32([[cell, cell], [cell * (cols + 1), cell], [cell * (cols + 1), cell * (rows + 1)],
                      [cell, cell * (rows + 1)]])
    metres = np.float32([[0, 0, 0], [cols * square, 0, 0], [cols * square, rows * square, 0], [0, rows * square, 0]])
    # the inner corners start one square in: shift so the pattern's (0, 0) inner corner is at metres (0, 0)
    metres -= np.float32([square, square, 0])
    rng = np.random.default_rng(1)
    views = []
    for _ in range(n):
        rvec = rng.uniform(-0.35, 0.35, 3)
        tvec = np.array([rng.uniform(-0.1, 0.05), rng.uniform(-0.1, 0.05), rng.uniform(0.55, 0.8)])
        dst, _ = cv2.projectPoints(metres, rvec, tvec, K, None)
        warp = cv2.getPerspectiveTransform(src, dst.reshape(-1, 2).astype(np.float32))
        views.append(cv2.warpPerspective(pattern, warp, (W, H), borderValue=128))
    return views


def test_intrinsics_from_chessboard_views_recover_the_camera_matrix():
    K = np.array([[FX, 0, CX], [0, FX, 240.0], [0, 0, 1]])
    intrinsics, rms = calibrate_intrinsics(_chessboard_views(K), (9, 6), 0.03)
    assert rms < 0.5
    assert intrinsics["fx"] == pytest.approx(FX, rel=0.02) and intrinsics["fy"] == pytest.approx(FX, rel=0.02)
    assert intrinsics["cx"] == pytest.approx(CX, abs=5) and intrinsics["cy"] == pytest.approx(240.0, abs=5)
    assert (intrinsics["width"], intrinsics["height"]) == (W, H)


def test_too_few_chessboard_views_is_an_error():
    with pytest.raises(ConfigError, match=r"found in 0 of 2 images; at least 3"):
        calibrate_intrinsics([np.zeros((H, W), np.uint8)] * 2, (9, 6), 0.03)


def test_calibration_results_are_written_into_the_right_camera_table(tmp_path, servo_bus, rosbridge):
    from gazefg.hw.config import load_robot_config

    from .conftest import write_config

    config = write_config(tmp_path, servo_bus, rosbridge)
    set_camera_key(config, 1, "pan_offset_deg", "2.5")
    set_camera_key(config, 1, "pan_offset_deg", "-1.25")  # replaced, not added twice
    set_camera_key(config, 2, "intrinsics",
                   "{ fx = 510.0, fy = 511.0, cx = 320.0, cy = 240.0, dist = [0.1, 0.0, 0.0, 0.0, 0.0] }")
    loaded = load_robot_config(config)
    assert [round(math.degrees(c.pan_offset_rad), 3) for c in loaded.cameras] == [0.0, -1.25, 0.0]
    assert loaded.cameras[2].intrinsics == IntrinsicsConfig(510.0, 511.0, 320.0, 240.0, [0.1, 0.0, 0.0, 0.0, 0.0])
    assert config.read_text().count("pan_offset_deg") == 1


def test_all_pan_offsets_are_written_in_one_replacement(tmp_path, servo_bus, rosbridge):
    """calibrate-pan's three offsets go into the file at once (an interrupt cannot leave some
    cameras changed); a camera the file does not have changes nothing."""
    from gazefg.hw.calibration import set_camera_keys
    from gazefg.hw.config import load_robot_config

    from .conftest import write_config

    config = write_config(tmp_path, servo_bus, rosbridge)
    set_camera_keys(config, "pan_offset_deg", {0: "1.5", 1: "-2.0", 2: "0.25"})
    assert [round(math.degrees(c.pan_offset_rad), 3) for c in load_robot_config(config).cameras] == [1.5, -2.0, 0.25]
    before = config.read_text()
    with pytest.raises(ConfigError, match="has 3 \\[\\[camera\\]\\] tables, no camera 4"):
        set_camera_keys(config, "pan_offset_deg", {0: "9.0", 3: "9.0"})
    assert config.read_text() == before


def test_camera_headers_with_comments_are_counted_and_the_file_is_replaced_whole(tmp_path, servo_bus, rosbridge):
    from gazefg.hw.config import load_robot_config

    from .conftest import write_config

    config = write_config(tmp_path, servo_bus, rosbridge)
    text = config.read_text()
    for name, header in (("left", "[[camera]]  # left"), ("middle", "[[ camera ]] # the middle one"),
                         ("right", "[[camera]]\t# right")):
        text = text.replace(f'[[camera]]\nname = "{name}"', f'{header}\nname = "{name}"')
    config.write_text(text)
    with open(config) as before:
        set_camera_key(config, 1, "pan_offset_deg", "2.5")
        # written next to it and renamed over it (an interrupted write leaves the old file whole), not
        # rewritten in place: a reader that opened the old file still reads all of it
        assert os.fstat(before.fileno()).st_ino != config.stat().st_ino and before.read() == text
    assert sorted(p.name for p in tmp_path.glob("robot.toml*")) == ["robot.toml"]
    set_camera_key(config, 2, "pan_offset_deg", "-1.0")
    loaded = load_robot_config(config)
    assert [round(math.degrees(c.pan_offset_rad), 3) for c in loaded.cameras] == [0.0, 2.5, -1.0]
    assert "[[ camera ]] # the middle one\npan_offset_deg = 2.5\n" in config.read_text()
    with pytest.raises(ConfigError, match=r"robot.toml: has 3 \[\[camera\]\] tables, no camera 4"):
        set_camera_key(config, 3, "pan_offset_deg", "0.0")


@pytest.mark.parametrize("options, message", [
    (["--square-m", "0"], "--square-m: must be a number > 0 (the side of a square, m), got 0"),
    (["--square-m=-0.02"], "--square-m: must be a number > 0 (the side of a square, m), got -0.02"),
    (["--square-m", "nan"], "--square-m: must be a number > 0 (the side of a square, m), got nan"),
    (["--board", "9by6"], "--board: must look like 9x6 (inner corners per row x column, each at least 3), got '9by6'"),
    (["--board", "9x1"], "--board: must look like 9x6 (inner corners per row x column, each at least 3), got '9x1'"),
])
def test_calibrate_camera_options_are_checked_naming_the_option(tmp_path, servo_bus, rosbridge, capsys, options,
                                                                message):
    from gazefg.cli import main

    from .conftest import write_config

    config = write_config(tmp_path, servo_bus, rosbridge)
    cv2.imwrite(str(tmp_path / "view.png"), np.zeros((H, W), np.uint8))
    assert main(["calibrate-camera", str(config), "--camera", "left", "--images", str(tmp_path / "*.png"),
                 *options]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [f"gazefg: error: {message}"]


def test_calibrate_camera_names_the_files_that_do_not_read(tmp_path, servo_bus, rosbridge, capsys):
    from gazefg.cli import main

    from .conftest import write_config

    config = write_config(tmp_path, servo_bus, rosbridge)
    views = tmp_path / "views"
    views.mkdir()
    for i, view in enumerate(_chessboard_views(np.array([[FX, 0, CX], [0, FX, 240.0], [0, 0, 1]]))):
        cv2.imwrite(str(views / f"left_{i:02d}.png"), view)
    (views / "left_98.png").write_text("not an image")
    (views / "left_99.png").write_bytes(b"")
    command = ["calibrate-camera", str(config), "--camera", "left", "--images", str(views / "left_*.png"),
               "--square-m", "0.03"]
    assert main(command) == 0
    captured = capsys.readouterr()
    assert captured.err.strip().splitlines() == [
        f"gazefg: warning: 2 of {len(list(views.iterdir()))} files do not read as images, left out: "
        f"{views / 'left_98.png'}, {views / 'left_99.png'}"]
    assert "left: intrinsics = { fx = " in captured.out
    # none that reads: an error naming them
    command[command.index("--images") + 1] = str(views / "left_9*.png")
    assert main(command) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f"gazefg: error: --images: none of the 2 files matching '{views / 'left_9*.png'}' reads as an image: "
        f"{views / 'left_98.png'}, {views / 'left_99.png'}"]
    command[command.index("--images") + 1] = str(views / "right_*.png")
    assert main(command) == 2
    assert capsys.readouterr().err.strip() == f"gazefg: error: --images: no files match '{views / 'right_*.png'}'"


@pytest.mark.slow
def test_sigterm_stops_calibrate_pan_with_the_pans_released(tmp_path, rosbridge):
    """``gazefg calibrate-pan`` in a subprocess, its servos so slow that it is still waiting for them
    to settle: SIGTERM ends it with exit 143, every pan's torque off and nothing written."""
    import signal
    import subprocess
    import sys
    import time

    from gazefg.hw.emulators.dynamixel import DynamixelEmulator

    from .conftest import _camera_tables, write_config

    with DynamixelEmulator(ids=(1, 2, 3), speed_rad_s=0.02) as slow_bus:
        config = write_config(tmp_path, slow_bus, rosbridge, perception='marker = "qr"',
                              camera_extra=_camera_tables(64, 48))
        before = config.read_text()
        process = subprocess.Popen([sys.executable, "-m", "gazefg.cli", "calibrate-pan", str(config), "--marker", "2",
                                    "0.5", "--write"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 30.0
            while slow_bus.register(1, 64, 1) == 0 and time.monotonic() < deadline and process.poll() is None:
                time.sleep(0.005)  # until the pans are opened (torque on)
            process.send_signal(signal.SIGTERM)
            _, err = process.communicate(timeout=20)
        finally:
            process.kill()
        assert process.returncode == 143, err
        assert "calibrate-pan terminated (SIGTERM); pans released" in err
        assert [slow_bus.register(i, 64, 1) for i in (1, 2, 3)] == [0, 0, 0]
        assert config.read_text() == before
