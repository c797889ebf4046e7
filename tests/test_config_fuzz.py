"""Config fuzzing (issue 12): the classes hold, not just the cases.

1. Every bound a section field or a part's constructor parameter declares (``Annotated[...,
   Check(...)]``, docs/schema.md) is enforced at load: a value beyond it — or not finite — in a study
   config, a scenario file or a robot config is one line naming the file and that key. The fields are
   found by reading the declarations, so a bound added later is fuzzed too.
2. Anything at all (numbers of every size, NaN, strings, lists, tables, unknown keys, missing keys)
   put anywhere in a study config or scenario file either loads or is one ConfigError line naming
   the file — never another exception — and a config that loads plays its first run's first steps
   without an error or a RuntimeWarning: nothing the loader could have judged fails later.

The example counts are modest so the suite stays fast (the "default" hypothesis profile of
tests/conftest.py); ``HYPOTHESIS_PROFILE=long`` runs 10 000 random examples of each test
(docs/reliability.md, "Config fuzzing").
"""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
import types
import typing
import warnings
from pathlib import Path
from typing import Annotated, Any

import pytest
from conftest import ROOT
from hypothesis import event, given, settings
from hypothesis import strategies as st

from gazefg.config import _SECTIONS, config_from_dict
from gazefg.errors import ConfigError
from gazefg.scenario import _Landmark, _Start
from gazefg.schema import Check, _parameter_hints

FUZZ = settings()  # the loaded profile (tests/conftest.py)
#: the tests that play runs: 25 examples in the suite (each plays a run's first steps), all in a longer profile
PLAY = settings(FUZZ, max_examples=25) if FUZZ.max_examples <= 60 else FUZZ

STUDY = {"study": {"scenarios": ["s.toml"], "runs": 1, "steps": 3, "policies": ["active", "fixed"]}}
SCENARIO = tomllib.loads((ROOT / "studies/scenarios/prior-off.toml").read_text())


# --- the declared bounds ----------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Bounded:
    """A key whose declaration bounds its numbers: ``where`` (a path into the parsed TOML), its
    number type, the bound, and the entries of a list (0: a scalar)."""

    where: tuple
    number: type
    check: Check
    entries: int = 0

    @property
    def key(self) -> str:
        return ".".join(f"[{p + 1}]" if isinstance(p, int) else p for p in self.where).replace(".[", "[")


def _annotated(hint: Any) -> Any:
    """``hint`` without ``| None``."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return hint


def bounded(hints: dict[str, Any], defaults: dict[str, Any], where: tuple) -> list[Bounded]:
    """The bounded number keys among ``hints`` (a section's or a constructor's)."""
    found = []
    for name, hint in hints.items():
        hint = _annotated(hint)
        if typing.get_origin(hint) is not Annotated:
            continue
        base, *extras = typing.get_args(hint)
        check = next((e for e in extras if isinstance(e, Check)), None)
        if check is None or all(b is None for b in (check.gt, check.ge, check.lt, check.le)):
            continue
        if base in (int, float):
            found.append(Bounded((*where, name), base, check))
        elif typing.get_origin(base) in (list, tuple) and typing.get_args(base)[0] in (int, float):
            entries = check.length or len(typing.get_args(base)) if typing.get_origin(base) is tuple else \
                check.length or len(defaults.get(name) or [0.0, 0.0])
            found.append(Bounded((*where, name), typing.get_args(base)[0], check, entries))
    return found


def _defaults(cls) -> dict[str, Any]:
    out = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
    return out


def section_keys(cls, where: tuple) -> list[Bounded]:
    return bounded(typing.get_type_hints(cls, include_extras=True), _defaults(cls), where)


def part_keys(registry, table: str, names) -> list[Bounded]:
    keys = []
    for name in names:
        cls = registry.cls(name)
        hints = {k: v for k, v in _parameter_hints(cls).items() if k in registry.params(name)}
        keys += bounded(hints, {}, (table, name))
    return keys


def study_keys() -> list[Bounded]:
    from gazefg.estimators import ESTIMATORS
    from gazefg.policy import POLICIES
    from gazefg.sim import WORLDS

    keys = [k for name, cls in _SECTIONS.items() for k in section_keys(cls, (name,))]
    keys += part_keys(POLICIES, "policies", POLICIES.table)
    keys += part_keys(ESTIMATORS, "estimators", ESTIMATORS.table)
    keys += part_keys(WORLDS, "worlds", ["kinematic"])  # the bullet world's bounds: tests/test_bullet.py
    return keys


SCENARIO_KEYS = section_keys(_Start, ("start",)) + section_keys(_Landmark, ("landmark", 0))


def robot_keys() -> list[Bounded]:
    from gazefg.hw.config import TopLevelConfig, _CameraTable

    keys = section_keys(TopLevelConfig, ())
    for f in dataclasses.fields(TopLevelConfig):
        hint = _annotated(typing.get_type_hints(TopLevelConfig, include_extras=True)[f.name])
        base = typing.get_args(hint)[0] if typing.get_origin(hint) is Annotated else hint
        if dataclasses.is_dataclass(base):
            keys += section_keys(base, (f.name,))
    return keys + section_keys(_CameraTable, ("camera", 0))


def beyond(bound: Bounded) -> st.SearchStrategy:
    """Numbers that break ``bound``'s check: below its lower bound, above its upper one, or not finite."""
    c, options = bound.check, []
    if bound.number is int:
        if c.gt is not None or c.ge is not None:
            options.append(st.integers(max_value=math.ceil(c.gt) if c.gt is not None else math.ceil(c.ge) - 1))
        if c.lt is not None or c.le is not None:
            options.append(st.integers(min_value=math.floor(c.lt) if c.lt is not None else math.floor(c.le) + 1))
    else:
        if c.gt is not None:
            options.append(st.floats(max_value=c.gt, allow_nan=False))
        if c.ge is not None:
            options.append(st.floats(max_value=c.ge, exclude_max=True, allow_nan=False))
        if c.lt is not None:
            options.append(st.floats(min_value=c.lt, allow_nan=False))
        if c.le is not None:
            options.append(st.floats(min_value=c.le, exclude_min=True, allow_nan=False))
        options.append(st.sampled_from([math.nan, math.inf, -math.inf]))
    return st.one_of(options)


def within(bound: Bounded) -> float:
    """A number that satisfies ``bound`` (for a list's other entries)."""
    c = bound.check
    low = c.ge if c.ge is not None else c.gt if c.gt is not None else None
    high = c.le if c.le is not None else c.lt if c.lt is not None else None
    value = high if low is None else low if high is None else (low + high) / 2
    value = value + 1 if c.gt is not None and value == c.gt else value - 1 if c.lt is not None and value == c.lt else value
    return int(math.ceil(value)) if bound.number is int else float(value)


def put(data: dict, where: tuple, value: Any) -> None:
    node = data
    for step in where[:-1]:
        node = node.setdefault(step, {}) if isinstance(step, str) else node[step]
    node[where[-1]] = value


def bad_value(data, bound: Bounded):
    number = data.draw(beyond(bound), label=bound.key)
    if not bound.entries:
        return number
    values = [within(bound)] * bound.entries
    values[data.draw(st.integers(0, bound.entries - 1), label="entry")] = number
    return values


def assert_one_line_naming(exc: ConfigError, file: str, key: str | None) -> None:
    text = str(exc)
    assert "\n" not in text and "Traceback" not in text, text
    assert text.startswith(f"{file}: "), text
    if key is not None:
        assert text.startswith(f"{file}: {key}"), (key, text)


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def test_the_fuzz_finds_the_declared_bounds():
    """The declarations are read, not listed here: the bounds of issue 12's rows are among them."""
    keys = {k.key for k in study_keys()}
    assert {"study.steps", "study.runs", "study.dt", "navigation.speed", "policies.active.samples",
            "worlds.kinematic.visit_radius", "rig.range_m"} <= keys
    assert {"landmark[1].true", "landmark[1].prior_var", "start.x"} <= {k.key for k in SCENARIO_KEYS}
    assert {"seed", "steps", "dt", "servos.gaze_max_deg", "camera[1].pan_offset_deg",
            "navigator.speed"} <= {k.key for k in robot_keys()}


@FUZZ
@given(data=st.data())
def test_a_value_beyond_a_study_configs_declared_bound_is_one_line_naming_its_key(folder, data):
    (folder / "s.toml").write_text((ROOT / "studies/scenarios/prior-off.toml").read_text())
    file = str(folder / "c.toml")
    bound = data.draw(st.sampled_from(study_keys()), label="key")
    config = copy.deepcopy(STUDY)
    put(config, bound.where, bad_value(data, bound))
    with pytest.raises(ConfigError) as caught:
        config_from_dict(config, file)
    assert_one_line_naming(caught.value, file, bound.key)


@FUZZ
@given(data=st.data())
def test_a_value_beyond_a_scenarios_declared_bound_is_one_line_naming_its_key(folder, data):
    from gazefg.scenario import scenario_from_dict

    bound = data.draw(st.sampled_from(SCENARIO_KEYS), label="key")
    scenario = copy.deepcopy(SCENARIO)
    put(scenario, bound.where, bad_value(data, bound))
    with pytest.raises(ConfigError) as caught:
        scenario_from_dict(scenario, "s.toml")
    assert_one_line_naming(caught.value, "s.toml", bound.key)


@FUZZ
@given(data=st.data())
def test_a_value_beyond_a_robot_configs_declared_bound_is_one_line_naming_its_key(folder, data):
    pytest.importorskip("dynamixel_sdk")
    from gazefg.commands.robot import write_example
    from gazefg.hw.config import robot_config_from_dict

    if not (folder / "robot.toml").exists():
        write_example(folder)
    file = str(folder / "robot.toml")
    bound = data.draw(st.sampled_from(robot_keys()), label="key")
    robot = tomllib.loads((folder / "robot.toml").read_text())
    put(robot, bound.where, bad_value(data, bound))
    with pytest.raises(ConfigError) as caught:
        robot_config_from_dict(robot, file, folder)
    assert_one_line_naming(caught.value, file, bound.key)


def inside(bound: Bounded) -> st.SearchStrategy:
    """Numbers that satisfy ``bound``: anywhere within it, its very ends included."""
    c = bound.check
    low = c.ge if c.ge is not None else c.gt
    high = c.le if c.le is not None else c.lt
    if bound.number is int:
        low = None if low is None else math.floor(low) + 1 if c.gt is not None else math.ceil(low)
        high = None if high is None else math.ceil(high) - 1 if c.lt is not None else math.floor(high)
        return st.integers(min_value=low, max_value=high if high is not None else 10**6)
    ends = [v for v, strict in ((low, c.gt is not None), (high, c.lt is not None)) if v is not None and not strict]
    middle = st.floats(min_value=low, max_value=high, exclude_min=c.gt is not None, exclude_max=c.lt is not None,
                       allow_nan=False, allow_infinity=False)
    return st.one_of(middle, st.sampled_from(ends)) if ends else middle


#: the keys of the sections and of the parts a study of ekf, active and fixed in the kinematic world builds
PLAYED = [k for k in study_keys() if k.where[0] in _SECTIONS or k.where[:2] in
          (("policies", "active"), ("worlds", "kinematic"), ("estimators", "ekf"))]


@PLAY
@given(data=st.data())
def test_values_within_their_declared_bounds_load_and_play(folder, data):
    """The bounds are where a run still works: any values within them — their ends included — load
    (or meet a rule across keys, one line) and play the first steps without an error or a warning."""
    file = str(folder / "c.toml")
    config, scenario = copy.deepcopy(STUDY), copy.deepcopy(SCENARIO)
    keys = [(k, config) for k in PLAYED] + [(k, scenario) for k in SCENARIO_KEYS if k.key != "landmark[1].prior_cov"]
    for bound, data_of in data.draw(st.lists(st.sampled_from(keys), min_size=1, max_size=6,
                                             unique_by=lambda k: k[0].key), label="keys"):
        number = data.draw(inside(bound), label=bound.key)
        put(data_of, bound.where, [number] * bound.entries if bound.entries else number)
    (folder / "s.toml").write_text(_toml(scenario))
    try:
        loaded = config_from_dict(config, file)
    except ConfigError as exc:  # a rule across keys, named in the file it is in: the config's (p_detect_at_range
        # without falloff, ...) or the scenario's (two landmarks given one marker id)
        scenario_file = str(folder / "s.toml")
        assert_one_line_naming(exc, scenario_file if str(exc).startswith(f"{scenario_file}: ") else file, None)
        event("refused by a rule across keys")
        return
    event("loaded and played")
    _play_the_first_steps(loaded)


# --- anything, anywhere ---------------------------------------------------------------------------------
PLAUSIBLE = st.one_of(st.floats(min_value=-20.0, max_value=200.0), st.integers(0, 200),
                      st.floats(min_value=1e-9, max_value=1e4), st.integers(1, 20))  # numbers a key may well take
JUNK = st.one_of(
    PLAUSIBLE, PLAUSIBLE, PLAUSIBLE,
    st.floats(allow_nan=True, allow_infinity=True), st.integers(min_value=-2**70, max_value=2**70),
    st.sampled_from([0, 1, -1, 2**63, 1e-300, 1e300, -0.0]), st.booleans(), st.text(max_size=12),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4),
    st.lists(st.integers(-5, 5), max_size=4), st.dictionaries(st.text(max_size=4), st.integers(), max_size=2),
)
#: keys of a study config worth perturbing (and a key no section has)
STUDY_TABLES = {
    "study": ["runs", "steps", "dt", "seed", "name", "policies", "estimators", "world", "initial_mode", "scenarios",
              "bogus"],
    "rig": ["fov_deg", "range_m", "stereo_var", "bearing_var", "offsets_m", "gaze_deg", "p_detect",
            "p_detect_at_range", "p_detect_falloff_m", "p_detect_near_m", "gaze", "pan_limits_deg", "bogus"],
    "motion": ["control_var", "bogus"],
    "navigation": ["speed", "switch_radius", "lookahead", "kp", "ki", "kd", "omega_max", "target", "reach",
                   "reach_probability", "reach_memory", "give_up_steps", "steer", "bogus"],
    "policies.active": ["samples", "gamma", "xi", "zeta", "bogus"],
    "policies.fixed": ["mode"],
    "worlds.kinematic": ["visit_radius", "missed_detections", "p_detect", "bogus"],
    "estimators.ekf": ["bogus"],
}
SCENARIO_FIELDS = [("name",), ("start",), ("start", "x"), ("start", "heading_deg"), ("landmark",),
                   ("landmark", 0, "true"), ("landmark", 0, "prior_mean"), ("landmark", 0, "prior_var"),
                   ("landmark", 0, "prior_cov"), ("landmark", 1, "marker_id"), ("bogus",)]


def _parent(data: Any, where: tuple) -> dict | None:
    """The table holding key ``where`` of ``data``, or None if the path no longer leads to a table."""
    for step in where[:-1]:
        if isinstance(step, int):
            if not isinstance(data, list) or step >= len(data):
                return None
        elif not isinstance(data, dict) or step not in data:
            return None
        data = data[step]
    return data if isinstance(data, dict) else None


def _play_the_first_steps(config) -> None:
    """The first run's first two steps, with any RuntimeWarning an error."""
    from gazefg.study import episode, plan_runs

    short = dataclasses.replace(config, study=dataclasses.replace(config.study, steps=min(config.study.steps, 2)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        played = episode(short, plan_runs(short)[0])
    assert len(played.records) >= 1


@PLAY
@given(data=st.data())
def test_anything_anywhere_in_a_study_config_loads_and_plays_or_is_one_line(folder, data):
    file = str(folder / "c.toml")
    config, scenario = copy.deepcopy(STUDY), copy.deepcopy(SCENARIO)
    for _ in range(data.draw(st.integers(1, 3), label="changes")):
        if data.draw(st.booleans(), label="in the scenario"):
            where = data.draw(st.sampled_from(SCENARIO_FIELDS), label="scenario key")
            node = _parent(scenario, where)
            if node is None:  # an earlier change replaced what this key is in
                continue
            if data.draw(st.integers(0, 5), label="delete") == 0:
                node.pop(where[-1], None)
            else:
                node[where[-1]] = data.draw(JUNK, label=str(where))
        else:
            table = data.draw(st.sampled_from(sorted(STUDY_TABLES)), label="table")
            key = data.draw(st.sampled_from(STUDY_TABLES[table]), label="key")
            put(config, (*table.split("."), key), data.draw(JUNK, label=f"{table}.{key}"))
    (folder / "s.toml").write_text(_toml(scenario))
    try:
        loaded = config_from_dict(config, file)
    except ConfigError as exc:
        text = str(exc)
        assert "\n" not in text and (text.startswith(f"{file}: ") or text.startswith(f"{folder / 's.toml'}: ")), text
        event("refused")
        return
    event("loaded and played")
    _play_the_first_steps(loaded)


def _toml(data: dict) -> str:
    """A scenario dict as TOML (the fuzzed values included; NaN and infinities as TOML spells them)."""
    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float):
            return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        if isinstance(v, int):
            return str(v)
        if isinstance(v, str):
            return _string(v)
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{_key(k)} = {value(x)}" for k, x in v.items()) + "}"
        raise TypeError(v)

    lines = [f"{_key(k)} = {value(v)}" for k, v in data.items() if k != "landmark"]
    if "landmark" in data:
        landmarks = data["landmark"]
        if isinstance(landmarks, list) and all(isinstance(t, dict) for t in landmarks) and landmarks:
            for table in landmarks:
                lines += ["[[landmark]]"] + [f"{_key(k)} = {value(v)}" for k, v in table.items()]
        else:
            lines.insert(0, f"landmark = {value(landmarks)}")
    return "\n".join(lines) + "\n"


def _string(text: str) -> str:
    """A TOML basic string of ``text`` (every character outside printable ASCII escaped)."""
    return '"' + "".join(ch if " " <= ch <= "~" and ch not in '"\\' else
                         f"\\u{ord(ch):04x}" if ord(ch) < 0x10000 else f"\\U{ord(ch):08x}" for ch in text) + '"'


def _key(k: str) -> str:
    return k if k and k.isascii() and all(ch.isalnum() or ch in "_-" for ch in k) else _string(k)
