"""``gazefg study CONFIG --out DIR``: run a whole study, print its table, write tables and figures."""

from __future__ import annotations

import argparse
import sys

from .plot import add_report_arguments

HELP = "run a study (scenarios × policies × estimators × runs) into an output directory"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", help="study config (TOML), e.g. studies/paper.toml")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--runs", type=int, help="runs per scenario, policy and estimator (default: the config's)")
    parser.add_argument("--seed", type=int, help="study seed (default: the config's)")
    parser.add_argument("--resume", action="store_true", help="continue a study in --out, skipping finished runs")
    parser.add_argument("--overwrite", action="store_true", help="discard results already in --out")
    parser.add_argument("--executor", help="inline | process (default) | distributed (default with --scheduler)")
    parser.add_argument("--jobs", type=int,
                        help="worker processes (default: one per core; at most one per run and 2 per core)")
    parser.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask cluster, e.g. tcp://host:8786")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_report_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from ..cluster import check_scheduler_address
    from ..config import load_config
    from ..errors import ConfigError, StudyError
    from ..reporting import load_results
    from ..signals import Terminated, exit_code
    from ..study import EXECUTORS, plan_runs, run_study, worker_count
    from .plot import drawing_pool, figure_groups, report

    figures = figure_groups(args.figures)
    if args.resume and args.overwrite:
        raise StudyError("--resume and --overwrite contradict each other; choose one")
    executor = args.executor or ("distributed" if args.scheduler else "process")
    try:  # the options first, each error naming its option, before the config is even read
        accepted = EXECUTORS.params(executor)
    except ConfigError as exc:
        raise ConfigError(exc.message, key="--executor") from None
    if args.scheduler is not None and "scheduler" not in accepted:
        raise ConfigError(f"executor {executor!r} runs no cluster; use --executor distributed", key="--scheduler")
    if args.jobs is not None and args.jobs < 1:
        raise ConfigError(f"must be >= 1, got {args.jobs}", key="--jobs")
    if args.scheduler is not None:
        check_scheduler_address(args.scheduler)
    config = load_config(args.config)
    jobs = args.jobs
    if jobs is not None and executor == "process":
        jobs, why = worker_count(jobs, len(plan_runs(config, args.runs, args.seed)))
        if why is not None:
            print(f"gazefg: warning: --jobs {args.jobs} for {why}", file=sys.stderr)
    try:
        run_study(config, args.out, runs=args.runs, seed=args.seed, resume=args.resume, overwrite=args.overwrite,
                  executor=executor, jobs=jobs, progress=not args.no_progress, scheduler=args.scheduler)
    except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM (gazefg.signals)
        what = "terminated" if isinstance(exc, Terminated) else "interrupted"
        print(f"gazefg: {what}; finished runs are kept in {args.out} — rerun with --resume to continue",
              file=sys.stderr)
        return exit_code(exc)
    with drawing_pool(figures, args.out) as pool:
        report(load_results(args.out), figures, args.pdf, args.csv, pool)
    return 0
