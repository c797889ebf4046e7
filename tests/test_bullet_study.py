"""The pybullet study config and its extras script run end to end (tiny: 1 run, few steps, low resolution)."""

import os
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from gazefg.config import config_from_dict, load_config
from gazefg.errors import ConfigError
from gazefg.reporting import load_steps
from gazefg.scenario import scenario_from_dict
from gazefg.sim.bullet import BulletWorld, robot_rig

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "studies" / "paper-bullet.toml"


def test_the_bullet_study_configs_load_with_their_world():
    configs = sorted((ROOT / "studies").glob("paper-bullet*.toml"))
    assert CONFIG in configs and len(configs) >= 3  # the study and its sensitivity variants
    for path in configs:
        config = load_config(path)  # builds the world once: every parameter is checked
        assert config.study.world == "bullet"
        np.testing.assert_allclose(config.build_rig().camera_offsets, [[0, 0.15], [0, 0], [0, -0.15]])
    assert load_config(CONFIG).worlds["bullet"]["resolution"] == [640, 480]


def test_the_cameras_are_configured_once_in_the_rig(tmp_path):
    """The bullet world builds its cameras from [rig]: without offsets_m (the paper's cameras at the
    origin) it says so; its former duplicates of [rig] are unknown keys."""
    scenario = str(ROOT / "studies" / "scenarios" / "prior-off.toml")
    study = {"scenarios": [scenario], "world": "bullet", "runs": 1, "steps": 1}
    small = {"resolution": [64, 48], "distractors": 0}
    with pytest.raises(ConfigError, match=r"worlds\.bullet: .*\[rig\]\.offsets_m puts 'left' and 'middle'"):
        config_from_dict({"study": study, "worlds": {"bullet": small}}, str(tmp_path / "x.toml"))
    rig = {"offsets_m": [[0.0, 0.15], [0.0, 0.0], [0.0, -0.15]]}
    for duplicate in ("baseline_m", "hfov_deg"):
        with pytest.raises(ConfigError, match=f"worlds.bullet.{duplicate}: world 'bullet' has no parameter"):
            config_from_dict({"study": study, "rig": rig, "worlds": {"bullet": {**small, duplicate: 0.15}}},
                             str(tmp_path / "x.toml"))


def test_the_bullet_study_and_its_extras_run(tmp_path):
    text = CONFIG.read_text().replace("steps = 150", "steps = 8").replace("runs = 10", "runs = 1")
    text = text.replace("resolution = [640, 480]", "resolution = [160, 120]")
    text = text.replace('"scenarios/', f'"{ROOT / "studies" / "scenarios"}/')
    config = tmp_path / "tiny.toml"
    config.write_text(text)
    out = tmp_path / "out"
    study = subprocess.run([sys.executable, "-m", "gazefg.cli", "study", str(config), "--out", str(out),
                            "--executor", "inline", "--no-progress"], capture_output=True, text=True, cwd=ROOT)
    assert study.returncode == 0, study.stderr
    steps = load_steps(out)
    assert len(steps) == 4 * 8
    for column in ("det_markers", "cone_pairs", "cone_missed", "cone_extra", "det_decode_failures", "pan_moving"):
        assert str(steps[column].dtype) == "int64"
    extras = subprocess.run([sys.executable, "studies/paper_bullet.py", str(out), "--at", "0,7"],
                            capture_output=True, text=True, cwd=ROOT)
    assert extras.returncode == 0, extras.stderr
    assert "warning" not in extras.stderr  # the re-run reproduced the study's run
    assert "paper-bullet: detector — prior-off" in extras.stdout  # the report's table, one per scenario
    table = (out / "tables" / "detector.md").read_text().splitlines()
    assert len(table) == 2 + 4 and "prior-off" in table[2]
    strip = cv2.imread(str(out / "figures" / "image_strip_prior-off_active.png"))
    assert strip is not None and strip.shape[0] > 100


@pytest.mark.parametrize("args,message", [
    (["--at", "0,x"], r"argument --at: --at takes comma-separated steps >= 0, e\.g\. 5,20,40; got '0,x'"),
    (["--at=-1"], r"argument --at: .*got '-1'"),
])
def test_the_extras_script_names_a_bad_at(tmp_path, args, message):
    done = subprocess.run([sys.executable, "studies/paper_bullet.py", str(tmp_path), *args],
                          capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert re.search(message, done.stderr.strip().splitlines()[-1]), done.stderr  # after argparse's usage line


def test_the_extras_script_reports_a_gazefg_error_in_one_line(tmp_path):
    done = subprocess.run([sys.executable, "studies/paper_bullet.py", str(tmp_path)],
                          capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 2
    assert re.fullmatch(r"paper_bullet: error: .* holds no study results \(study\.json not found\)\n", done.stderr)


def test_detect_cli_prints_the_marker_and_its_bearing(tmp_path):
    scenario = scenario_from_dict({"name": "one", "landmark": [
        {"true": [2.0, 0.3], "prior_mean": [2.0, 0.3], "prior_var": 0.25, "marker_id": 7}]})
    world = BulletWorld(scenario, robot_rig(), distractors=0)
    world.observe(np.zeros(3))
    image = tmp_path / "middle.png"
    cv2.imwrite(str(image), cv2.cvtColor(world.last_frame.images[1], cv2.COLOR_RGB2BGR))
    world.close()
    done = subprocess.run([sys.executable, "-m", "gazefg.cli", "detect", str(image), "--cx", "320"],
                          capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    row = next(line.split() for line in done.stdout.splitlines() if line.split()[:1] == ["7"])
    assert abs(float(row[3]) - np.degrees(np.arctan2(0.3, 2.0))) < 0.2
    missing = subprocess.run([sys.executable, "-m", "gazefg.cli", "detect", str(tmp_path / "nope.png")],
                             capture_output=True, text=True, cwd=ROOT)
    assert missing.returncode == 2 and missing.stderr.count("\n") == 1 and "image file not found" in missing.stderr


@pytest.mark.parametrize("options, message", [
    (["--cx", "nan"], "--cx: must be a finite column, px, got nan"),
    (["--hfov-deg", "0"], r"--hfov-deg: must be in \(0, 180\), degrees, got 0.0"),
    (["--pan-deg", "inf"], "--pan-deg: must be a finite angle, degrees, got inf"),
    (["--marker", "foo"], "--marker: unknown marker kind 'foo'; allowed: qr, aruco"),
    (["--marker", "aruco", "--ids", "3,99"], "--ids: marker id 99 does not exist in the ArUco dictionary"),
])
def test_detect_cli_names_a_bad_option(tmp_path, capsys, options, message):
    from gazefg.cli import main

    cv2.imwrite(str(tmp_path / "b.png"), np.zeros((48, 64, 3), np.uint8))
    assert main(["detect", str(tmp_path / "b.png"), *options]) == 2
    assert re.fullmatch(f"gazefg: error: {message}.*\n", capsys.readouterr().err)


def test_output_cut_short_by_its_reader_is_not_an_error(tmp_path):
    """``gazefg detect ... | head -1``: the reader closes the pipe early (2000 images print ~130 kB, more
    than a pipe holds); no "Broken pipe" error, exit status 0."""
    cv2.imwrite(str(tmp_path / "b.png"), np.zeros((48, 64, 3), np.uint8))
    command = f"set -o pipefail; {sys.executable} -m gazefg.cli detect {' '.join(['b.png'] * 2000)} | head -1"
    done = subprocess.run(command, shell=True, capture_output=True, text=True, cwd=tmp_path, executable="/bin/bash",
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.stdout.startswith("b.png: 64×48") and done.stdout.count("\n") == 1
    assert done.stderr == "" and done.returncode == 0
