"""The study's figures (gazefg/reporting/figures.py), drawn from small studies and inspected as
matplotlib objects: no text is clipped at the figure's edge, no legend lies on the data, the
entropy band is Student's t interval only when there are enough runs for it, and the entropy they
show is the one the axis names."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from scipy import stats

import gazefg.reporting.figures as figures
from conftest import ROOT
from gazefg.config import load_config
from gazefg.reporting import load_results
from gazefg.reporting.figures import ENTROPY_LABEL, MIN_RUNS_FOR_CI, marginal_entropy
from gazefg.study import run_study

STEPS = 60


def _study(tmp_path_factory, runs: int):
    """The paper's study, shortened to STEPS steps, with ``runs`` runs per policy; its results."""
    text = (ROOT / "studies" / "paper.toml").read_text()
    text = text.replace('"scenarios/', f'"{ROOT}/studies/scenarios/').replace("steps = 150", f"steps = {STEPS}")
    out = tmp_path_factory.mktemp(f"figures{runs}")
    (out / "study.toml").write_text(text)
    run_study(load_config(out / "study.toml"), out / "r", runs=runs, executor="inline", progress=False)
    return load_results(out / "r")


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    return _study(tmp_path_factory, 2)


@pytest.fixture(scope="module")
def enough_runs(tmp_path_factory):
    return _study(tmp_path_factory, MIN_RUNS_FOR_CI)


def drawn(monkeypatch, draw, module=figures) -> list[Figure]:
    """The figures ``draw()`` saves (still saved) through ``module.save_figure``, laid out and
    rendered."""
    saved: list[Figure] = []
    save = figures.save_figure

    def keep(fig, path, pdf=False):
        saved.append(fig)
        return save(fig, path, pdf)

    monkeypatch.setattr(module, "save_figure", keep)
    written = draw()
    written = written if isinstance(written, list) else [written]
    assert written and all(p.is_file() for p in written)
    for fig in saved:
        FigureCanvasAgg(fig).draw()
    return saved


def assert_nothing_clipped(fig: Figure) -> None:
    """Everything drawn (labels, tick labels, titles, legends) lies inside the figure."""
    drawn_box, box = fig.get_tightbbox(fig.canvas.get_renderer()), fig.bbox_inches  # inches, both
    assert (drawn_box.x0 >= box.x0 - 0.01 and drawn_box.y0 >= box.y0 - 0.01 and drawn_box.x1 <= box.x1 + 0.01
            and drawn_box.y1 <= box.y1 + 0.01), f"clipped: what is drawn spans {drawn_box}, the figure {box}"


def assert_legends_off_the_data(fig: Figure) -> None:
    """The figure has a legend, and no legend overlaps an axes' data area."""
    renderer = fig.canvas.get_renderer()
    legends = fig.legends + [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    assert legends, "no legend"
    for legend in legends:
        for ax in fig.axes:
            assert not legend.get_window_extent(renderer).overlaps(ax.get_window_extent(renderer)), \
                "a legend lies on the data"


@pytest.mark.parametrize("name", ["trajectories", "entropy", "modes"])
def test_no_label_is_clipped_and_no_legend_covers_the_data(two_runs, tmp_path, monkeypatch, name):
    scenario = "prior-off"
    made = drawn(monkeypatch, lambda: figures.FIGURES[name](two_runs, scenario, tmp_path))
    assert made
    for fig in made:
        assert_nothing_clipped(fig)
        assert_legends_off_the_data(fig)


@pytest.mark.parametrize("layout", [None, "constrained"])
def test_the_checks_see_a_clipped_label_and_a_legend_on_the_data(layout):
    """The checks can fail: without a layout engine the x label of a small figure is cut off at the
    bottom (the modes figure's "time [s]" was); a legend inside the axes lies on the data."""
    fig = Figure(figsize=(3.0, 2.0), layout=layout)
    ax = fig.subplots()
    ax.plot([0, 1], [0, 1], label="data")
    ax.set_xlabel("time [s]")
    ax.legend(loc="upper right")
    FigureCanvasAgg(fig).draw()
    if layout is None:
        with pytest.raises(AssertionError, match="clipped"):
            assert_nothing_clipped(fig)
    else:
        assert_nothing_clipped(fig)
    with pytest.raises(AssertionError, match="on the data"):
        assert_legends_off_the_data(fig)


def test_the_entropy_is_the_sum_of_the_marginal_entropies_the_ekf_reports(two_runs):
    """For the paper's per-landmark EKF, the figures' entropy (from the saved covariances) is the
    estimator's own entropy, which the loop saved in the ``entropy`` column."""
    for run in two_runs.runs.values():
        np.testing.assert_allclose(marginal_entropy(run, 4), run["entropy"], rtol=0, atol=1e-9)


def test_with_two_runs_the_entropy_figure_shows_each_run_and_no_t_band(two_runs, tmp_path, monkeypatch):
    """Two runs would give a 95 % band of ±12.7 standard errors; the runs themselves are drawn
    instead, and the axis spans the data, not a band."""
    (fig,) = drawn(monkeypatch, lambda: figures.entropy(two_runs, "prior-off", tmp_path))
    (ax,) = [a for a in fig.axes]
    assert not [c for c in ax.collections if isinstance(c, PolyCollection)]
    runs = [r for g in two_runs.groups() if g[0] == "prior-off" for r in two_runs.runs_of(g)]
    h = np.array([marginal_entropy(r, 4) for r in runs])
    assert len(ax.get_lines()) == 2 * 2 + 2  # each run and the mean, per policy
    low, high = ax.get_ylim()
    margin = 0.1 * (h.max() - h.min())
    assert h.min() - margin <= low <= h.min() and h.max() <= high <= h.max() + margin
    assert ax.get_ylabel() == ENTROPY_LABEL
    labels = [t.get_text() for legend in fig.legends for t in legend.get_texts()]
    assert "active (ekf), each run" in labels and "active (ekf), mean of 2 runs" in labels
    assert "CI" not in ax.get_title()


def test_with_enough_runs_the_band_is_students_t_interval_of_the_mean(enough_runs, tmp_path, monkeypatch):
    (fig,) = drawn(monkeypatch, lambda: figures.entropy(enough_runs, "prior-close", tmp_path))
    (ax,) = fig.axes
    bands = [c for c in ax.collections if isinstance(c, PolyCollection)]
    groups = [g for g in enough_runs.groups() if g[0] == "prior-close"]
    assert len(bands) == len(groups) == 2
    for band, group in zip(bands, groups):
        h = np.array([marginal_entropy(r, 4) for r in enough_runs.runs_of(group)])
        n = len(h)
        assert n == MIN_RUNS_FOR_CI
        half = stats.t.ppf(0.975, n - 1) * h.std(axis=0, ddof=1) / np.sqrt(n)
        x, y = band.get_paths()[0].vertices.T
        t = enough_runs.runs_of(group)[0]["t"] * enough_runs.dt
        edges = np.array([[y[x == at].min(), y[x == at].max()] for at in t])  # (steps, 2): the band at t
        mean = h.mean(axis=0)
        np.testing.assert_allclose(edges, np.stack((mean - half, mean + half), axis=1), rtol=1e-9, atol=1e-12)
    labels = [t.get_text() for legend in fig.legends for t in legend.get_texts()]
    assert "active (ekf), 95 % CI of the mean" in labels


def test_one_run_is_drawn_as_itself(two_runs, tmp_path, monkeypatch):
    one = type(two_runs)(two_runs.out, two_runs.meta, two_runs.scenarios,
                         [r for r in two_runs.summary if r["run"] == "0"],
                         {k: v for k, v in two_runs.runs.items() if k[3] == 0})
    (fig,) = drawn(monkeypatch, lambda: figures.entropy(one, "prior-off", tmp_path))
    (ax,) = fig.axes
    assert not [c for c in ax.collections if isinstance(c, PolyCollection)]
    labels = [t.get_text() for legend in fig.legends for t in legend.get_texts()]
    assert labels == ["active (ekf), one run", "fixed (ekf), one run"]
    assert "CI" not in ax.get_title() and "mean" not in ax.get_title()


def test_the_modes_figure_names_its_entropy(two_runs, tmp_path, monkeypatch):
    made = drawn(monkeypatch, lambda: figures.modes(two_runs, "prior-off", tmp_path))
    (fig,) = made
    ax, twin = fig.axes
    assert ax.get_xlabel() == "time [s]" and twin.get_ylabel() == ENTROPY_LABEL


def test_students_t_quantile_is_scipys():
    from scipy.special import stdtrit

    for df in [*range(1, 201), 499, 500, 1000, 1001]:
        for p in (0.6, 0.9, 0.95, 0.975, 0.995):
            assert figures.student_t_quantile(p, df) == pytest.approx(stdtrit(df, p), rel=1e-11), (p, df)
    for p, df in ((0.5, 3), (1.0, 3), (0.975, 0), (0.975, 2.5)):
        with pytest.raises(ValueError):
            figures.student_t_quantile(p, df)


def _write(file, text: str):
    """A drawing for the pool tests: writes ``file`` (from whichever process draws it)."""
    file.write_text(text)
    return [file]


def _fail():
    raise OSError(28, "No space left on device", "somewhere.png")


def test_the_drawing_pool_gives_the_files_in_order_and_a_drawings_error(two_runs, tmp_path):
    import functools

    drawings = [functools.partial(_write, tmp_path / f"{i}.txt", str(i)) for i in range(5)]
    with figures.DrawingPool(2, preload=two_runs.out) as pool:
        wait = pool.start(drawings)
        assert wait() == [tmp_path / f"{i}.txt" for i in range(5)]
        assert [(tmp_path / f"{i}.txt").read_text() for i in range(5)] == [str(i) for i in range(5)]
        with pytest.raises(OSError, match="No space left"):
            pool.draw([*drawings[:2], _fail])
        # a study's Results goes to the workers as its directory, a hand-made one whole
        one = type(two_runs)(two_runs.out, two_runs.meta, two_runs.scenarios, two_runs.summary[:1],
                             dict(list(two_runs.runs.items())[:1]))
        for name in ("all", "one"):
            (tmp_path / name).mkdir()
        files = pool.draw([functools.partial(figures.entropy, two_runs, "prior-off", tmp_path / "all"),
                           functools.partial(figures.entropy, one, "prior-off", tmp_path / "one")])
        assert [f.parent.name for f in files] == ["all", "one"] and all(f.stat().st_size for f in files)


def test_the_drawing_processes_end_with_a_killed_command(tmp_path):
    """A command killed outright (SIGKILL) while its figures are drawn leaves no process behind."""
    import os
    import signal
    import subprocess
    import sys
    import time

    script = f"""
import functools, os, signal, time
from pathlib import Path
from gazefg.reporting.figures import DrawingPool

def hang(i):
    Path({str(tmp_path)!r}, f"{{i}}.pid").write_text(f"{{os.getpid()}} {{os.getppid()}}")
    time.sleep(120)

pool = DrawingPool(2)
pool.start([functools.partial(hang, i) for i in range(2)])
while len(list(Path({str(tmp_path)!r}).glob("*.pid"))) < 2:
    time.sleep(0.05)
os.kill(os.getpid(), signal.SIGKILL)
"""
    done = subprocess.run([sys.executable, "-c", script], cwd=ROOT, timeout=120)
    assert done.returncode == -9
    pids = {int(pid) for f in tmp_path.glob("*.pid") for pid in f.read_text().split()}
    assert len(pids) == 3  # the drawing process and the two workers it forked

    def alive(pid: int) -> bool:
        try:
            state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except FileNotFoundError:
            return False
        return state not in ("Z", "X")

    deadline = time.monotonic() + 10  # a bound for the kernel, not a speed requirement
    while any(alive(pid) for pid in pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    left = [pid for pid in pids if alive(pid)]
    for pid in left:  # not to leave them running on the machine if this fails
        os.kill(pid, signal.SIGKILL)
    assert not left
