"""The package's exceptions: one base class, a few kinds, messages that say what and where.

Anything a user can cause (a config, a file, a device, a bad number in a belief) raises one of these;
the CLI prints the message as one line and exits non-zero, without a traceback.
"""

from __future__ import annotations

__all__ = ["GazefgError", "ConfigError", "EstimatorError", "DeviceError", "StudyError", "one_line"]


class GazefgError(Exception):
    """Base class of every error gazefg raises on purpose."""


def one_line(text: str) -> str:
    """``text`` with every character that is not printable (a newline, a terminal escape, a line
    separator) shown escaped, as ``repr`` would: a file or key name can hold any of them, and an error
    that names it must stay one line."""
    return "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in text)


class ConfigError(GazefgError, ValueError):
    """A config or scenario file is missing, malformed, or holds a bad value.

    The message names the file, the key (dotted path) and what is allowed, in one line (characters
    that are not printable, which a file or key name may hold, are shown escaped: :func:`one_line`).
    """

    def within(self, file: str | None, prefix: str | None = None) -> ConfigError:
        """The same error located in ``file`` under the table ``prefix`` (keeps a more specific key)."""
        key = ".".join(k for k in (prefix, self.key) if k) or None
        return ConfigError(self.message, file=file or self.file, key=key)

    def __init__(self, message: str, *, file: str | None = None, key: str | None = None):
        self.message = message
        self.file = file
        self.key = key
        where = ": ".join(part for part in (file, key) if part)
        super().__init__(one_line(f"{where}: {message}" if where else message))


class EstimatorError(GazefgError, ValueError):
    """An estimator was given, or arrived at, an unusable belief (NaN, non-PSD covariance, ...)."""


class DeviceError(GazefgError, RuntimeError):
    """A device (camera, servo, base) failed or stopped answering."""


class StudyError(GazefgError, RuntimeError):
    """A study cannot run as asked (output directory conflicts, resume mismatch, ...)."""
