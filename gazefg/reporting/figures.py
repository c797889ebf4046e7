"""The study's figures (matplotlib, PNG; the paper's figures also as PDF on request), drawn from
saved results, and the worker processes that draw them (:class:`DrawingPool`).

Figures are ``matplotlib.figure.Figure`` objects rendered straight to files (no pyplot: no display
on robots, CI or servers, and no pyplot state or import to pay for). matplotlib is imported by the
functions that draw, not with this module: a command that has figures drawn in worker processes
never imports it itself. Each is laid out by
matplotlib's constrained layout (no label clipped at the edge) with its legend outside the axes, off
the data.

The entropy they show is one quantity for every estimator: the sum over the scenario's landmarks of
the differential entropies of their marginal beliefs (:func:`marginal_entropy`), computed from the
saved covariances — the per-landmark EKF's own entropy, and for a joint estimator the like-for-like
counterpart of its joint entropy (which is lower by the information its landmarks share).
"""

from __future__ import annotations

import functools
import io
import math
import multiprocessing
import os
from collections.abc import Callable, Collection
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..files import write_atomic
from ..models import gaussian_entropy
from ..signals import die_with_parent, worker_signals
from .results import Results

if TYPE_CHECKING:
    from matplotlib.figure import Figure
    from matplotlib.patches import Ellipse

__all__ = ["FIGURES", "Drawing", "DrawingPool", "draw", "draw_all", "figure_drawings",
           "trajectories", "entropy", "modes", "confidence_ellipse", "save_figure",
           "marginal_entropy", "student_t_quantile", "ENTROPY_LABEL", "MIN_RUNS_FOR_CI"]

#: The entropy axis of every figure (see the module's docstring).
ENTROPY_LABEL = "Σ of the landmarks' marginal entropies [nats]"

#: Fewest runs for which the entropy figure draws a 95 % confidence band of the mean; with fewer,
#: Student's t quantile makes the band wider than the data (12.7 standard errors for two runs), so
#: each run is drawn instead.
MIN_RUNS_FOR_CI = 5

_STYLE = {"active": ("tab:blue", "-"), "fixed": ("tab:orange", "--"), "random": ("tab:green", ":")}
_LANDMARK_COLOURS = ("tab:red", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive",
                     "tab:cyan")


_ESTIMATOR_LINES = ("-", "--", ":", "-.")


def _style(results: Results, group: tuple[str, str, str], i: int) -> tuple[str, str]:
    """Colour by policy; line style by policy too, or by estimator when a study compares several."""
    colour, line = _STYLE.get(group[1], (f"C{i + 3}", "-."))
    estimators = results.estimators()
    if len(estimators) > 1:
        line = _ESTIMATOR_LINES[estimators.index(group[2]) % len(_ESTIMATOR_LINES)]
    return colour, line


def confidence_ellipse(mean: np.ndarray, cov: np.ndarray, level: float = 0.5, **kwargs) -> Ellipse:
    """The ``level`` confidence ellipse of a 2-D Gaussian (50 % by default, like the paper's
    figures)."""
    from matplotlib.patches import Ellipse

    values, vectors = np.linalg.eigh(cov)
    scale = np.sqrt(-2.0 * math.log1p(-level) * values)  # χ²(2) quantile: −2 ln(1 − level)
    angle_deg = np.degrees(np.arctan2(vectors[1, 1], vectors[0, 1]))
    return Ellipse(tuple(mean), 2 * scale[1], 2 * scale[0], angle=angle_deg, **kwargs)


def marginal_entropy(run: dict[str, np.ndarray], n_landmarks: int) -> np.ndarray:
    """Sum over the landmarks of their marginal differential entropies at each step of a run, nats,
    shape (steps,), from its saved covariances (``l<j>_sxx``, ``l<j>_sxy``, ``l<j>_syy``)."""
    j = range(1, n_landmarks + 1)
    sxx, sxy, syy = (np.stack([run[f"l{i}_{name}"] for i in j], axis=-1)
                     for name in ("sxx", "sxy", "syy"))
    rows = np.stack((sxx, sxy), axis=-1), np.stack((sxy, syy), axis=-1)
    covs = np.stack(rows, axis=-2)  # (T, N, 2, 2)
    return np.sum(gaussian_entropy(covs), axis=-1)


def student_t_quantile(p: float, df: int) -> float:
    """The ``p`` quantile of Student's t distribution with ``df`` (an integer ≥ 1) degrees of
    freedom, ``0.5 < p < 1`` (what ``scipy.stats.t.ppf`` gives, without importing scipy).

    ``P(|T| ≤ √df·tan θ)`` is a finite sum for integer ``df`` (Abramowitz & Stegun 26.7.3–4: odd
    ``df``, (2/π)(θ + sin θ Σ_k c_k cos^(2k+1) θ); even, sin θ Σ_k c_k cos^(2k) θ) and increases
    with θ in (0, π/2), so θ is found by bisection to the last bit."""
    if not (0.5 < p < 1.0) or df < 1 or int(df) != df:
        raise ValueError(f"need 0.5 < p < 1 and an integer df >= 1, got p = {p}, df = {df}")
    df, target = int(df), 2.0 * p - 1.0

    def central(theta: float) -> float:  # P(|T| <= sqrt(df) tan theta)
        c2, s = math.cos(theta) ** 2, math.sin(theta)
        if df % 2:
            term = total = math.cos(theta)
            for k in range(1, (df - 1) // 2):
                term *= c2 * (2 * k) / (2 * k + 1)
                total += term
            return 2.0 / math.pi * (theta + (s * total if df > 1 else 0.0))
        term = total = 1.0
        for k in range(1, df // 2):
            term *= c2 * (2 * k - 1) / (2 * k)
            total += term
        return s * total

    lo, hi = 0.0, math.pi / 2
    while True:
        mid = 0.5 * (lo + hi)
        if not lo < mid < hi:
            return math.sqrt(df) * math.tan(mid)
        lo, hi = (mid, hi) if central(mid) < target else (lo, mid)


def _figure(width_in: float, height_in: float) -> Figure:
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in), layout="constrained")


def save_figure(fig: Figure, path: Path, pdf: bool = False) -> list[Path]:
    """Save ``fig`` as ``path``.png (and .pdf if ``pdf``); the files written.

    The extension is appended, not substituted: a scenario named ``off.v1`` keeps its ``.v1``.
    """
    png, pdf_file = path.with_name(f"{path.name}.png"), path.with_name(f"{path.name}.pdf")
    written = [png, pdf_file] if pdf else [png]
    # rendered in memory, then written atomically (a full disk leaves no half figure)
    for file in written:
        buffer = io.BytesIO()
        # zlib level 1: the same pixels as the default (6), ~10 % more bytes, a third less time
        options = {"dpi": 120, "pil_kwargs": {"compress_level": 1}} if file.suffix == ".png" else {}
        fig.savefig(buffer, format=file.suffix[1:], **options)
        write_atomic(file, buffer.getvalue())
    return written


def trajectories(results: Results, scenario: str, folder: Path, pdf: bool = False) -> list[Path]:
    """True trajectories of every run, both policies, with the priors' 50 % ellipses (paper
    Fig. 3)."""
    sc = results.scenarios[scenario]
    fig = _figure(8.4, 5.6)
    ax = fig.subplots()
    for i, group in enumerate(g for g in results.groups() if g[0] == scenario):
        colour, line = _style(results, group, i)
        for k, run in enumerate(results.runs_of(group)):
            label = f"{group[1]} ({group[2]})" if k == 0 else None
            ax.plot(run["true_x"], run["true_y"], line, color=colour, lw=0.8, alpha=0.5,
                    label=label)
    for j, (true, mean, cov) in enumerate(zip(sc.landmarks, sc.prior_means, sc.prior_covs)):
        c = _LANDMARK_COLOURS[j % len(_LANDMARK_COLOURS)]
        ax.add_patch(confidence_ellipse(mean, cov, fill=False, ls=":", color=c))
        ax.plot(*mean, "o", color=c, mfc="white")
        ax.plot(*true, "D", color=c, label=f"landmark {j + 1}: true (◆), prior mean (○)")
    ax.plot(sc.start[0], sc.start[1], "k^", ms=9, label="start")
    ax.plot([], [], ":", color="0.4", label="prior's 50 % ellipse")
    ax.set_aspect("equal", adjustable="datalim")  # the box keeps its place in the layout
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    counts = sorted({len(results.runs_of(g)) for g in results.groups() if g[0] == scenario})
    runs = " or ".join(map(str, counts)) if counts else "no"
    ax.set_title(f"{scenario}: true trajectories, {runs} run{'s' * (counts != [1])} per policy")
    fig.legend(fontsize=7, loc="outside right upper")
    ax.grid(alpha=0.3)
    return save_figure(fig, folder / f"trajectories_{scenario}", pdf)


def entropy(results: Results, scenario: str, folder: Path, pdf: bool = False) -> list[Path]:
    """The belief's entropy over time (paper Fig. 4), per policy and estimator: the mean over runs
    with its 95 % confidence band (Student's t) from :data:`MIN_RUNS_FOR_CI` runs on, else the mean
    and each run; one run alone is drawn as itself. The legend says which each line is."""
    dt = results.dt
    n = results.scenarios[scenario].n_landmarks
    fig = _figure(8.4, 4.2)
    ax = fig.subplots()
    for i, group in enumerate(g for g in results.groups() if g[0] == scenario):
        runs = results.runs_of(group)
        h = np.array([marginal_entropy(r, n) for r in runs])  # (runs, steps)
        t = runs[0]["t"] * dt
        colour, line = _style(results, group, i)
        name = f"{group[1]} ({group[2]})"
        if len(runs) == 1:
            ax.plot(t, h[0], line, color=colour, label=f"{name}, one run")
            continue
        mean = h.mean(axis=0)
        if len(runs) >= MIN_RUNS_FOR_CI:
            t975 = student_t_quantile(0.975, len(runs) - 1)
            half = t975 * h.std(axis=0, ddof=1) / np.sqrt(len(runs))
            ax.fill_between(t, mean - half, mean + half, color=colour, alpha=0.2, lw=0,
                            label=f"{name}, 95 % CI of the mean")
        else:
            for k, run in enumerate(h):
                ax.plot(t, run, line, color=colour, lw=0.6, alpha=0.45,
                        label=f"{name}, each run" if k == 0 else None)
        ax.plot(t, mean, line, color=colour, lw=1.6, label=f"{name}, mean of {len(runs)} runs")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(ENTROPY_LABEL)
    ax.set_title(f"{scenario}: belief entropy over time ({n} landmarks)")
    fig.legend(fontsize=8, loc="outside right upper")
    ax.grid(alpha=0.3)
    return save_figure(fig, folder / f"entropy_{scenario}", pdf)


def modes(results: Results, scenario: str, folder: Path, run: int = 0,
          pdf: bool = False) -> list[Path]:
    """Camera mode and belief entropy over time for one run of each adaptive policy (paper
    Fig. 6)."""
    names = results.mode_names
    dt = results.dt
    groups = [g for g in results.groups() if g[0] == scenario and g[1] != "fixed"]
    written: list[Path] = []
    for group in groups:
        chosen = [r for r in results.runs_of(group) if int(r["run"][0]) == run]
        if not chosen:
            continue
        r = chosen[0]
        t = r["t"] * dt
        fig = _figure(9.0, 3.8)
        ax = fig.subplots()
        current = r["current"].astype(int)
        done = r["done"].astype(bool)
        for j in np.unique(current):
            span = t[(current == j) & ~done]
            if len(span):
                colour = _LANDMARK_COLOURS[(j - 1) % len(_LANDMARK_COLOURS)]
                ax.axvspan(span[0], span[-1] + dt, color=colour,
                           alpha=0.12, lw=0, label=f"heading to landmark {j}")
        if done.any():
            ax.axvspan(t[done][0], t[-1] + dt, color="0.5", alpha=0.12, lw=0,
                       label="stopped after the last")
        by_mode = all(m in names for m in r["mode"])
        if by_mode:
            index = np.array([names.index(m) for m in r["mode"]])
            ax.step(t, index, where="post", color="k", lw=1.2, label="mode")
            ax.set_yticks(range(len(names)), names)
            ax.set_ylabel("camera mode")
        else:  # continuous gaze: the pan angle of each camera
            for c in range(1, 1 + sum(k.startswith("gaze") and k.endswith("_deg") for k in r)):
                ax.step(t, r[f"gaze{c}_deg"], where="post", lw=1.1, label=f"camera {c} pan")
            ax.set_ylabel("pan angle [°]")
        ax.set_xlabel("time [s]")
        twin = ax.twinx()
        n = results.scenarios[scenario].n_landmarks
        twin.plot(t, marginal_entropy(r, n), color="tab:red", lw=1.0)
        ax.plot([], [], color="tab:red", lw=1.0, label="entropy (right axis)")
        twin.set_ylabel(ENTROPY_LABEL, color="tab:red")
        what = "mode" if by_mode else "gaze"
        ax.set_title(f"{scenario}: camera {what} and belief entropy, {group[1]} ({group[2]}), "
                     f"run {run}")
        fig.legend(fontsize=7, loc="outside right upper")
        written += save_figure(fig, folder / f"modes_{scenario}_{group[1]}_{group[2]}", pdf)
    return written


#: The study's figures, by name: each draws one scenario's (costliest first: every run's path).
FIGURES = {"trajectories": trajectories, "entropy": entropy, "modes": modes}


#: A figure to draw: a call that draws it and returns the files written.
Drawing = Callable[[], list[Path]]


def figure_drawings(results: Results, pdf: bool = False,
                    only: Collection[str] | None = None) -> list[Drawing]:
    """The study's figures (all, or those of :data:`FIGURES` named in ``only``) of every scenario,
    into ``OUT/figures`` (PNG, and as PDF too if ``pdf``), as drawings for :func:`draw`."""
    folder = results.out / "figures"
    folder.mkdir(exist_ok=True)
    # by figure, then scenario: the costliest kind (:data:`FIGURES` order) is handed out first, so
    # that the workers end together
    return [functools.partial(figure, results, scenario, folder, pdf=pdf)
            for name, figure in FIGURES.items() if only is None or name in only
            for scenario in dict.fromkeys(g[0] for g in results.groups())]


def draw_all(results: Results, pdf: bool = False,
             only: Collection[str] | None = None) -> list[Path]:
    """Draw :func:`figure_drawings` here, one after another; returns the files written."""
    return draw(figure_drawings(results, pdf, only), jobs=1)


def _start_drawing(parent_pid: int, preload: str | None) -> None:
    """Initializer of the drawing process: Ctrl-C is left to the command (it stops the pool), and
    the process ends with the command whatever ends that; matplotlib's renderer is imported, its
    fonts loaded and the study ``preload`` (a directory) read, so that the workers it forks for
    each batch of drawings (:func:`_draw_all`) start with all of that."""
    worker_signals()
    die_with_parent(parent_pid)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(1.0, 1.0))
    fig.subplots().set_title("warm-up [s]")
    FigureCanvasAgg(fig).draw()
    if preload is not None:
        from .results import _reloaded

        try:
            _reloaded(preload)  # what the drawings' pickled Results unpickle to
        except Exception:  # noqa: BLE001 — a damaged study is reported by the command itself
            pass


def _draw_all(drawings: list[Drawing], jobs: int) -> list[list[Path]]:
    """In the drawing process: ``drawings`` drawn by ``jobs`` workers forked from it (here if there
    is one job or one drawing)."""
    jobs = min(jobs, len(drawings))
    if jobs <= 1:
        return [drawing() for drawing in drawings]
    fork = multiprocessing.get_context("fork")
    with ProcessPoolExecutor(jobs, mp_context=fork, initializer=die_with_parent,
                             initargs=(os.getpid(),)) as workers:
        return list(workers.map(_draw_one, drawings))


def _draw_one(drawing: Drawing) -> list[Path]:
    return drawing()


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0)) or 1
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


class DrawingPool:
    """Processes that draw figures, started when the pool is made so that their start overlaps the
    command's reading of the results: one drawing process, forked at once, imports matplotlib (the
    most expensive part of a figure), loads its fonts and reads the study ``preload`` (its
    directory, optional); for each batch of drawings it forks ``jobs`` workers (default one per
    core) that inherit all of it — matplotlib is imported once, not once per worker. Drawings go to
    them pickled (a :class:`~.results.Results` is pickled as its directory, and unpickles to the one
    read there). Every one of these processes ends with the command, whatever ends that. With one
    job, or where the platform does not fork, figures are drawn in the calling process. Use it as a
    context manager (the processes end on leaving it)."""

    def __init__(self, jobs: int | None = None, preload: str | Path | None = None):
        self.jobs = max(1, jobs or _cores())
        self._pool: ProcessPoolExecutor | None = None
        if self.jobs > 1 and "fork" in multiprocessing.get_all_start_methods():
            fork = multiprocessing.get_context("fork")
            where = None if preload is None else str(Path(preload))  # as load_results has it
            self._pool = ProcessPoolExecutor(1, mp_context=fork, initializer=_start_drawing,
                                             initargs=(os.getpid(), where))
            self._pool.submit(int)  # start it now

    def draw(self, drawings: list[Drawing]) -> list[Path]:
        """Draw ``drawings`` (on the workers, as they free up); the files written, in the order of
        ``drawings``."""
        return self.start(drawings)()

    def start(self, drawings: list[Drawing]) -> Callable[[], list[Path]]:
        """Have ``drawings`` drawn while the caller goes on; returns the call that waits for them
        and gives the files written, in the order of ``drawings`` (a drawing's error is raised
        there). Without worker processes they are drawn now."""
        if self._pool is None or not drawings:
            files = [file for drawing in drawings for file in drawing()]
            return lambda: files
        future = self._pool.submit(_draw_all, drawings, self.jobs)
        return lambda: [file for files in future.result() for file in files]

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> DrawingPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def draw(drawings: list[Drawing], jobs: int | None = None) -> list[Path]:
    """Draw figures in ``jobs`` processes (default: one per core, at most one per figure; see
    :class:`DrawingPool`); returns the files written, in the order of ``drawings``.

    Each figure is independent and costs tenths of a second of text layout and rasterising, so a
    study's figures take a fraction of the time on several cores."""
    with DrawingPool(min(len(drawings), jobs or _cores())) as pool:
        return pool.draw(drawings)
