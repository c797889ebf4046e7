"""The ``gazefg`` command line. Each subcommand lives in its own module, listed in
:data:`COMMANDS`.

A subcommand module provides ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int``. Errors a user can cause (:class:`~gazefg.errors.GazefgError`) print as one
line and exit with 2; the traceback is shown only with ``GAZEFG_DEBUG=1``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from .errors import GazefgError
from .signals import Terminated, exit_code, stop_on_signals

__all__ = ["main", "COMMANDS"]

#: subcommand → module providing HELP, add_arguments(parser), run(args).
COMMANDS: dict[str, str] = {
    "run": "gazefg.commands.run",
    "study": "gazefg.commands.study",
    "plot": "gazefg.commands.plot",
    "detect": "gazefg.commands.detect",
    "robot": "gazefg.commands.robot",
    "log": "gazefg.commands.log",
    "calibrate-pan": "gazefg.commands.calibrate_pan",
    "calibrate-camera": "gazefg.commands.calibrate_camera",
}


class _Version(argparse.Action):
    """``--version``: the installed version, looked up only when asked for."""

    def __call__(self, parser, namespace, values, option_string=None):
        from ._version import __version__

        print(f"gazefg {__version__}")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gazefg",
                                     description="Active gaze control of a mobile robot's cameras.")
    parser.add_argument("--version", action=_Version, nargs=0, help="show the version and exit")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(module_name)
        command = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(command)
        command.set_defaults(_run=module.run)
    return parser


def _ascii_fallback() -> None:
    """Let stdout and stderr print what their encoding cannot carry (``PYTHONIOENCODING=ascii``, a C
    locale): tables use ×, ±, —; such characters come out as ``?`` instead of ending the command."""
    for stream in (sys.stdout, sys.stderr):
        encoding = getattr(stream, "encoding", None) or "ascii"
        try:
            "×±—σ²".encode(encoding)
        except (UnicodeEncodeError, LookupError):
            reconfigure = getattr(stream, "reconfigure", None)
            if reconfigure is not None:
                reconfigure(errors="replace")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``gazefg`` console script; returns the process exit code.

    SIGINT and SIGTERM stop any command like Ctrl-C (:mod:`gazefg.signals`): exit 130 and 143.
    """
    _ascii_fallback()
    args = build_parser().parse_args(argv)
    with stop_on_signals():
        try:
            code = int(args._run(args) or 0)
            sys.stdout.flush()  # here, so a reader that went away (``| head``) is caught below
            return code
        except BrokenPipeError:
            # The reader has what it wanted: no error, and no second one when Python flushes at
            # exit.
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 0
        except (GazefgError, OSError) as exc:  # OSError: reading or writing a file (a full disk...)
            if os.environ.get("GAZEFG_DEBUG"):
                raise
            where = f"{exc.filename}: " if isinstance(exc, OSError) and exc.filename else ""
            what = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
            print(f"gazefg: error: {where}{what}", file=sys.stderr)
            return 2
        except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (Terminated)
            what = "terminated" if isinstance(exc, Terminated) else "interrupted"
            print(f"gazefg: {what}", file=sys.stderr)
            return exit_code(exc)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
