"""``gazefg plot DIR``: re-draw a study's figures and tables from its saved results."""

from __future__ import annotations

import argparse
import contextlib
import sys

HELP = "re-draw the figures and tables of a study from its saved results"

#: The figure groups ``--figures`` can name: the study's figures, and the estimator comparison's.
FIGURE_GROUPS = ("trajectories", "entropy", "modes", "comparison")


def add_report_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of the tables and figures a command writes (``study``, ``run``, ``plot``)."""
    parser.add_argument("--figures", default="all", metavar="LIST",
                        help=f"figures to draw: all (default), none, or a comma-separated list of "
                             f"{', '.join(FIGURE_GROUPS)}")
    parser.add_argument("--pdf", action="store_true",
                        help="also write the paper's figures (trajectories, entropy, modes) as PDF")
    parser.add_argument("--csv", action="store_true",
                        help="also write the step table as OUT/steps.csv (it is OUT/steps.parquet)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", help="a study's output directory")
    add_report_arguments(parser)


def figure_groups(text: str) -> frozenset[str]:
    """The groups ``--figures`` names; an unknown one is a :class:`~gazefg.errors.ConfigError`
    naming the option."""
    from ..errors import ConfigError
    from ..registry import did_you_mean

    words = [w.strip() for w in text.split(",") if w.strip()]
    if words == ["all"]:
        return frozenset(FIGURE_GROUPS)
    if words == ["none"]:
        return frozenset()
    for word in words:
        if word not in FIGURE_GROUPS:
            raise ConfigError(f"unknown figure {word!r}{did_you_mean(word, FIGURE_GROUPS)}; choose all, none or "
                              f"from {', '.join(FIGURE_GROUPS)}", key="--figures")
    return frozenset(words)


def drawing_pool(figures: frozenset[str], out=None):
    """The processes that will draw ``figures`` of the study in ``out``, started now (so that their
    start overlaps the reading of the results); a pool drawing nothing if no figure is asked for."""
    from ..reporting.figures import DrawingPool

    return DrawingPool(None if figures else 1, preload=out if figures else None)


def report(results, figures: frozenset[str] = frozenset(FIGURE_GROUPS), pdf: bool = False,
           csv: bool = False, pool=None) -> None:
    """Write tables and the ``figures`` asked for next to the results (PNG; the paper's figures also
    as PDF if ``pdf``; drawn by ``pool``, a :class:`~gazefg.reporting.figures.DrawingPool`, default
    one per core), the step table as CSV too if ``csv``, then print the summary table (files first:
    a reader that stops early, ``| head``, must not cost them). The figures are drawn while the
    tables are computed, written and rendered."""
    from ..reporting.figures import DrawingPool, figure_drawings
    from ..reporting.results import write_steps_csv
    from ..reporting.tables import group_table, table_text, write_tables

    owned = DrawingPool(None if figures else 1) if pool is None else contextlib.nullcontext(pool)
    with owned as pool:
        waits = []
        if figures - {"comparison"}:
            waits.append(pool.start(figure_drawings(results, pdf=pdf, only=figures)))
        rows = group_table(results)
        text = ""
        if len(results.estimators()) > 1:  # several estimators: compare them
            from ..reporting import compare

            compared = compare.comparison_table(results, rows)
            if "comparison" in figures:
                waits.append(pool.start(compare.comparison_drawings(results, compared)))
            written = compare.write_comparison(results, compared)
            text += compare.comparison_text(results, compared)
        else:
            written = []
        written[:0] = write_tables(results, rows)
        if csv:
            written.append(write_steps_csv(results.out))
        text += table_text(results, rows)
        for wait in waits:
            written += wait()
    sys.stdout.write(text)
    print(f"wrote {len(written)} files under {results.out} (tables/, figures/)")


def run(args: argparse.Namespace) -> int:
    figures = figure_groups(args.figures)
    from ..reporting import load_results  # first: the drawing process inherits what it imports

    with drawing_pool(figures, args.out) as pool:
        report(load_results(args.out), figures, args.pdf, args.csv, pool)
    return 0
