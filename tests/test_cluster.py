"""The Dask ``distributed`` executor gives the same study as the in-process one."""

from __future__ import annotations

import dataclasses

import pytest

from gazefg.errors import StudyError
from gazefg.files import read_csv
from gazefg.study import EXECUTORS, run_study

distributed = pytest.importorskip("distributed")


def _without_timings(rows):
    return [{k: v for k, v in r.items() if not k.startswith("t_")} for r in rows]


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
    assert _without_timings(read_csv(tmp_path / "cluster" / "steps.csv")) == \
        _without_timings(read_csv(tmp_path / "inline" / "steps.csv"))


def test_no_scheduler_is_one_clear_error():
    with pytest.raises(StudyError, match="needs a scheduler address"):
        EXECUTORS.make("distributed", jobs=None)
    pool = EXECUTORS.make("distributed", jobs=None, scheduler="tcp://127.0.0.1:9", timeout_s=0.5)
    with pytest.raises(StudyError, match=r"no Dask scheduler answered at tcp://127.0.0.1:9"):
        list(pool.imap(abs, [1]))
    pool.shutdown()
