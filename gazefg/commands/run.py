"""``gazefg run CONFIG --scenario S --policy P --seed N --out DIR``: one episode, with its tables and figures."""

from __future__ import annotations

import argparse

from .plot import add_report_arguments

HELP = "run one episode of a study config and write its steps, summary and figures"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", help="study config (TOML), e.g. studies/paper.toml")
    parser.add_argument("--scenario", help="scenario name (default: the config's first)")
    parser.add_argument("--policy", help="policy name (default: the config's first)")
    parser.add_argument("--estimator", help="estimator name (default: the config's first)")
    parser.add_argument("--seed", type=int, default=0, help="the episode's seed (default 0)")
    parser.add_argument("--steps", type=int, help="number of steps (default: the config's)")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--overwrite", action="store_true", help="discard results already in --out")
    add_report_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..config import StudySection, load_config, single_run
    from ..errors import StudyError
    from ..reporting import load_results
    from ..schema import check_value
    from ..study import META_FILE, RunSpec, run_study
    from .plot import drawing_pool, figure_groups, report

    figures = figure_groups(args.figures)
    check_value(StudySection, "seed", args.seed, "--seed")
    if (Path(args.out) / META_FILE).exists() and not args.overwrite:
        raise StudyError(f"{args.out} already holds results; pass --overwrite to replace them")
    config = single_run(load_config(args.config), scenario=args.scenario, policy=args.policy,
                        estimator=args.estimator, steps=args.steps)
    spec = RunSpec(config.scenarios[0].name, config.study.policies[0], config.study.estimators[0], 0, args.seed)
    run_study(config, args.out, overwrite=args.overwrite, executor="inline", progress=False, specs=[spec])
    with drawing_pool(figures, args.out) as pool:
        report(load_results(args.out), figures, args.pdf, args.csv, pool)
    return 0
