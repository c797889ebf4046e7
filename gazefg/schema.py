"""The typed TOML reader every config file goes through: study configs, scenario files, robot configs.

A table of a file is described by a frozen dataclass (a *section*): each field's type says what the
key holds, its default is the value when the key is absent (no default: the key is required), and an
:class:`Check` in its ``Annotated`` type says what else the value must satisfy — bounds, a length, a
rule — and what it is (for the message a missing key gets)::

    @dataclass(frozen=True)
    class NavigationConfig:
        speed: Annotated[float, Check(gt=0, unit="m/s")] = 0.1
        kp: NonNegative = 2.0

:func:`read_section` turns a parsed table into such a dataclass. A registered part's table (its
constructor keywords, :func:`part_params`) is read the same way from the constructor's signature,
so a bound declared on a constructor parameter (``samples: Count = 10``) is checked when the file is
loaded, by :meth:`~gazefg.registry.Registry.make` and by a constructor marked :func:`checked`.

Every problem is a :class:`~gazefg.errors.ConfigError` naming the file and the dotted key, with a
"did you mean" for a misspelt key, in one line. Bounds are declared once, where the field or the
parameter is; there is no second check of the same value elsewhere.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
import numbers
import types
import typing
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Annotated, Any

from .errors import ConfigError
from .registry import Registry, did_you_mean

__all__ = [
    "Check", "Count", "Positive", "NonNegative", "NonNegativeInt", "Probability", "coerce", "read_section",
    "check_keys", "check_value", "field_check", "part_params", "checked", "one_of", "section_of", "type_name",
]


@dataclass(frozen=True)
class Check:
    """What a value must satisfy besides its type, declared in its ``Annotated`` type.

    Attributes:
        gt, ge, lt, le: bounds (strict or not) on a number, or on every number of a list.
        length: the number of entries of a list.
        rule: ``rule(value) -> problem | None`` for what bounds cannot say (a covariance is
            positive definite, names are unique); the message is ``"{problem}, got {value}"``.
        unit: appended to a bound in messages (``"m"``, ``"degrees"``).
        what: what the key holds, for the message a missing key gets (``"the rosbridge host"``).
    """

    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    length: int | None = None
    rule: Callable[[Any], str | None] | None = None
    unit: str = ""
    what: str = ""

    def bound_text(self, integer: bool) -> str:
        """The bounds as a phrase: ``"> 0"``, ``"an integer >= 1"``, ``"in (0, 360] degrees"``."""
        low = ("(", self.gt) if self.gt is not None else ("[", self.ge) if self.ge is not None else None
        high = (")", self.lt) if self.lt is not None else ("]", self.le) if self.le is not None else None
        if low and high:
            text = f"in {low[0]}{low[1]:g}, {high[1]:g}{high[0]}"
        elif low:
            text = f"{'>' if low[0] == '(' else '>='} {low[1]:g}"
        elif high:
            text = f"{'<' if high[0] == ')' else '<='} {high[1]:g}"
        else:
            return ""
        text = f"an integer {text}" if integer else text
        return f"{text} {self.unit}" if self.unit else text

    def problem(self, value: Any, integer: bool) -> str | None:
        """What is wrong with an already typed ``value`` (None if nothing)."""
        if self.length is not None and len(value) != self.length:
            return f"must have {self.length} entries"
        numbers = value if isinstance(value, list) else [value]
        if any(isinstance(x, (int, float)) and not _within(x, self) for x in numbers):
            return f"must be {self.bound_text(integer)}"
        return self.rule(value) if self.rule is not None else None


def _within(x: float, c: Check) -> bool:
    return ((c.gt is None or x > c.gt) and (c.ge is None or x >= c.ge)
            and (c.lt is None or x < c.lt) and (c.le is None or x <= c.le))


def one_of(*allowed: str, what: str = "") -> Check:
    """A :class:`Check` that a string is one of ``allowed`` (``"must be 'mean' or 'peak'"``)."""
    names = " or ".join(repr(a) for a in allowed)
    return Check(rule=lambda v: None if v in allowed else f"must be {names}", what=what)


#: common annotated types
Positive = Annotated[float, Check(gt=0)]
NonNegative = Annotated[float, Check(ge=0)]
Count = Annotated[int, Check(ge=1)]
NonNegativeInt = Annotated[int, Check(ge=0)]
Probability = Annotated[float, Check(ge=0, le=1)]


class _Mismatch(ConfigError):
    """The value is not of the type (as opposed to of the type but out of bounds)."""


def type_name(hint: Any) -> str:
    """A type hint as a message says it: ``float``, ``list[float]``, ``int or nothing``."""
    origin = typing.get_origin(hint)
    if hint is Ellipsis:
        return "..."
    if origin is Annotated:
        return type_name(typing.get_args(hint)[0])
    if dataclasses.is_dataclass(hint):
        return "a table"
    if origin is None:
        return "nothing" if hint is type(None) else getattr(hint, "__name__", str(hint))
    if origin is typing.Union or origin is types.UnionType:
        return " or ".join(type_name(a) for a in typing.get_args(hint))
    args = ", ".join(type_name(a) for a in typing.get_args(hint))
    return f"{origin.__name__}[{args}]"


def _base(hint: Any) -> Any:
    return typing.get_args(hint)[0] if typing.get_origin(hint) is Annotated else hint


def coerce(value: Any, hint: Any, key: str, file: str | None = None) -> Any:
    """``value`` (parsed TOML) as the type ``hint`` names, checked against the :class:`Check` of an
    ``Annotated`` hint; a :class:`ConfigError` naming ``file`` and ``key`` if it is not.

    Numbers: ``float`` takes an integer too and must be finite; ``int`` and ``float`` never take a
    bool. Lists and tuples are TOML arrays (``tuple[X, ...]`` any length, ``tuple[X, Y]`` item by
    item), checked entry by entry (``key[i]``); ``dict[str, X]`` a table, key by key; a dataclass a
    table read by :func:`read_section` (an array of tables is numbered from 1, ``camera[1]``, as a
    reader counts them).
    """
    if typing.get_origin(hint) is Annotated:
        base, *extras = typing.get_args(hint)
        out = coerce(value, base, key, file)
        integer = _base(base) is int
        for extra in extras:
            if isinstance(extra, Check) and out is not None:
                problem = extra.problem(out, integer)
                if problem:
                    raise ConfigError(f"{problem}, got {value!r}", file=file, key=key)
        return out
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    bad = _Mismatch(f"must be {type_name(hint)}, got {value!r}", file=file, key=key)
    if hint is inspect.Parameter.empty or hint is Any:
        return value
    if origin is typing.Union or origin is types.UnionType:
        for option in args:  # the first option of the value's type; its bounds decide
            try:
                return coerce(value, option, key, file)
            except _Mismatch:
                continue
        raise bad
    if hint in (type(None), bool, str):  # as TOML gives them (TOML has no null: None only as a default)
        if isinstance(value, hint):
            return value
        raise bad
    if hint is int:
        if isinstance(value, numbers.Integral) and not isinstance(value, bool):
            return int(value)
        raise bad
    if hint is float:
        if isinstance(value, numbers.Real) and not isinstance(value, bool):
            if not math.isfinite(value):
                raise ConfigError(f"must be finite, got {value!r}", file=file, key=key)
            return float(value)
        raise bad
    if origin is list:
        if not isinstance(value, list):
            raise bad
        item = args[0] if args else Any
        first = 1 if dataclasses.is_dataclass(_base(item)) else 0  # [[table]] arrays count from 1, as a reader does
        return [coerce(v, item, f"{key}[{i}]", file) for i, v in enumerate(value, start=first)]
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise bad
        if len(args) == 2 and args[1] is Ellipsis:
            items = [args[0]] * len(value)
        else:
            if len(value) != len(args):
                raise ConfigError(f"must have {len(args)} entries ({type_name(hint)}), got {value!r}",
                                  file=file, key=key)
            items = list(args)
        return [coerce(v, item, f"{key}[{i}]", file) for i, (v, item) in enumerate(zip(value, items))]
    if origin is dict:
        if not isinstance(value, dict):
            raise bad
        return {k: coerce(v, args[1], f"{key}.{k}", file) for k, v in value.items()}
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            raise _Mismatch("must be a table", file=file, key=key)
        return read_section(hint, value, file, key)
    raise bad


def check_keys(data: dict, allowed: Iterable[str], file: str | None, prefix: str, what: str = "key") -> None:
    """A :class:`ConfigError` for the first key of ``data`` not in ``allowed``, with "did you mean"."""
    allowed = list(allowed)
    for key in data:
        if key not in allowed:
            raise ConfigError(f"unknown {what}{did_you_mean(key, allowed)}; allowed: {', '.join(allowed)}",
                              file=file, key=f"{prefix}.{key}" if prefix else key)


def read_section(cls: type, data: Any, file: str | None, prefix: str, *, ignore: Iterable[str] = (),
                 also_allowed: Iterable[str] = ()):
    """The dataclass ``cls`` read from the table ``data`` found at key ``prefix`` of ``file``.

    Keys in ``ignore`` are left for the caller; ``also_allowed`` are keys another section reads from
    the same table (listed as allowed in the message an unknown key gets).
    """
    if not isinstance(data, dict):
        raise ConfigError("must be a table", file=file, key=prefix or None)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    ignore = set(ignore)
    check_keys({k: v for k, v in data.items() if k not in ignore}, [*fields, *also_allowed], file, prefix)
    hints = typing.get_type_hints(cls, include_extras=True)
    values = {}
    for name, f in fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                what = field_check(hints[name]).what
                raise ConfigError("is missing" + (f" ({what})" if what else ""), file=file, key=key)
            continue
        values[name] = coerce(data[name], hints[name], key, file)
    return cls(**values)


def field_check(hint: Any) -> Check:
    """The :class:`Check` of an ``Annotated`` hint (an empty one if it has none)."""
    if typing.get_origin(hint) is Annotated:
        return next((e for e in typing.get_args(hint)[1:] if isinstance(e, Check)), Check())
    return Check()


def check_value(cls: type, name: str, value: Any, key: str) -> Any:
    """``value`` checked as field ``name`` of section ``cls`` (type and :class:`Check`), for a value
    that arrives another way (a command-line option ``key`` overriding the config)."""
    return coerce(value, typing.get_type_hints(cls, include_extras=True)[name], key)


def part_params(registry: Registry, name: str, params: Any, file: str | None, at: str,
                sources: dict[str, str] | None = None) -> dict[str, Any]:
    """The parameters of part ``name`` (a table read at key ``at``), each a typed, checked constructor
    keyword; ``sources`` says where the file sets the caller's context keywords (for the message a
    misplaced one gets)."""
    try:
        cls = registry.cls(name)
    except ConfigError as exc:
        raise exc.within(file, at) from None
    if not isinstance(params, dict):
        raise ConfigError("must be a table of parameters", file=file, key=at)
    try:
        registry.check_params(name, params, sources)
    except ConfigError as exc:
        raise exc.within(file, at) from None
    hints = _parameter_hints(cls)
    return {k: coerce(v, hints.get(k, Any), f"{at}.{k}", file) for k, v in params.items()}


def _parameter_hints(cls: type) -> dict[str, Any]:
    init = cls.__init__
    return typing.get_type_hints(getattr(init, "__wrapped__", init), include_extras=True)


def section_of(cls: type, name: str, *, context: Iterable[str] = (), doc: str | None = None) -> type:
    """A section (frozen dataclass) whose fields are the keyword parameters of ``cls``'s constructor,
    minus the caller's ``context``, with their annotated types and defaults: a table of a file that
    holds exactly what the constructor takes, declared once — in the constructor's signature."""
    hints = _parameter_hints(cls)
    context = set(context)
    fields = [(p.name, hints.get(p.name, Any), dataclasses.field(default=p.default))
              if p.default is not inspect.Parameter.empty else (p.name, hints.get(p.name, Any))
              for p in inspect.signature(cls).parameters.values()
              if p.name not in context and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
    section = dataclasses.make_dataclass(name, fields, frozen=True)
    section.__module__ = cls.__module__  # where pickle (a process pool) finds it
    section.__doc__ = doc or f"The keyword parameters of :class:`{cls.__module__}.{cls.__qualname__}`."
    return section


def _has_check(hint: Any) -> bool:
    """Whether ``hint`` holds a :class:`Check` anywhere (``Count | None`` does)."""
    if typing.get_origin(hint) is Annotated:
        return True
    return any(_has_check(a) for a in typing.get_args(hint))


def checked(cls: type) -> type:
    """Class decorator: the constructor checks the arguments of its ``Annotated`` parameters (type
    and :class:`Check`) before it runs, raising a :class:`ConfigError` keyed by the parameter — the
    one check of those parameters, whoever builds the part (a config, a registry, a script). The
    arguments are passed on as given."""
    init = cls.__init__
    plan: list = []  # (signature, annotated hints), read at the first call: names may be defined later

    @functools.wraps(init)
    def __init__(self, *args, **kwargs):
        if not plan:
            hints = typing.get_type_hints(init, include_extras=True)
            plan.append((inspect.signature(init), {n: h for n, h in hints.items() if _has_check(h)}))
        signature, annotated = plan[0]
        bound = signature.bind(self, *args, **kwargs)
        for name, hint in annotated.items():
            if name in bound.arguments:
                coerce(bound.arguments[name], hint, name)
        init(self, *args, **kwargs)

    cls.__init__ = __init__
    return cls
