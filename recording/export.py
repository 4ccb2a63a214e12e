"""A recorded run as one table: CSV (like fmpy's and OMSimulator's result files) or Parquet.

    walkassist export RUN.mcap [--csv OUT.csv] [--parquet OUT.parquet] [--topic /walker ...]

One row per sample time, ``time`` [s] first, then one column per ``component.variable``
of every component channel (components in the file's order, variables in the order of
their messages). Where a component has no sample at a row's time (multirate, a
component whose messages stopped) the cell is empty (CSV) or null (Parquet); a recorded
non-finite Real (JSON ``null``) is ``nan``.

CSV cells: Reals as the shortest text that reads back as the same double (so a CSV read
back with :mod:`csv` and ``float`` equals the recording), ``nan`` for a recorded
non-finite Real, Integers and Booleans as integers (``0``/``1``; 64-bit integers beyond
2**53 exactly), Strings as they are; a cell without a sample is empty. The units go to a sidecar
``<name>.units.csv`` (columns ``column``, ``unit``, ``causality``, ``description``;
empty where the schema has none), so the table itself stays one header row that
``pandas.read_csv`` or a spreadsheet reads as it is. Parquet keeps the unit, causality
and description in each field's metadata.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import ConfigurationError, RecordingError
from .reader import Run, load_run

__all__ = ["Column", "Table", "load_all_components", "run_table", "units_path",
           "write_csv", "write_parquet", "add_arguments", "main"]


@dataclass(frozen=True)
class Column:
    """One column of a :class:`Table`.

    Attributes
    ----------
    name : str
        ``"time"`` or ``"component.variable"``.
    values : ndarray, shape (n_rows,)
        Floats (NaN where recorded non-finite or, with ``present`` False, missing) or,
        for Strings, objects.
    present : ndarray of bool, shape (n_rows,)
        The component has a sample at the row's time.
    kind : str
        ``"number"``, ``"integer"``, ``"boolean"`` or ``"string"`` (the JSON type of
        the channel's schema; ``"number"`` when it has none).
    unit, causality, description : str or None
        From the channel's schema.
    """

    name: str
    values: np.ndarray
    present: np.ndarray
    kind: str = "number"
    unit: str | None = None
    causality: str | None = None
    description: str | None = None


@dataclass(frozen=True)
class Table:
    """A run as columns; ``columns[0]`` is ``time`` [s]."""

    columns: tuple[Column, ...]

    @property
    def names(self) -> list[str]:
        """The column names, ``time`` first."""
        return [c.name for c in self.columns]

    def __len__(self) -> int:
        return int(self.columns[0].values.size)


def load_all_components(path: str | os.PathLike) -> Run:
    """:func:`~.reader.load_run` of every component channel of the file (``/<name>``
    with schema ``walkassist.<name>``), of any system (no channel required)."""
    return load_run(path, components=None, required=())


def run_table(run: Run, *, topics: Sequence[str] | None = None) -> Table:
    """The columns of ``run``.

    Parameters
    ----------
    run : Run
    topics : sequence of str, optional
        The component channels to take, e.g. ``["/walker"]`` (default: all, in the
        run's order).

    Raises
    ------
    RecordingError
        A topic that is not a component channel of the run (the message lists them).
    """
    available = {f"/{name}": name for name in run.components}
    if topics is None:
        names = list(run.components)
    else:
        unknown = [t for t in topics if t not in available]
        if unknown:
            raise RecordingError(
                f"unknown topic {', '.join(unknown)}; component topics in the recording: "
                f"{', '.join(available) or 'none'}", path=run.path)
        names = list(dict.fromkeys(available[t] for t in topics))
    times = [run.components[n].time for n in names]
    time = np.unique(np.concatenate(times)) if times else np.zeros(0)
    columns = [Column("time", time, np.ones(time.size, dtype=bool), unit="s",
                      description="simulation time")]
    for name, t in zip(names, times):
        series = run.components[name]
        rows = np.searchsorted(time, t)
        present = np.zeros(time.size, dtype=bool)
        present[rows] = True
        for variable, values in series.signals.items():
            meta = series.meta.get(variable)
            kind = (meta.type if meta is not None and meta.type else
                    "string" if values.dtype == object else "number")
            full = np.full(time.size, _FILL.get(values.dtype.kind, math.nan),
                           dtype=values.dtype)
            full[rows] = values
            columns.append(Column(
                f"{name}.{variable}", full, present, kind=kind,
                unit=None if meta is None else meta.unit,
                causality=None if meta is None else meta.causality,
                description=None if meta is None else meta.description))
    return Table(tuple(columns))


#: The placeholder of a cell without a sample, by NumPy dtype kind (``present`` tells
#: it from a value): objects None, 64-bit integers 0 (exact integers have no NaN).
_FILL = {"O": None, "i": 0, "u": 0}


def _cell(value, kind: str) -> str:
    if kind == "string":
        return "" if value is None else str(value)
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return str(int(value))  # exact, also beyond a double's 53 bits
    value = float(value)
    if not math.isfinite(value):
        return repr(value)  # nan, inf, -inf: float() reads them back
    if kind in ("integer", "boolean") and value.is_integer():
        return str(int(value))
    return repr(value)


def units_path(csv_path: str | os.PathLike) -> Path:
    """The units sidecar of a CSV: ``OUT.csv`` -> ``OUT.units.csv``."""
    path = Path(csv_path)
    return path.with_name(f"{path.stem}.units.csv")


def _replace_atomically(path: Path, write) -> None:
    tmp = path.with_name(f".{path.name}.part")
    try:
        with open(tmp, "w", newline="", encoding="utf-8") as f:
            write(f)
        os.replace(tmp, path)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise RecordingError(f"cannot write: {err.strerror or err}", path=str(path)) from err


def write_csv(table: Table, path: str | os.PathLike) -> tuple[Path, Path]:
    """Write ``path`` and its units sidecar (:func:`units_path`).

    Returns
    -------
    (Path, Path)
        The table and the sidecar.
    """
    path = Path(path)

    def table_rows(f) -> None:
        writer = csv.writer(f)
        writer.writerow(table.names)
        cols = table.columns
        for i in range(len(table)):
            writer.writerow([_cell(c.values[i], c.kind) if c.present[i] else ""
                             for c in cols])

    def unit_rows(f) -> None:
        writer = csv.writer(f)
        writer.writerow(["column", "unit", "causality", "description"])
        for c in table.columns:
            writer.writerow([c.name, c.unit or "", c.causality or "", c.description or ""])

    _replace_atomically(path, table_rows)
    sidecar = units_path(path)
    _replace_atomically(sidecar, unit_rows)
    return path, sidecar


def write_parquet(table: Table, path: str | os.PathLike) -> Path:
    """Write ``path`` as Parquet (needs pyarrow: the ``parquet`` extra).

    Reals are ``double`` (NaN where recorded non-finite), Integers ``int64`` (``uint64``
    for a column the reader holds as uint64: a value beyond int64's range), Booleans
    ``bool``, Strings ``string``; cells without a sample are null. Each field's metadata
    holds ``unit``, ``causality`` and ``description`` where the schema has them.

    Raises
    ------
    RecordingError
        pyarrow is not installed, or the file cannot be written.
    """
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as err:  # optional dependency
        raise RecordingError("--parquet needs pyarrow: pip install 'walkassist[parquet]'",
                             path=str(path)) from err
    arrays, fields = [], []
    for c in table.columns:
        mask = ~c.present
        if c.kind == "string":
            array = pa.array(list(c.values), type=pa.string(), mask=mask)
        elif c.kind == "integer" and c.values.dtype.kind in "iu":  # beyond 2**53: exact
            array = pa.array(c.values, type=pa.from_numpy_dtype(c.values.dtype), mask=mask)
        elif c.kind in ("integer", "boolean"):
            finite = np.isfinite(c.values)
            raw = np.where(finite, c.values, 0)
            array = pa.array(raw.astype(np.int64) if c.kind == "integer" else raw != 0,
                             mask=mask | ~finite)
        else:
            array = pa.array(c.values, type=pa.float64(), mask=mask)
        meta = {k: v for k, v in (("unit", c.unit), ("causality", c.causality),
                                  ("description", c.description)) if v}
        arrays.append(array)
        fields.append(pa.field(c.name, array.type, metadata=meta or None))
    path = Path(path)
    tmp = path.with_name(f".{path.name}.part")
    try:
        pq.write_table(pa.Table.from_arrays(arrays, schema=pa.schema(fields)), tmp)
        os.replace(tmp, path)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise RecordingError(f"cannot write: {err.strerror or err}", path=str(path)) from err
    return path


# -- walkassist export ------------------------------------------------------------

def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``walkassist export``."""
    parser.add_argument("recording", metavar="RUN.mcap", help="a recorded run")
    parser.add_argument("--csv", metavar="OUT.csv",
                        help="write the table as CSV (units in OUT.units.csv)")
    parser.add_argument("--parquet", metavar="OUT.parquet",
                        help="write the table as Parquet (needs the parquet extra)")
    parser.add_argument("--topic", action="append", default=None, metavar="/COMPONENT",
                        help="only this component's channel (repeatable; default: all)")


def main(args: argparse.Namespace) -> int:
    """Export; print one line per file written."""
    if args.csv is None and args.parquet is None:
        raise ConfigurationError("give --csv OUT.csv and/or --parquet OUT.parquet")
    table = run_table(load_all_components(args.recording), topics=args.topic)
    if args.csv is not None:
        for path in write_csv(table, args.csv):
            print(path)
    if args.parquet is not None:
        print(write_parquet(table, args.parquet))
    return 0
