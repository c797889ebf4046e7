"""The robot without hardware: ``gazefg robot --example`` writes a config and its course that pass
``--check``; ``gazefg robot --emulate`` runs the whole stack — drivers, wire protocols, detection,
estimator, policy, log — against the emulators; the emulated cameras deliver the frames the config's
calibration describes; and a camera whose frames have another size is refused at start-up."""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib

import numpy as np
import pytest

from gazefg.cli import main
from gazefg.hw.config import EXAMPLE, load_robot_config
from gazefg.hw.emulators.cameras import BulletCameras, bullet_intrinsics
from gazefg.hw.mcaplog import read_log
from gazefg.hw.setup import make_detector
from gazefg.models import to_robot_frame
from gazefg.rig import Camera, Rig
from gazefg.scenario import load_scenario

from .conftest import image_sequences, write_config

from conftest import ROOT

pytestmark = pytest.mark.timeout(300)


def test_the_example_is_a_config_and_its_course_that_pass_check(tmp_path, capsys):
    folder = tmp_path / "myrobot"
    assert main(["robot", "--example", str(folder)]) == 0
    assert sorted(p.name for p in folder.iterdir()) == ["course.toml", "robot.toml"]
    assert (folder / "robot.toml").read_text() == EXAMPLE
    capsys.readouterr()
    assert main(["robot", str(folder / "robot.toml"), "--check"]) == 0
    assert re.fullmatch(r".*robot\.toml: ok \(3 cameras, 4 landmarks, genicam cameras, servos on /dev/ttyUSB0, "
                        r"base at ws://localhost:9090\)\n", capsys.readouterr().out)
    config = load_robot_config(folder / "robot.toml")
    assert config.scenario.marker_ids == (1, 2, 3, 4) and [c.name for c in config.cameras] == ["left", "middle", "right"]
    # the course is the paper's "prior off", with marker ids
    paper = load_scenario(ROOT / "studies" / "scenarios" / "prior-off.toml")
    np.testing.assert_array_equal(config.scenario.landmarks, paper.landmarks)
    np.testing.assert_array_equal(config.scenario.prior_covs, paper.prior_covs)

    # never overwritten: a second --example into the same folder is refused, the files untouched
    (folder / "robot.toml").write_text(EXAMPLE + "# edited\n")
    assert main(["robot", "--example", str(folder)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--example: " in err and "already exist; give another folder" in err
    assert (folder / "robot.toml").read_text().endswith("# edited\n")


def test_a_missing_course_file_is_named_once(tmp_path, capsys):
    main(["robot", "--example", str(tmp_path)])
    (tmp_path / "course.toml").unlink()
    capsys.readouterr()
    assert main(["robot", str(tmp_path / "robot.toml"), "--check"]) == 2
    err = capsys.readouterr().err
    assert err == f"gazefg: error: {tmp_path / 'robot.toml'}: scenario: {tmp_path / 'course.toml'}: scenario file not found\n"


def test_the_emulated_cameras_deliver_the_calibrated_frames(servo_bus, rosbridge):
    """Frames of the size and pinhole (principal point off centre, fy ≠ fx, barrel distortion) a
    calibration says, so the robot's detection — which undistorts with that calibration — measures
    the true bearings."""
    scenario = load_scenario(ROOT / "studies" / "scenarios" / "prior-off.toml")
    intrinsics = {"fx": 1100.0, "fy": 1103.0, "cx": 652.3, "cy": 470.8, "dist": [-0.12, 0.02, 0.0, 0.0, 0.0],
                  "width": 1280, "height": 960}
    mounts = [(0.0, 0.1), (0.05, 0.0), (0.0, -0.1)]
    rig = Rig(tuple(Camera(n, np.deg2rad(60.0), 4.0, m) for n, m in zip(("left", "middle", "right"), mounts)),
              {"a": (0.0, 0.0, 0.0)})
    cameras = BulletCameras(scenario, servo_bus, rosbridge, rig=rig, intrinsics=[intrinsics] * 3, distractors=0)
    try:
        frames = cameras.grab(1.0)
    finally:
        cameras.close()
    assert [f.image.shape for f in frames] == [(960, 1280)] * 3  # Mono8, the calibrated size
    config = load_robot_config(_emulated_example(servo_bus.port, rosbridge.port, intrinsics, mounts))
    detected = make_detector(config)(frames, np.zeros(3))
    truth = to_robot_frame(scenario.landmarks, cameras.poses[-1])
    errors = []
    for marker in detected.markers:
        mount = mounts[("left", "middle", "right").index(marker["camera"])]
        target = truth[scenario.marker_ids.index(marker["marker_id"])]
        errors.append(marker["bearing_deg"] - np.degrees(np.arctan2(target[1] - mount[1], target[0] - mount[0])))
    # landmark 1 (2 m ahead) in all three cameras, landmark 2 (3.8 m, 23° left) in some
    assert sum(m["marker_id"] == 1 for m in detected.markers) == 3, detected.markers
    assert np.max(np.abs(errors)) < 0.05, errors


def _emulated_example(servo_port: str, base_port: int, intrinsics: dict, mounts, folder=None):
    """The example config with these intrinsics and mounts on every camera (written beside a course)."""
    import tempfile
    from pathlib import Path

    folder = Path(folder or tempfile.mkdtemp())
    if not (folder / "course.toml").exists():
        main(["robot", "--example", str(folder)])
    text = (folder / "robot.toml").read_text()
    table = ", ".join(f"{k} = {v}" for k, v in intrinsics.items())
    text = re.sub(r"intrinsics = \{[^}]*\}", f"intrinsics = {{ {table} }}", text)
    text = text.replace("mount_m = [0.0, 0.075]\n", "").replace("mount_m = [0.0, -0.075]\n", "")
    parts = text.split("[[camera]]")
    for k, mount in enumerate(mounts):
        parts[k + 1] = parts[k + 1].replace("servo_id =", f"mount_m = {list(mount)}\nservo_id =", 1)
    text = "[[camera]]".join(parts).replace('port = "/dev/ttyUSB0"', f'port = "{servo_port}"')
    text = text.replace('host = "localhost"              # the robot\'s rosbridge_server\nport = 9090',
                        f'host = "127.0.0.1"\nport = {base_port}')
    (folder / "robot.toml").write_text(text)
    return folder / "robot.toml"


@pytest.mark.slow
def test_emulate_runs_the_example_mission_on_the_emulators_and_logs_it(tmp_path):
    """`gazefg robot --example` then `--emulate`, as the docs say, with small frames so the test is quick
    (the example's 1 s period, time enough for a step on a busy machine, at 0.15 m/s): the process runs
    the drivers against the emulators (threads of that process), drives, sees landmark 1 where it is, and
    leaves a finished MCAP log."""
    main(["robot", "--example", str(tmp_path)])
    text = (tmp_path / "robot.toml").read_text()
    small = bullet_intrinsics(320, 240, np.deg2rad(50.0))
    text = re.sub(r"intrinsics = \{[^}]*\}", "intrinsics = { " + ", ".join(f"{k} = {v}" for k, v in small.items())
                  + " }", text)
    text = text.replace("detect_width_px = 1024", "").replace("speed = 0.1 ", "speed = 0.15 ")
    text = text.replace("range_m = 4.0", "range_m = 2.5")
    (tmp_path / "robot.toml").write_text(text)
    config = load_robot_config(tmp_path / "robot.toml")
    assert config.dt == 1.0 and config.navigator.speed == 0.15 and config.cameras[0].intrinsics.width == 320
    steps = 14
    log_path = tmp_path / "dry-run.mcap"
    done = subprocess.run([sys.executable, "-m", "gazefg.cli", "robot", str(tmp_path / "robot.toml"), "--emulate",
                           "--steps", str(steps), "--log", str(log_path), "--quiet"],
                          capture_output=True, text=True, cwd=tmp_path, timeout=240)
    assert done.returncode == 0, done.stderr
    assert f"{steps} steps, ended: step limit ({steps}) reached" in done.stdout
    log = read_log(log_path)
    assert log.finalized and len(log.steps) == steps
    assert log.counts["/camera/middle/image"] == steps

    # It drove: the emulated base's odometry (exact: no odometry noise, starting at the course's start)
    # moved it forward toward landmark 1.
    xs = [s["odom_x_m"] for s in log.steps]
    misses = sum(s["deadline_miss"] for s in log.steps)  # a step over its deadline stops the base for that step
    assert xs[-1] > 1.0 and all(b >= a - 1e-6 for a, b in zip(xs, xs[1:])), (
        f"odometry x {np.round(xs, 2).tolist()} m; {misses} of {steps} steps missed the deadline")
    # and saw landmark 1 where the course puts it: the logged bearings against the geometry of the pose
    # the frames were rendered at (logged as the step's true_pose: the base drives on while a step
    # senses, and a busy machine makes that later in the step), each camera from its mount
    landmark = config.scenario.landmarks[0]
    mounts = {c.name: c.mount_m for c in config.cameras}
    errors, seen = [], 0
    for s in log.steps:
        truth = to_robot_frame(landmark[None], np.array(s["true_pose"]))[0]
        seen += any(d["marker_id"] == 1 for d in s["detections"])
        for d in s["detections"]:
            if d["marker_id"] == 1:
                mount = mounts[d["camera"]]
                errors.append((s["t"], d["camera"], round(d["bearing_deg"] - np.degrees(
                    np.arctan2(truth[1] - mount[1], truth[0] - mount[0])), 3)))
    assert seen >= 4, f"landmark 1 decoded in {seen} of {steps} steps"  # a 0.30 m code at 320 px, from 2 m
    # the pans at the calibrated angles, the mounts and intrinsics right (a pixel is 0.16°)
    assert max(abs(e[2]) for e in errors) < 0.25, f"bearing errors (t, camera, deg): {errors}"


def test_a_camera_of_another_frame_size_than_calibrated_is_refused_at_start_up(tmp_path, servo_bus, rosbridge,
                                                                               capsys):
    """The image-sequence cameras deliver 64×48 frames; the config says its intrinsics are for
    640×480: refused before anything moves, in one line naming the camera and the key."""
    intr = ", ".join(f"{k} = {v}" for k, v in bullet_intrinsics(640, 480).items())
    path = write_config(tmp_path, servo_bus, rosbridge, devices=image_sequences(tmp_path, size=(64, 48)),
                        perception='marker = "qr"',
                        camera_extra=(f"intrinsics = {{ {intr} }}",) * 3)
    capsys.readouterr()
    assert main(["robot", str(path), "--log", str(tmp_path / "run.mcap"), "--quiet"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err[-1] == (f"gazefg: error: {path}: camera[1].intrinsics: camera 'left' delivers 64×48 px frames, but "
                       "its intrinsics are for 640×480; middle too (64×48); right too (64×48): set the camera to that "
                       "size or recalibrate it (gazefg calibrate-camera)")
    assert not rosbridge.commands or all(c.v == 0.0 and c.omega == 0.0 for c in rosbridge.commands)
    assert all(servo_bus.register(i, 64, 1) == 0 for i in (1, 2, 3))  # torque off
    log = read_log(tmp_path / "run.mcap")
    assert log.finalized and log.steps == [] and log.status.startswith("fault: ")


def test_a_config_the_emulators_cannot_stand_in_for_names_the_key(tmp_path, capsys):
    main(["robot", "--example", str(tmp_path)])
    text = (tmp_path / "robot.toml").read_text().replace("mount_m = [0.0, -0.075]", "mount_m = [0.0, 0.075]")
    (tmp_path / "robot.toml").write_text(text)
    capsys.readouterr()
    assert main(["robot", str(tmp_path / "robot.toml"), "--emulate"]) == 2
    assert capsys.readouterr().err.endswith(
        "robot.toml: camera[3].mount_m: cameras 'left' and 'right' are both at [0.0, 0.075] m; the emulated "
        "robot's cameras need distinct positions\n")
    assert tomllib.loads(text)["steps"] == 600  # nothing else was asked of it
