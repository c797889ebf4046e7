"""Config errors: each kind gives one clear line naming the file and the key; the CLI exits non-zero
without a traceback."""

from pathlib import Path

import pytest

from gazefg.config import load_config
from gazefg.errors import ConfigError

from conftest import PAPER, ROOT, run_cli


def write(tmp_path: Path, text: str, scenario: str | None = None) -> Path:
    scen = tmp_path / "s.toml"
    scen.write_text(scenario if scenario is not None else (ROOT / "studies/scenarios/prior-off.toml").read_text())
    cfg = tmp_path / "c.toml"
    cfg.write_text('[study]\nscenarios = ["s.toml"]\n' + text)
    return cfg


def test_the_paper_config_loads_with_paper_values(paper_config):
    c = paper_config
    assert [s.name for s in c.scenarios] == ["prior-off", "prior-close"]
    assert c.study.runs == 10 and c.study.steps == 150 and c.navigation.speed == 0.1
    assert c.rig.fov_deg == 50 and c.rig.range_m == 2.5 and c.policies["active"]["samples"] == 10


UNKNOWN_KEYS = [
    ("[rig]\nfov_dg = 40\n", r"c\.toml: rig\.fov_dg: unknown key \(did you mean 'fov_deg'\?\)"),
    ("[navigaton]\n", r"c\.toml: navigaton: unknown section \(did you mean 'navigation'\?\)"),
    ("[policies.active]\ngama = 0.5\n", r"c\.toml: policies\.active\.gama: .*did you mean 'gamma'"),
]
WRONG_TYPES = [
    ('[rig]\nrange_m = "far"\n', r"rig\.range_m: must be float, got 'far'"),
    ("[study]\n", r"Cannot declare|not valid TOML"),  # a second [study] table is a TOML error
    ("[navigation]\nspeed = true\n", r"navigation\.speed: must be float, got True"),
    ("[policies.active]\nsamples = 2.5\n", r"policies\.active\.samples: must be int"),
]
OUT_OF_RANGE = [
    ("[motion]\ncontrol_var = [0.01, -0.01]\n", r"motion\.control_var: must be in \[1e-10, 10000\], got \[0\.01, -0\.01\]$"),
    ("[rig]\nstereo_var = [0.01]\n", r"rig\.stereo_var: must have 2 entries, got \[0\.01\]$"),
    ("[motion]\nodometry_var = [0.01, -1.0]\n", r"motion\.odometry_var: .*got \[0\.01, -1\.0\]$"),
    ("[policies.active]\nsamples = 0\n", r"policies\.active\.samples: must be an integer in \[1, 10000\], got 0"),
    ("[rig]\nfov_deg = 400\n", r"rig\.fov_deg: must be in \(0, 360\]"),
    ("[navigation]\nomega_max = 0\n", r"navigation\.omega_max: must be in \(0, 100\] rad/s"),
]


@pytest.mark.parametrize("text,pattern", UNKNOWN_KEYS + WRONG_TYPES + OUT_OF_RANGE)
def test_config_errors_name_file_and_key(tmp_path, text, pattern):
    """Unknown keys (with a suggestion), wrong types and out-of-range values."""
    with pytest.raises(ConfigError, match=pattern):
        load_config(write(tmp_path, text))


def test_non_psd_prior_covariance(tmp_path):
    scenario = 'name = "x"\n[[landmark]]\ntrue = [1.0, 0.0]\nprior_mean = [1.0, 0.0]\nprior_cov = [[1.0, 2.0], [2.0, 1.0]]\n'
    with pytest.raises(ConfigError, match=r"s\.toml: landmark\[1\]\.prior_cov: must be symmetric positive definite"):
        load_config(write(tmp_path, "", scenario))


def test_negative_prior_variance(tmp_path):
    scenario = 'name = "x"\n[[landmark]]\ntrue = [1.0, 0.0]\nprior_mean = [1.0, 0.0]\nprior_var = -0.1\n'
    with pytest.raises(ConfigError, match=r"landmark\[1\]\.prior_var: must be in \(0, 1e\+08\] m² \(a variance\), got -0\.1$"):
        load_config(write(tmp_path, "", scenario))


def test_missing_files(tmp_path):
    with pytest.raises(ConfigError, match=r"nope\.toml: config file not found"):
        load_config(tmp_path / "nope.toml")
    cfg = tmp_path / "c.toml"
    cfg.write_text('[study]\nscenarios = ["missing.toml"]\n')
    with pytest.raises(ConfigError, match=r"study\.scenarios\[0\]: scenario file .*missing\.toml' not found"):
        load_config(cfg)


def test_a_file_that_is_not_utf8_is_one_clear_error(tmp_path, capsys):
    from gazefg.cli import main

    cfg = tmp_path / "latin1.toml"
    cfg.write_bytes("# réglages\n[study]\n".encode("latin-1"))
    with pytest.raises(ConfigError, match=r"latin1\.toml: not valid TOML: not UTF-8 text \(byte 3\)"):
        load_config(cfg)
    assert main(["run", str(cfg), "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.strip().endswith("not UTF-8 text (byte 3)")


def test_unknown_part_names(tmp_path):
    with pytest.raises(ConfigError, match=r"study\.policies\[1\]: unknown policy 'fixd' \(did you mean 'fixed'\?\)"):
        load_config(_with_study(tmp_path, 'policies = ["active", "fixd"]'))
    with pytest.raises(ConfigError, match=r"study\.initial_mode: unknown mode 'g'"):
        load_config(_with_study(tmp_path, 'initial_mode = "g"'))


def _with_study(tmp_path: Path, line: str) -> Path:
    cfg = write(tmp_path, "")
    cfg.write_text(cfg.read_text().replace('[study]\n', f'[study]\n{line}\n'))
    return cfg


def test_cli_reports_one_line_and_exits_non_zero(tmp_path):
    cfg = write(tmp_path, "[rig]\nfov_dg = 40\n")
    result = run_cli("study", str(cfg), "--out", str(tmp_path / "out"))
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "rig.fov_dg: unknown key" in lines[0]
    missing = run_cli("run", str(tmp_path / "absent.toml"), "--out", str(tmp_path / "o"))
    assert missing.returncode == 2 and missing.stderr.count("\n") == 1 and "config file not found" in missing.stderr
    unknown = run_cli("run", str(PAPER), "--scenario", "prior-of", "--out", str(tmp_path / "o"))
    assert unknown.returncode == 2 and "did you mean 'prior-off'" in unknown.stderr


def test_a_key_or_file_name_with_control_characters_is_still_one_line(tmp_path):
    """A table key (or a file name) may hold any character TOML can quote — a newline, an escape — and
    the error naming it is still one line: such characters are shown escaped (found by the long fuzz)."""
    cfg = write(tmp_path, '[rig]\ngaze_deg = { "\\n\\u001b[2J" = 0 }\n')
    with pytest.raises(ConfigError) as caught:
        load_config(cfg)
    assert str(caught.value) == f"{cfg}: rig.gaze_deg.\\n\\x1b[2J: must be list[float], got 0"
    odd = tmp_path / "odd\nname.toml"
    odd.write_text(cfg.read_text())
    result = run_cli("study", str(odd), "--out", str(tmp_path / "out"))
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert result.stderr.startswith(f"gazefg: error: {tmp_path}/odd\\nname.toml: rig.gaze_deg.\\n"), result.stderr


@pytest.mark.parametrize("text,where", [
    ("[estimators.ekf]\ncontrol_cov = 0.1\n", r"estimators\.ekf\.control_cov: estimator 'ekf' takes 'control_cov' "
                                              r"from \[motion\] control_var \(an estimator: odometry_var where set\), not from its own table"),
    ("[policies.active]\ndt = 2.0\n", r"policies\.active\.dt: policy 'active' takes 'dt' from \[study\] dt"),
    ("[worlds.kinematic]\nrig = 1\n", r"worlds\.kinematic\.rig: world 'kinematic' takes 'rig' from \[rig\]"),
])
def test_a_key_set_elsewhere_says_where(tmp_path, text, where):
    with pytest.raises(ConfigError, match=where) as caught:
        load_config(write(tmp_path, text))
    assert "did you mean" not in str(caught.value)


def test_suggestions_come_only_from_the_config_keys(tmp_path):
    # 'control_co' is close to the EKF's constructor argument control_cov, which is no config key
    with pytest.raises(ConfigError, match=r"has no parameter 'control_co'; its config keys are none$"):
        load_config(write(tmp_path, "[estimators.ekf]\ncontrol_co = 0.1\n"))
    with pytest.raises(ConfigError, match=r"has no parameter 'sampels' \(did you mean 'samples'\?\)"):
        load_config(write(tmp_path, "[policies.active]\nsampels = 3\n"))


def test_every_context_name_has_a_source():
    from gazefg.config import CONTEXT_SOURCES
    from gazefg.estimators import ESTIMATORS
    from gazefg.policy import POLICIES
    from gazefg.sim import WORLDS

    for registry in (ESTIMATORS, POLICIES, WORLDS):
        assert set(registry.context) <= set(CONTEXT_SOURCES), registry.kind


@pytest.mark.parametrize("line,key", [('policies = ["active", "fixed", "active"]', "policies"),
                                      ('estimators = ["ekf", "ekf"]', "estimators")])
def test_a_part_named_twice_is_an_error(tmp_path, line, key):
    with pytest.raises(ConfigError, match=rf"c\.toml: study\.{key}: must name each part once \('\w+' is repeated\)"):
        load_config(_with_study(tmp_path, line))


def test_a_fixed_tuple_in_a_part_table_needs_its_length(tmp_path):
    # the bullet world's resolution is tuple[int, int]
    text = ('[rig]\noffsets_m = [[0.0, 0.15], [0.0, 0.0], [0.0, -0.15]]\n'
            '[worlds.bullet]\nresolution = [160, 120, 3]\n')
    with pytest.raises(ConfigError, match=r"worlds\.bullet\.resolution: must have 2 entries \(tuple\[int, int\]\)"):
        load_config(_bullet(tmp_path, text))


def _bullet(tmp_path: Path, text: str) -> Path:
    cfg = write(tmp_path, text)
    cfg.write_text(cfg.read_text().replace("[study]\n", '[study]\nworld = "bullet"\n', 1))
    return cfg


@pytest.mark.parametrize("text,pattern", [
    ("[estimators.smoother]\nlag = 0\n", r"c\.toml: estimators\.smoother\.lag: must be an integer >= 1"),
    ('[policies.random]\n[policies.fixed]\nmode = "z"\n', r"c\.toml: policies\.fixed: unknown mode 'z'"),
    ("[rig]\noffsets_m = [[0.0, 0.15], [0.0, 0.0], [0.0, -0.15]]\n[worlds.bullet]\nresolution = [8, 8]\n",
     r"c\.toml: worlds\.bullet\.resolution: must be \[width, height\], two integers >= 16 px"),
])
def test_a_configured_part_the_study_does_not_use_is_still_checked(tmp_path, text, pattern):
    # the study uses ekf, active and the kinematic world only
    cfg = _with_study(tmp_path, 'policies = ["active"]')
    cfg.write_text(cfg.read_text() + text)
    with pytest.raises(ConfigError, match=pattern):
        load_config(cfg)


def test_single_run_errors_name_the_option(paper_config):
    from gazefg.config import single_run

    with pytest.raises(ConfigError, match=r"^--policy: unknown policy 'nope'; registered: active, active-continuous, fixed, random, lookahead$"):
        single_run(paper_config, policy="nope")
    with pytest.raises(ConfigError, match=r"^--estimator: unknown estimator 'ekff' \(did you mean 'ekf'\?\)"):
        single_run(paper_config, estimator="ekff")
    narrowed = single_run(paper_config, policy="random", steps=5)  # no scenario: the config's first
    assert [s.name for s in narrowed.scenarios] == ["prior-off"] and narrowed.study.policies == ["random"]


def test_cli_run_names_a_bad_seed(tmp_path):
    result = run_cli("run", str(PAPER), "--seed", "-1", "--out", str(tmp_path / "o"))
    assert result.returncode == 2 and result.stderr == "gazefg: error: --seed: must be an integer >= 0, got -1\n"
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("options, message", [
    (["--executor", "bogus"], "--executor: unknown executor 'bogus'; registered: inline, process, distributed"),
    (["--executor", "inline", "--scheduler", "tcp://x:1"],
     "--scheduler: executor 'inline' runs no cluster; use --executor distributed"),
    (["--executor", "inline", "--jobs", "0"], "--jobs: must be >= 1, got 0"),
])
def test_cli_study_names_a_bad_executor_option(tmp_path, capsys, options, message):
    from gazefg.cli import main

    assert main(["study", str(PAPER), "--out", str(tmp_path / "o"), *options]) == 2
    assert capsys.readouterr().err == f"gazefg: error: {message}\n"
    assert not (tmp_path / "o").exists()


LANDMARK = 'name = "x"\n[[landmark]]\ntrue = [1.0, 0.0]\nprior_mean = [1.0, 0.0]\nprior_var = 0.1\n'


@pytest.mark.parametrize("scenario, message", [
    (LANDMARK.replace("true = [1.0, 0.0]", 'true = [1.0, "a"]'), r"landmark\[1\]\.true\[1\]: must be float, got 'a'"),
    (LANDMARK.replace("true = [1.0, 0.0]", "true = [1.0]"), r"landmark\[1\]\.true: must have 2 entries"),
    (LANDMARK.replace("true = [1.0, 0.0]\n", ""), r"landmark\[1\]\.true: is missing \(its true position \[x, y\]"),
    (LANDMARK.replace("prior_var", "prior_vr"), r"landmark\[1\]\.prior_vr: unknown key \(did you mean 'prior_var'\?\)"),
    (LANDMARK + "prior_cov = [[1.0, 0.0], [0.0, 1.0]]\n", r"landmark\[1\]\.prior_var: give exactly one of prior_var"),
    (LANDMARK + "[[landmark]]\ntrue = [2.0, 0.0]\nprior_mean = [2.0, nan]\nprior_var = 0.1\n",
     r"landmark\[2\]\.prior_mean\[1\]: must be finite, got nan"),
    (LANDMARK + "marker_id = -1\n", r"landmark\[1\]\.marker_id: must be an integer >= 0, got -1"),
    (LANDMARK.replace('name = "x"', 'name = "a b"'), r"s\.toml: name: must be a name of letters, digits"),
    ('name = "x"\nlandmark = []\n', r"s\.toml: landmark: needs at least one \[\[landmark\]\] table"),
    (LANDMARK.replace('name = "x"', 'name = "x"\nstart = { x = 1.0, heading = 0.0 }'),
     r"s\.toml: start\.heading: unknown key \(did you mean 'heading_deg'\?\)"),
])
def test_scenario_errors_name_file_and_key(tmp_path, scenario, message):
    with pytest.raises(ConfigError, match=message):
        load_config(write(tmp_path, "", scenario))
