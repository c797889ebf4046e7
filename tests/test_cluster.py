"""The Dask ``distributed`` executor gives the same study as the in-process one."""

from __future__ import annotations

import dataclasses

import pytest

from gazefg.errors import StudyError
from gazefg.reporting import load_steps
from gazefg.study import EXECUTORS, run_study

distributed = pytest.importorskip("distributed")


def _without_timings(steps):
    return steps[[c for c in steps.columns if not c.startswith("t_")]]


@pytest.mark.slow
def test_local_cluster_and_in_process_give_the_same_study(paper_config, tmp_path):
    # Two estimators (one joint), both policies, both scenarios, one run each, 60 steps.
    config = dataclasses.replace(paper_config, study=dataclasses.replace(
        paper_config.study, estimators=["ekf", "ekf-slam"], steps=60))
    inline = run_study(config, tmp_path / "inline", runs=1, executor="inline", progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        on_cluster = run_study(config, tmp_path / "cluster", runs=1, progress=False, executor="distributed",
                               scheduler=cluster.scheduler_address)
    assert len(inline) == 8
    assert on_cluster == inline
    cluster_steps, inline_steps = (_without_timings(load_steps(tmp_path / name)) for name in ("cluster", "inline"))
    assert len(inline_steps) == 8 * 60 and cluster_steps.equals(inline_steps)


def test_no_scheduler_is_one_clear_error():
    with pytest.raises(StudyError, match="needs a scheduler address"):
        EXECUTORS.make("distributed", jobs=None)
    with pytest.raises(StudyError, match=r"no Dask scheduler answered at tcp://127.0.0.1:9 within 0.5 s"):
        EXECUTORS.make("distributed", jobs=None, scheduler="tcp://127.0.0.1:9", timeout_s=0.5)


def test_an_unreachable_scheduler_leaves_no_study_behind(paper_config, tmp_path, monkeypatch):
    import gazefg.cluster as cluster

    class Quick(cluster.DaskExecutor):  # the default 10 s timeout, shortened for the test
        def __init__(self, jobs=None, scheduler=None, timeout_s=0.5):
            super().__init__(jobs, scheduler, timeout_s)

    monkeypatch.setattr(cluster, "DaskExecutor", Quick)
    out = tmp_path / "out"
    with pytest.raises(StudyError) as caught:
        run_study(paper_config, out, runs=1, progress=False, executor="distributed", scheduler="tcp://127.0.0.1:9")
    message = str(caught.value)
    assert "\n" not in message and message.startswith("no Dask scheduler answered at tcp://127.0.0.1:9")
    assert not out.exists()  # a retry is not told that --out "already holds a study"


class Recording:
    """An executor that only records being shut down."""

    shut: list = []

    def __init__(self, jobs=None):
        pass

    def imap(self, fn, items):
        return map(fn, items)

    def finished(self):
        return iter(())

    def shutdown(self, abandon=False):
        Recording.shut.append(True)


def test_an_out_that_is_refused_shuts_the_executor_down(paper_config, tmp_path, monkeypatch):
    monkeypatch.setitem(EXECUTORS.table, "recording", f"{__name__}:Recording")
    monkeypatch.setattr(Recording, "shut", [])  # a class attribute: fresh for each run of the test
    (tmp_path / "figures").mkdir()  # not a study: refused
    with pytest.raises(StudyError, match="not a gazefg study"):
        run_study(paper_config, tmp_path, runs=1, progress=False, executor="recording")
    assert Recording.shut == [True]
