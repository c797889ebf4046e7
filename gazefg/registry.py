"""Name → class tables for the pluggable parts, imported lazily, with "did you mean" on a typo.

Modelled on Gymnasium's registration: a config names a part, the registry imports and builds exactly
that, and a constructor's keyword parameters are the part's config keys (scikit-learn style).
"""

from __future__ import annotations

import difflib
import importlib
import inspect
from typing import Any

from .errors import ConfigError

__all__ = ["Registry", "did_you_mean"]


def did_you_mean(word: str, choices) -> str:
    """`` (did you mean 'x'?)`` for the closest of ``choices``, or an empty string."""
    choices = [str(c) for c in choices]
    lowered = {c.lower(): c for c in choices}
    close = difflib.get_close_matches(str(word).lower(), list(lowered), n=1)
    return f" (did you mean {lowered[close[0]]!r}?)" if close else ""


class Registry:
    """A table from names to ``"module:Class"`` targets of one kind of part.

    Args:
        kind: what the parts are, for messages (``"estimator"``, ``"policy"``, ``"world"``).
        table: name → ``"package.module:Class"``.
        context: constructor parameters the caller supplies itself (not config keys), e.g. ``rig``.
    """

    def __init__(self, kind: str, table: dict[str, str], context: tuple[str, ...] = ()):
        self.kind = kind
        self.table = table
        self.context = context

    def names(self) -> tuple[str, ...]:
        return tuple(self.table)

    def cls(self, name: str) -> type:
        """The class registered as ``name``."""
        try:
            target = self.table[name]
        except KeyError:
            raise ConfigError(
                f"unknown {self.kind} {name!r}{did_you_mean(name, self.table)}; registered: {', '.join(self.table)}"
            ) from None
        module, attr = target.split(":")
        return getattr(importlib.import_module(module), attr)

    def params(self, name: str) -> dict[str, inspect.Parameter]:
        """The config keys of ``name``: its constructor's parameters minus the caller's context."""
        params = dict(inspect.signature(self.cls(name)).parameters)
        for key in self.context:
            params.pop(key, None)
        return params

    def check_params(self, name: str, params: dict[str, Any], sources: dict[str, str] | None = None, *,
                     also_suggest: tuple[str, ...] = ()) -> None:
        """Raise a :class:`ConfigError` naming the first key ``name`` does not take.

        A key that is one of the caller's ``context`` names is not a config key of the part: the
        message says where it is set instead (``sources``: context name → where, e.g.
        ``"[motion] control_var"``). Suggestions ("did you mean") come from the config keys, and from
        ``also_suggest`` (:meth:`make` adds the context keywords, which its caller may pass).
        """
        allowed = self.params(name)
        keys = f"its config keys are {', '.join(allowed) or 'none'}"
        for key in params:
            if key in allowed:
                continue
            if key in self.context:
                where = (sources or {}).get(key)
                raise ConfigError(
                    f"{self.kind} {name!r} takes {key!r} from "
                    f"{where if where else 'the caller'}, not from its own table; {keys}",
                    key=key,
                )
            hint = did_you_mean(key, [*allowed, *also_suggest])
            raise ConfigError(f"{self.kind} {name!r} has no parameter {key!r}{hint}; {keys}", key=key)

    def make(self, name: str, *args: Any, **kwargs: Any) -> Any:
        """Build ``name`` from positional ``args``, the caller's context keywords (passed where the
        constructor takes them) and its config keys (all of which it must take)."""
        cls = self.cls(name)
        accepted = inspect.signature(cls).parameters
        context = {k: kwargs.pop(k) for k in self.context if k in kwargs}
        self.check_params(name, kwargs, also_suggest=self.context)
        return cls(*args, **{k: v for k, v in context.items() if k in accepted}, **kwargs)
