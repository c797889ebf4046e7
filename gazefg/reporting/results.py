"""A study's saved results read back: the resolved config, the scenarios, the summary and every
run's step table (:mod:`gazefg.steptable`), each step-table column read from the file the first
time it is used; and :func:`load_steps`, the step table as a pandas DataFrame."""

from __future__ import annotations

import csv
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ConfigError, StudyError
from ..files import read_csv, write_atomic
from ..scenario import Scenario, scenario_from_dict
from ..steptable import (
    CSV_FILE,
    STEPS_FILE,
    DamagedTable,
    StepFile,
    csv_bytes,
    plain_text,
    to_numpy,
)
from ..study import META_FILE, RUNS_DIR, read_meta

if TYPE_CHECKING:
    import pandas

__all__ = ["Results", "Group", "RunKey", "RunSteps", "load_results", "load_steps",
           "write_steps_csv"]

Group = tuple[str, str, str]  # scenario, policy, estimator
RunKey = tuple[str, str, str, int]  # scenario, policy, estimator, run


@dataclass(frozen=True, eq=False)
class Results:
    """A study's saved results.

    Attributes:
        out: the output directory.
        meta: the study's ``study.json`` (resolved config and run plan).
        scenarios: the scenarios by name.
        summary: rows of ``summary.csv``.
        runs: per run (scenario, policy, estimator, run), in the study's order, its step table as
            a mapping column → array over steps (:class:`RunSteps`; types as
            :func:`gazefg.steptable.to_numpy` gives them).

    Pickled, a ``Results`` that :func:`load_results` made is its directory: unpickled in another
    process (a figure worker), it is read from there again (once per process). One made otherwise
    (a subset of a study's runs, say) is pickled whole, its step tables as arrays.
    """

    out: Path
    meta: dict[str, Any]
    scenarios: dict[str, Scenario]
    summary: list[dict[str, str]]
    runs: dict[RunKey, Mapping[str, np.ndarray]]
    #: The directory this was read from as a whole by :func:`load_results` (None: made otherwise).
    loaded_from: str | None = field(default=None, repr=False)

    def groups(self) -> list[Group]:
        """(scenario, policy, estimator) in the study's order."""
        seen: dict[Group, None] = {}
        for row in self.summary:
            seen.setdefault((row["scenario"], row["policy"], row["estimator"]), None)
        return list(seen)

    def runs_of(self, group: Group) -> list[Mapping[str, np.ndarray]]:
        return [v for k, v in self.runs.items() if k[:3] == group]

    def estimators(self) -> list[str]:
        """The estimators of the finished runs, in the study's order."""
        return list(dict.fromkeys(g[2] for g in self.groups()))

    @property
    def mode_names(self) -> list[str]:
        """The rig's camera modes, in order (``[rig] gaze_deg``)."""
        return list(self.meta["config"]["rig"]["gaze_deg"])

    @property
    def dt(self) -> float:
        """The step length, s (``[study] dt``)."""
        return float(self.meta["config"]["study"]["dt"])

    def __reduce__(self):
        if self.loaded_from is not None:
            return _reloaded, (self.loaded_from,)
        return Results, (self.out, self.meta, self.scenarios, self.summary,
                         {key: dict(run) for key, run in self.runs.items()})


@lru_cache(maxsize=4)
def _reloaded(out: str) -> Results:
    return load_results(out)


class _Columns:
    """A study's step table, each column read for every run at once the first time it is asked
    for (a damaged one then is the study-table error naming the file)."""

    def __init__(self, source: StepFile, damaged):
        self.source, self._damaged = source, damaged
        self.names = source.names
        self._columns: dict[str, np.ndarray] = {}

    def column(self, name: str) -> np.ndarray:
        if name not in self._columns:
            try:
                column = to_numpy(self.source.read([name]).column(0))
            except DamagedTable as exc:
                raise self._damaged(exc) from None
            column.flags.writeable = False  # every run's array is a view of it
            self._columns[name] = column
        return self._columns[name]


class RunSteps(Mapping[str, np.ndarray]):
    """One run's step table: column name → array over the run's steps, read on first use (for
    every run at once; read-only views of the study's column)."""

    def __init__(self, columns: _Columns, rows: slice):
        self._columns, self._rows = columns, rows

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self._columns.names:
            raise KeyError(name)
        return self._columns.column(name)[self._rows]

    def __iter__(self) -> Iterator[str]:
        return iter(self._columns.names)

    def __len__(self) -> int:
        return len(self._columns.names)

    def __contains__(self, name: object) -> bool:
        return name in self._columns.names


def _step_file(out: Path) -> Path | None:
    """The study's step table: ``steps.parquet``, or for a study of an older gazefg ``steps.csv``;
    None if it has neither."""
    for name in (STEPS_FILE, CSV_FILE):
        if (out / name).is_file():
            return out / name
    return None


def _damaged_study_table(file: Path, out: Path):
    def damaged(why: object) -> StudyError:
        return StudyError(f"{file}: a damaged study table ({why}); rebuild it from "
                          f"{out / RUNS_DIR} with gazefg study CONFIG --out OUT --resume")
    return damaged


def load_results(out: str | Path) -> Results:
    """Read ``OUT/study.json``, ``summary.csv`` and which rows of the step table are whose (its
    columns are read when used); a combined table that is cut short or not one is a
    :class:`~gazefg.errors.StudyError` naming it. A study written by an older gazefg, whose step
    table is ``steps.csv``, is read from that."""
    out = Path(out)
    meta = read_meta(out)
    try:
        scenarios = {d["name"]: scenario_from_dict(d) for d in meta["config"]["scenario_data"]}
    except (KeyError, TypeError, ConfigError) as exc:
        raise StudyError(f"{out / META_FILE}: not a gazefg study file ({exc})") from None
    summary: list[dict[str, str]] = []
    file = out / "summary.csv"
    try:
        if file.is_file() and file.stat().st_size:
            summary = read_csv(file)
    except (ValueError, KeyError, csv.Error) as exc:
        raise _damaged_study_table(file, out)(exc) from None
    runs: dict[RunKey, Mapping[str, np.ndarray]] = {}
    file = _step_file(out)
    if file is not None and file.stat().st_size:
        damaged = _damaged_study_table(file, out)
        try:
            source = StepFile(file)
            rows = source.run_rows()
        except DamagedTable as exc:
            raise damaged(exc) from None
        columns = _Columns(source, damaged)
        runs = {key: RunSteps(columns, at) for key, at in rows.items()}
    return Results(out, meta, scenarios, summary, runs, loaded_from=str(out))


def load_steps(out: str | Path, columns: Sequence[str] | None = None) -> pandas.DataFrame:
    """A study's step table as a pandas DataFrame, one row per step and run (the columns
    docs/studies.md lists; all, or those named in ``columns``).

    ``out`` is a study's output directory (its ``steps.parquet``, or the ``steps.csv`` of a study
    written by an older gazefg) or a step-table file (``OUT/runs/<key>.steps.parquet``, a CSV
    export). Missing numbers are NaN, flags bool (object where some are missing), names and ``seen``
    text (pandas' string dtype), whichever file the table is read from.
    A missing or damaged table, or an unknown column, is a :class:`~gazefg.errors.StudyError`
    naming the file. pandas is imported here (and nowhere else in gazefg)."""
    import pandas  # noqa: F401  (what to_pandas converts to; imported here, so only this pays for it)

    path = Path(out)
    file = _step_file(path) if path.is_dir() else path
    if file is None or not file.is_file():
        raise StudyError(f"{path} holds no step table ({STEPS_FILE} not found)"
                         if path.is_dir() else f"{path}: no such step table")
    try:
        return plain_text(StepFile(file).read(columns)).to_pandas()
    except DamagedTable as exc:
        raise StudyError(f"{file}: a damaged step table ({exc})") from None
    except KeyError as exc:
        raise StudyError(f"{file}: no column {exc}") from None


def write_steps_csv(out: str | Path) -> Path:
    """Write the study's step table as ``OUT/steps.csv`` too, for tools that read no Parquet
    (empty cells where there is no value, flags ``true``/``false``); the file written."""
    out = Path(out)
    file = out / STEPS_FILE
    try:
        table = StepFile(file).read()
    except FileNotFoundError:
        raise StudyError(f"{out} holds no step table ({STEPS_FILE} not found)") from None
    except DamagedTable as exc:
        raise _damaged_study_table(file, out)(exc) from None
    target = out / CSV_FILE
    write_atomic(target, csv_bytes(table))
    return target
