"""A study's step tables — one row per step of a run, the columns docs/studies.md lists — stored as
Parquet: typed, compressed and columnar, so a report reads the few columns a figure needs instead
of parsing every cell. One file per finished run (``OUT/runs/<key>.steps.parquet``) and the
study's (``OUT/steps.parquet``: the runs one after another in the study's order).

Column types (from the values :func:`gazefg.study.step_row` writes): numbers float64 with null
where there is no value (no ground truth, a policy that scores nothing; NaN in numpy and pandas),
counts and indices int64, flags bool (``done``; ``visited_<j>``, null without ground truth), names
and ``seen`` (the landmarks observed, ``;``-separated) text.

Files are read from memory maps without pyarrow's thread pools, so a process that has read a table
can still fork (the figure workers of :func:`gazefg.reporting.figures.draw`). This module is the
one place that imports pyarrow.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

__all__ = ["STEPS_FILE", "RUN_SUFFIX", "CSV_FILE", "CSV_RUN_SUFFIX", "TEXT_COLUMNS", "KEY_COLUMNS",
           "DamagedTable", "StepFile", "table_of", "parquet_bytes", "read_table", "open_table",
           "combine", "empty_table", "plain_text", "csv_bytes", "read_csv_table", "to_numpy"]

#: The study's step table, in its output directory.
STEPS_FILE = "steps.parquet"
#: A run's step table: ``OUT/runs/<key>`` + this.
RUN_SUFFIX = ".steps.parquet"
#: The step table as CSV: written on request (``--csv``), and the format of older studies.
CSV_FILE = "steps.csv"
#: A run's step table as an older gazefg saved it: ``OUT/runs/<key>`` + this (read, never written).
CSV_RUN_SUFFIX = ".steps.csv"
#: The columns that are text whatever their cells look like (``seen`` may hold just "3").
TEXT_COLUMNS = ("study", "scenario", "estimator", "policy", "observed_mode", "mode", "seen")
#: The columns that identify a run, in this order.
KEY_COLUMNS = ("scenario", "policy", "estimator", "run")

_COMPRESSION = "zstd"


class DamagedTable(ValueError):
    """A file that is not a whole step table (cut short, overwritten, not Parquet)."""


def table_of(rows: Sequence[dict[str, Any]]) -> pa.Table:
    """The step rows of a run (dicts of Python values; ``None`` or NaN where there is none) as a
    typed table, columns in order of first appearance (a row without a column: null)."""
    names: dict[str, None] = {}
    for row in rows:
        names.update(dict.fromkeys(row))
    columns = {}
    for name in names:
        values = [row.get(name) for row in rows]
        column = pa.array(values, type=_declared(name), from_pandas=True)  # from_pandas: NaN → null
        columns[name] = column.cast(pa.float64()) if pa.types.is_null(column.type) else column
    return pa.table(columns)


def _declared(name: str) -> pa.DataType | None:
    """The type of a column whatever a run's values are (None: from the values; a column without
    any value is float64)."""
    if name in TEXT_COLUMNS:
        return pa.string()
    if name == "done" or name.startswith("visited_"):
        return pa.bool_()
    return None


def empty_table() -> pa.Table:
    """A step table of no runs (a study with none finished): just the key columns."""
    return pa.table({name: pa.array([], pa.int64() if name == "run" else pa.string())
                     for name in KEY_COLUMNS})


def parquet_bytes(table: pa.Table) -> bytes:
    """``table`` as the bytes of a Parquet file: one row group, zstd, dictionaries for the text
    columns only (numbers seldom repeat: a dictionary costs more than it saves), page checksums (a
    damaged page is found when read)."""
    text = [f.name for f in table.schema if pa.types.is_string(f.type)]
    sink = pa.BufferOutputStream()
    pq.write_table(table.combine_chunks(), sink, compression=_COMPRESSION, use_dictionary=text,
                   write_page_checksum=True)
    return sink.getvalue().to_pybytes()


def open_table(file: str | Path) -> pq.ParquetFile:
    """The Parquet file ``file``, opened (its footer read) but no column read; a file that is not
    one, or cut short, is a :class:`DamagedTable`; a missing one ``FileNotFoundError``."""
    try:
        source = pa.memory_map(str(file))
        names = pq.read_schema(source).names  # the text columns are read as their dictionaries
        return pq.ParquetFile(source, pre_buffer=False, page_checksum_verification=True,
                              read_dictionary=[name for name in TEXT_COLUMNS if name in names])
    except FileNotFoundError:
        raise
    except (pa.ArrowException, OSError) as exc:
        raise DamagedTable(_why(exc)) from None


def read_table(file: str | Path | pq.ParquetFile, columns: Sequence[str] | None = None) -> pa.Table:
    """The columns ``columns`` (default: all) of the step table ``file`` (a path or an opened
    file); damaged: :class:`DamagedTable`."""
    opened = file if isinstance(file, pq.ParquetFile) else open_table(file)
    try:
        return opened.read(columns=None if columns is None else list(columns), use_threads=False)
    except (pa.ArrowException, OSError) as exc:
        raise DamagedTable(_why(exc)) from None


def _why(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def combine(tables: Sequence[pa.Table]) -> pa.Table:
    """The runs' tables one after another; columns in order of first appearance, null where a run
    has no such column (a scenario with fewer landmarks), int64 widened to float64 where runs
    differ. Runs whose column types cannot be reconciled (text in one, numbers in another) are a
    :class:`DamagedTable` naming the column."""
    if not tables:
        return empty_table()
    try:
        plain = [plain_text(table) for table in tables]
        return pa.concat_tables(plain, promote_options="permissive")
    except (pa.ArrowInvalid, pa.ArrowTypeError) as exc:
        why = _why(exc)
        raise DamagedTable(f"the runs' step tables disagree on a column's type ({why})") from None


def plain_text(table: pa.Table) -> pa.Table:
    """``table`` with its dictionary-encoded text columns (as :func:`open_table` reads them)
    decoded, so that it concatenates with tables whose text is plain (one read from CSV)."""
    for i, field in enumerate(table.schema):
        if pa.types.is_dictionary(field.type):
            column = table.column(i).cast(field.type.value_type)
            table = table.set_column(i, pa.field(field.name, field.type.value_type), column)
    return table


def to_numpy(column: pa.ChunkedArray | pa.Array) -> np.ndarray:
    """A column as numpy: float64 (NaN for null), int64, bool, or an object array of ``str`` (of
    ``None`` for null flags or text); an integer column with nulls becomes float64 with NaN.

    Straight from the Arrow buffers (pyarrow's own ``to_numpy`` of a column with nulls, text or
    flags goes through pandas, whose import costs more than reading the whole table)."""
    array = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    n, kind = len(array), array.type
    if pa.types.is_null(kind):
        return np.full(n, None, dtype=object)
    valid = _valid(array)
    if pa.types.is_dictionary(kind):
        values = np.array(array.dictionary.to_pylist() + [None], dtype=object)
        codes = _fixed(array.indices).astype(np.intp)
        if valid is not None:
            codes[~valid] = len(values) - 1
        return values[codes]
    if pa.types.is_boolean(kind):
        bits = np.frombuffer(array.buffers()[1], dtype=np.uint8)
        flags = np.unpackbits(bits, bitorder="little")[array.offset:array.offset + n].astype(bool)
        if valid is None:
            return flags
        out = flags.astype(object)
        out[~valid] = None
        return out
    if pa.types.is_floating(kind) or pa.types.is_integer(kind):
        values = _fixed(array)
        if valid is None:
            return values
        values = values.astype(np.float64)
        values[~valid] = np.nan
        return values
    return np.array(array.to_pylist(), dtype=object)


def _fixed(array: pa.Array) -> np.ndarray:
    """The values of a fixed-width numeric array (nulls' slots hold whatever was written)."""
    dtype = np.dtype(array.type.to_pandas_dtype())
    data = np.frombuffer(array.buffers()[1], dtype=dtype)
    return data[array.offset:array.offset + len(array)]


def _valid(array: pa.Array) -> np.ndarray | None:
    """Which entries of ``array`` are not null (bool, its length), or None if none is null."""
    if not array.null_count:
        return None
    bits = np.frombuffer(array.buffers()[0], dtype=np.uint8)
    flags = np.unpackbits(bits, bitorder="little")[array.offset:array.offset + len(array)]
    return flags.astype(bool)


def csv_bytes(table: pa.Table) -> bytes:
    """``table`` as CSV (UTF-8, a header line, ``\n``): nothing in an empty cell, flags
    ``true``/``false``, numbers as short as round-trips, no quotes unless a cell holds a comma, a
    quote or a line break (then every text cell is quoted)."""
    import csv

    import pyarrow.csv as pacsv

    header = io.StringIO()
    csv.writer(header, lineterminator="\n").writerow(table.column_names)
    sink = io.BytesIO()
    sink.write(header.getvalue().encode("utf-8"))
    try:
        pacsv.write_csv(table, sink, pacsv.WriteOptions(include_header=False, quoting_style="none"))
    except pa.ArrowInvalid:  # a cell that must be quoted
        sink.seek(0)
        sink.truncate()
        sink.write(header.getvalue().encode("utf-8"))
        quoted = pacsv.WriteOptions(include_header=False, quoting_style="needed")
        pacsv.write_csv(table, sink, quoted)
    return sink.getvalue()


def read_csv_table(file: str | Path) -> pa.Table:
    """A step table saved as CSV (``--csv``, or a study of an older gazefg) as a typed table: types
    inferred over the whole file (``true``/``false`` flags, numbers, empty cells null), the
    :data:`TEXT_COLUMNS` text; a file that is not a table is a :class:`DamagedTable`."""
    import pyarrow.csv as pacsv

    try:
        header = Path(file).read_bytes().split(b"\n", 1)[0].decode("utf-8").split(",")
        text = {name: pa.string() for name in TEXT_COLUMNS if name in header}
        return pacsv.read_csv(file, read_options=pacsv.ReadOptions(use_threads=False),
                              convert_options=pacsv.ConvertOptions(column_types=text,
                                                                   strings_can_be_null=False))
    except (pa.ArrowException, UnicodeDecodeError) as exc:
        raise DamagedTable(_why(exc)) from None


class StepFile:
    """A step table opened for reading a few columns at a time: a Parquet file (only its footer is
    read on opening), or a CSV file (read whole: an older study's, or an export). Damaged:
    :class:`DamagedTable`, on opening or when a column is read; missing: ``FileNotFoundError``."""

    def __init__(self, file: str | Path):
        self.file = Path(file)
        if self.file.suffix == ".csv":
            self._table: pa.Table | None = read_csv_table(self.file)
            self._parquet = None
            schema = self._table.schema
        else:
            self._table, self._parquet = None, open_table(self.file)
            schema = self._parquet.schema_arrow
        self.names: tuple[str, ...] = tuple(schema.names)

    def read(self, columns: Sequence[str] | None = None) -> pa.Table:
        """The columns ``columns`` (default: all) as a table; an unknown one is a ``KeyError``."""
        unknown = [name for name in columns or () if name not in self.names]
        if unknown:
            raise KeyError(unknown[0])
        if self._table is not None:
            return self._table if columns is None else self._table.select(list(columns))
        return read_table(self._parquet, columns)

    def run_rows(self) -> dict[tuple[str, str, str, int], slice]:
        """Which rows are whose: (scenario, policy, estimator, run) → its rows, in the table's
        order; a table without those columns, or whose runs' rows are not together, is a
        :class:`DamagedTable`."""
        missing = [name for name in KEY_COLUMNS if name not in self.names]
        if missing:
            raise DamagedTable(f"no column {missing[0]!r}")
        keys = self.read(KEY_COLUMNS)
        n = keys.num_rows
        if not n:
            return {}
        columns = [to_numpy(keys.column(name)) for name in KEY_COLUMNS]
        change = np.zeros(n, dtype=bool)
        change[0] = True
        for name, values in zip(KEY_COLUMNS, columns):
            if values.dtype == object and any(v is None for v in values):
                raise DamagedTable(f"a row without {name!r}")
            change[1:] |= values[1:] != values[:-1]
        starts = np.flatnonzero(change)
        stops = np.append(starts[1:], n)
        rows: dict[tuple[str, str, str, int], slice] = {}
        for a, b in zip(starts.tolist(), stops.tolist()):
            key = (columns[0][a], columns[1][a], columns[2][a], int(columns[3][a]))
            if key in rows:
                raise DamagedTable(f"the rows of run {key} are not together")
            rows[key] = slice(a, b)
        return rows
