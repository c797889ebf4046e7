"""``gazefg log summary FILE``: what happened in a run, read back from its MCAP log."""

from __future__ import annotations

import argparse

HELP = "read run logs (MCAP): `gazefg log summary FILE`"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="log_command", required=True, metavar="ACTION")
    summary = sub.add_parser("summary", help="steps, modes, detections, latency and faults of a run")
    summary.add_argument("files", nargs="+", help="MCAP log files")


def run(args: argparse.Namespace) -> int:
    from ..hw.mcaplog import read_log, summarize

    for k, path in enumerate(args.files):
        if k:
            print()
        print(summarize(read_log(path), path))
    return 0
