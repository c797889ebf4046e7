"""The schema layer: typed coercion, bounds declared once (on a section's field or a constructor's
parameter), one-line errors naming file and key."""

from dataclasses import dataclass, field
from typing import Annotated

import pytest

from gazefg.errors import ConfigError
from gazefg.schema import Check, Count, NonNegative, Positive, check_value, checked, coerce, read_section, section_of


def test_tuple_parameters_are_checked_item_by_item():
    assert coerce([1, "a"], tuple[int, str], "k", "f.toml") == [1, "a"]
    with pytest.raises(ConfigError, match=r"f\.toml: k\[0\]: must be int, got 'a'"):
        coerce(["a", 1], tuple[int, str], "k", "f.toml")
    with pytest.raises(ConfigError, match=r"k: must have 2 entries \(tuple\[int, str\]\), got \[1\]"):
        coerce([1], tuple[int, str], "k", "f.toml")
    assert coerce([1, 2, 3], tuple[float, ...], "k", None) == [1.0, 2.0, 3.0]
    with pytest.raises(ConfigError, match=r"k\[2\]: must be float"):
        coerce([1, 2, "x"], tuple[float, ...], "k", None)


@pytest.mark.parametrize("value, hint, message", [
    (True, int, "must be int, got True"),  # TOML's true is no number
    (float("inf"), float, "must be finite, got inf"),
    (0, Positive, "must be > 0, got 0"),
    (-1.0, NonNegative, "must be >= 0, got -1.0"),
    (0, Count, "must be an integer >= 1, got 0"),
    (400, Annotated[float, Check(gt=0, le=360, unit="degrees")], r"must be in \(0, 360\] degrees, got 400"),
    (0, Annotated[int, Check(ge=1, le=10)], r"must be an integer in \[1, 10\], got 0"),  # says it is a count
    ([1.0, -2.0], Annotated[list[float], Check(gt=0)], r"must be > 0, got \[1.0, -2.0\]"),
    ([1.0], Annotated[list[float], Check(length=2)], r"must have 2 entries, got \[1.0\]"),
    (0, Count | None, "must be an integer >= 1, got 0"),  # the bound of the option the value's type picks
    ("x", Count | None, "must be int or nothing, got 'x'"),
    (3, Annotated[int, Check(rule=lambda v: None if v % 2 == 0 else "must be even")], "must be even, got 3"),
])
def test_types_and_bounds(value, hint, message):
    with pytest.raises(ConfigError, match=rf"^f\.toml: a\.k: {message}$"):
        coerce(value, hint, "a.k", "f.toml")


def test_values_that_pass_come_back_typed():
    assert coerce(3, Positive, "k") == 3.0 and isinstance(coerce(3, Positive, "k"), float)
    assert coerce(None, Count | None, "k") is None and coerce(2, Count | None, "k") == 2
    assert coerce({"a": [1, 2]}, dict[str, list[float]], "k") == {"a": [1.0, 2.0]}


@dataclass(frozen=True)
class _Inner:
    host: Annotated[str, Check(what="the host to connect to")]
    port: Annotated[int, Check(gt=0, lt=65536)] = 9090


@dataclass(frozen=True)
class _Outer:
    rate_hz: Positive = 10.0
    link: _Inner | None = None
    servers: list[_Inner] = field(default_factory=list)


def test_sections_name_the_key_of_every_problem():
    outer = read_section(_Outer, {"rate_hz": 5, "link": {"host": "a"}, "servers": [{"host": "b", "port": 1}]},
                         "r.toml", "top")
    assert outer == _Outer(5.0, _Inner("a"), [_Inner("b", 1)])
    cases = [
        ({"rate_hz": 5, "colour": 1}, r"top\.colour: unknown key; allowed: rate_hz, link, servers"),
        ({"rat_hz": 5}, r"top\.rat_hz: unknown key \(did you mean 'rate_hz'\?\)"),
        ({"link": {}}, r"top\.link\.host: is missing \(the host to connect to\)"),
        ({"link": 3}, r"top\.link: must be a table or nothing, got 3"),
        ({"servers": [{"host": "b"}, {"host": "c", "port": 0}]}, r"top\.servers\[2\]\.port: must be an integer in \(0, 65536\), got 0"),
        ({"rate_hz": -1}, r"top\.rate_hz: must be > 0, got -1"),
    ]
    for data, message in cases:
        with pytest.raises(ConfigError, match=rf"^r\.toml: {message}"):
            read_section(_Outer, data, "r.toml", "top")
    with pytest.raises(ConfigError, match=r"^r\.toml: top: must be a table$"):
        read_section(_Outer, [1], "r.toml", "top")


def test_a_value_from_the_command_line_is_checked_as_its_field():
    assert check_value(_Outer, "rate_hz", 2, "--rate") == 2.0
    with pytest.raises(ConfigError, match=r"^--rate: must be > 0, got 0$"):
        check_value(_Outer, "rate_hz", 0, "--rate")


@checked
class _Part:
    def __init__(self, name: str, size: Count = 3, scale: Positive = 1.0, anything=None, limit: Count | None = None):
        self.size, self.scale = size, scale


def test_a_checked_constructor_checks_its_annotated_parameters_and_passes_them_on_as_given():
    part = _Part("p", 4, scale=2)
    assert (part.size, part.scale) == (4, 2) and isinstance(part.scale, int)
    with pytest.raises(ConfigError, match=r"^size: must be an integer >= 1, got 0$"):
        _Part("p", 0)
    with pytest.raises(ConfigError, match=r"^scale: must be > 0, got -2$"):
        _Part("p", scale=-2)
    with pytest.raises(ConfigError, match=r"^limit: must be an integer >= 1, got 0$"):
        _Part("p", limit=0)  # the bound of an optional parameter
    _Part("p", anything=object(), limit=None)  # unannotated: not checked; None: allowed


def test_a_section_of_a_constructor_holds_its_keywords_types_and_bounds():
    section = section_of(_Part, "PartSection", context=("name",))
    assert [f for f in section.__dataclass_fields__] == ["size", "scale", "anything", "limit"]
    assert read_section(section, {"size": 2}, "f.toml", "part") == section(size=2)
    with pytest.raises(ConfigError, match=r"^f\.toml: part\.scale: must be > 0, got 0$"):
        read_section(section, {"scale": 0}, "f.toml", "part")
    with pytest.raises(ConfigError, match=r"part\.name: unknown key"):
        read_section(section, {"name": "x"}, "f.toml", "part")
