"""Results of a run: a time series that survives faults, and the run's metadata.

A run directory holds::

    timeseries.parquet   every recorded output, column "instance.variable", plus "time";
                         each column's unit and description in its field metadata
    timeseries.csv       the same, with --csv
    run.json             metadata; "status": "running", "complete", "failed",
                         "interrupted" or "killed" (found by ``odin-cosim recover``)
    scenario.toml        the resolved scenario
    checkpoint.json      the last checkpoint (``--checkpoint-every``): the run resumes there
    .parts/              while the run goes on: the rows, one complete parquet file per flush
    .lock                held by the process that writes the directory

**Nothing computed is lost.** Rows are buffered and written as small *complete* parquet
files ``.parts/part-NNNNN.parquet`` of at most ``block`` rows (2048; each written to a
temporary name, synced, renamed) whenever ``flush_seconds`` of wall time have passed or the
buffer is full: a run killed with SIGKILL keeps every row up to its last flush, about a
second. At the end the parts are assembled into ``timeseries.parquet`` (one row group per
part, the same temporary-name-and-rename) and removed. Until the first flush the buffer
holds up to :data:`BLOCK_BYTES` of rows (its pages are touched only as rows arrive), so a
run that ends within a second, as most single runs do, writes ``timeseries.parquet`` from
it directly, once, with no parts; after the first flush it is ``block`` rows.
If that fails (a full disk), the parts stay,
readable, and :func:`recover` assembles them later; :func:`recover` also repairs a
``run.json`` left at "running" by a killed process. Memory stays constant however long the
run; the row groups are built with pyarrow directly and the parts are read back through
``pyarrow.parquet.ParquetFile`` (no pandas, no ``pyarrow.dataset``, no dictionary encoding).
``run.json`` is replaced atomically (write, sync, rename).
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import ConfigError, OdinCosimError
from .files import json_bytes

_ARROW = {"Real": pa.float64(), "Integer": pa.int64(), "Enumeration": pa.int64(), "Boolean": pa.bool_()}
PARTS = ".parts"
#: The rows a writer may hold before its first flush [bytes] (docs/performance.md: a run
#: that fits is written once; pages are touched only as rows arrive).
BLOCK_BYTES = 16 << 20
#: Rows per part (and per row group of timeseries.parquet).
MIN_BLOCK_ROWS = 2048
TIMESERIES = "timeseries.parquet"
LOCK = ".lock"
#: Files of a run that a new run into the same directory replaces (never mixes).
RUN_FILES = ("timeseries.parquet", "timeseries.csv", "run.json", "scenario.toml",
             "checkpoint.json")


class ResultsError(OdinCosimError, OSError):
    """A run directory cannot be written or read; the message names the file."""


def _arrow_column(col: np.ndarray, kind: pa.DataType) -> pa.Array:
    """A column from a contiguous numpy vector, without ``pa.array`` (which imports pandas)."""
    n = len(col)
    if pa.types.is_boolean(kind):
        return pa.Array.from_buffers(kind, n, [None, pa.py_buffer(np.packbits(col != 0.0, bitorder="little"))])
    if pa.types.is_integer(kind):
        return pa.Array.from_buffers(kind, n, [None, pa.py_buffer(col.astype(np.int64))])
    return pa.Array.from_buffers(kind, n, [None, pa.py_buffer(np.ascontiguousarray(col))])


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # pragma: no cover - not every file system allows it
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a synced temporary file and a rename."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    """Write RFC 8259 JSON (:func:`~orchestration.core.files.json_bytes`: no NaN) to
    ``path`` via a temporary file and a rename (never half-written)."""
    write_bytes_atomic(path, json_bytes(data))


def schema_for(columns: Sequence[str], types: Sequence[str], units: Sequence[str | None] | None = None,
               descriptions: Sequence[str | None] | None = None) -> pa.Schema:
    """The parquet schema of a time series: ``time`` first, units as field metadata."""
    fields = []
    for j, (name, kind) in enumerate(zip(columns, types)):
        meta = {}
        if units is not None and units[j]:
            meta["unit"] = units[j]
        if descriptions is not None and descriptions[j]:
            meta["description"] = descriptions[j]
        fields.append(pa.field(name, _ARROW.get(kind, pa.float64()), metadata=meta or None))
    return pa.schema(fields)


class TimeSeriesWriter:
    """Record rows of live value arrays into a run directory (see the module docstring).

    Parameters
    ----------
    directory : Path
        Run directory (created).
    columns : list of str
        ``instance.variable`` names (without ``time``).
    types : list of str
        FMI type of each column (Real, Integer, Boolean) for the parquet schema.
    sources : list of ndarray
        The live arrays the values are copied from at each :meth:`append` (the master's
        value store, :meth:`orchestration.core.master.Master.record_layout`).
    select : ndarray of int
        For each column, its index in the concatenation of ``sources``.
    units, descriptions : list of str, optional
        Per column, written into the field metadata (``time`` is in s).
    csv : bool
        Also write ``timeseries.csv``.
    block : int, optional
        Rows per part (row group); default :data:`MIN_BLOCK_ROWS`. Before the first flush
        the buffer holds up to :data:`BLOCK_BYTES` of rows (at least ``block``).
    flush_seconds : float
        A part is also written when this much wall time has passed since the last one.
    first_part : int
        Index of the first part this writer writes (a resumed run continues the count).
    background : bool
        Write the parts in a thread of their own, so that a flush (its write and its sync,
        milliseconds on a busy disk) does not hold up the step loop: for paced runs. A
        failed write is raised by the next :meth:`flush`, :meth:`mark` or :meth:`close`.
    """

    def __init__(self, directory: Path, columns: list[str], types: list[str],
                 sources: list[np.ndarray], select: np.ndarray, *, units=None,
                 descriptions=None, csv: bool = False, block: int | None = None,
                 flush_seconds: float = 1.0, first_part: int = 0, background: bool = False):
        self.directory = Path(directory)
        self.parts_dir = self.directory / PARTS
        self.parts_dir.mkdir(parents=True, exist_ok=True)
        self.columns = ["time", *columns]
        self.types = ["Real", *types]
        self.schema = schema_for(self.columns, self.types,
                                 ["s", *(units or [None] * len(columns))],
                                 ["communication point", *(descriptions or [None] * len(columns))])
        self.parquet_path = self.directory / TIMESERIES
        self.csv_path = self.directory / "timeseries.csv" if csv else None
        if self.csv_path is not None and not self.csv_path.exists():
            self.csv_path.write_text(",".join(self.columns) + "\n")
        self._sources = list(sources)
        start = 1 + sum(len(src) for src in self._sources)
        self._select = np.concatenate([[0], 1 + np.asarray(select, dtype=int)])
        self._block = block = block or MIN_BLOCK_ROWS
        self._width = start
        self._set_buffer(max(block, BLOCK_BYTES // (8 * start)))
        self._first_part = first_part
        self._n = 0
        self.rows = 0            # rows appended by this writer
        self.parts = first_part  # parts written so far (the next part's index)
        self.flush_seconds = float(flush_seconds)
        self._last_flush = time.monotonic()
        self._closed = False
        self._pool = self._pending = None
        if background:
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(1, thread_name_prefix="odin-cosim-recorder")

    def append(self, t: float) -> None:
        """Record one row: the time and the sources' present values."""
        n = self._n
        self._buf[n, 0] = t
        np.concatenate(self._sources, out=self._row[n])  # one copy, cast to float
        self._n = n = n + 1
        self.rows += 1
        if n == self._capacity or (
                not n & 127 and time.monotonic() - self._last_flush > self.flush_seconds):
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows as the next part (a complete parquet file)."""
        if self._n == 0:
            return
        self._wait()  # a part written in the background that failed is raised here first
        n, done, jobs = self._n, 0, []
        while done < n:  # parts of at most `block` rows
            end = min(n, done + self._block)
            columns, table = self._table(done, end)
            jobs.append((self.parts_dir / f"part-{self.parts:05d}.parquet", table, columns))
            self.parts += 1
            done = end
        self._n = 0
        self._last_flush = time.monotonic()
        if self._capacity > self._block:  # from now on a part's worth (the rest is freed)
            self._set_buffer(self._block)
        if self._pool is None:
            self._write(jobs)
        else:
            self._pending = self._pool.submit(self._write, jobs)

    def _write(self, jobs) -> None:
        for path, table, columns in jobs:
            write_part(path, table)
            self._write_csv(columns)

    def _shutdown(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def _wait(self) -> None:
        """Wait for the part being written in the background; raise its error."""
        pending, self._pending = self._pending, None
        if pending is not None:
            pending.result()

    def mark(self) -> tuple[int, int, int]:
        """Where the series stands, after a :meth:`flush`: (parts, rows, bytes of the CSV),
        for :meth:`rewind`."""
        self.flush()
        self._wait()
        csv = self.csv_path.stat().st_size if self.csv_path is not None else 0
        return self.parts, self.rows, csv

    def rewind(self, mark: tuple[int, int, int]) -> None:
        """Drop every row recorded after :meth:`mark` returned ``mark`` (the parts written
        since, the buffered rows, the CSV lines), as if they had never been recorded."""
        parts, rows, csv = mark
        try:
            self._wait()  # (a part written since the mark goes too; its error does not matter)
        except OSError:
            pass
        for part in part_files(self.directory)[parts:]:
            part.unlink()
        self._n = 0
        self.parts, self.rows = parts, rows
        if self.csv_path is not None:
            with self.csv_path.open("r+b") as f:
                f.truncate(csv)

    def _set_buffer(self, rows: int) -> None:
        self._buf = np.empty((rows, self._width))
        self._row = self._buf[:, 1:]
        self._capacity = rows

    def _table(self, start: int = 0, end: int | None = None) -> tuple[np.ndarray, pa.Table]:
        """Buffered rows [start, end): (the selected columns, each contiguous; as an arrow
        table)."""
        columns = self._buf[start:self._n if end is None else end].T[self._select]  # one copy
        arrays = [_arrow_column(columns[j], field.type) for j, field in enumerate(self.schema)]
        return columns, pa.Table.from_arrays(arrays, schema=self.schema)

    def _write_csv(self, columns: np.ndarray) -> None:
        if self.csv_path is not None:
            with self.csv_path.open("a") as f:
                np.savetxt(f, columns.T, delimiter=",", fmt="%.17g")
                f.flush()
                os.fsync(f.fileno())

    def close(self) -> None:
        """Flush and assemble ``timeseries.parquet`` from the parts; the parts go away (if
        nothing was flushed yet, the block is written as ``timeseries.parquet`` directly).

        Raises :class:`ResultsError` if the rows cannot be written (the parts written so far
        stay, readable; :func:`recover` assembles them). A second call does nothing.
        """
        if self._closed:
            return
        self._closed = True
        try:
            self._wait()
        except BaseException:  # a part failed: the rows written so far still become the series
            self._shutdown()
            assemble(self.directory, self.schema)
            raise
        self._shutdown()
        if self._n and self.parts == self._first_part == 0 and not part_files(self.directory):
            # nothing flushed yet: the block is the whole series, written once
            columns, table = self._table()
            try:
                write_series(self.directory, [table], self.schema)
            except ResultsError as exc:
                try:  # keep the rows as a part if the disk allows it
                    self.flush()
                except OSError as again:
                    raise ResultsError(f"{exc}; keeping them as a part failed too ({again})") from None
                raise ResultsError(f"{exc}; the {self.rows} rows are kept in "
                                   f"{self.parts_dir}, 'odin-cosim recover {self.directory}' "
                                   f"assembles them") from None
            self._write_csv(columns)
            self._n = 0
            self._remove_parts_dir()
            return
        try:
            self.flush()
        finally:
            assemble(self.directory, self.schema)

    def _remove_parts_dir(self) -> None:
        try:
            self.parts_dir.rmdir()
        except OSError:
            pass


def write_part(path: Path, table: pa.Table) -> None:
    """One part: a complete parquet file, via a synced temporary file and a rename.

    Neither compressed nor with column statistics: a part lives until the run's end, when
    :func:`assemble` writes the rows again (with both); on the series, compression gains
    nothing and both cost time at every flush (docs/performance.md)."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        pq.write_table(table, tmp, use_dictionary=False, compression="none",
                       write_statistics=False)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _read_parquet(path: Path, columns: list[str] | None = None) -> pa.Table:
    """One parquet file as a table, through ``ParquetFile`` (``pq.read_table`` goes through
    ``pyarrow.dataset``, which imports pandas: 0.3 to 0.9 s at the end of every run)."""
    with pq.ParquetFile(path) as f:
        return f.read(columns=columns)


def part_files(directory: Path) -> list[Path]:
    return sorted((Path(directory) / PARTS).glob("part-*.parquet"))


def assemble(directory: Path, schema: pa.Schema | None = None) -> int:
    """Join the parts of ``directory`` into ``timeseries.parquet``; returns its rows.

    Without parts an existing ``timeseries.parquet`` is kept. On failure (a full disk) the
    partial file is removed, the parts stay and :class:`ResultsError` says why.
    """
    directory = Path(directory)
    parts = part_files(directory)
    target = directory / TIMESERIES
    if not parts:
        if target.exists():
            return pq.ParquetFile(target).metadata.num_rows
        if schema is None:
            return 0
    rows = write_series(directory, (_read_parquet(part) for part in parts), schema, len(parts))
    for part in parts:
        part.unlink(missing_ok=True)
    try:
        (directory / PARTS).rmdir()
    except OSError:
        pass
    return rows


def write_series(directory: Path, tables, schema: pa.Schema | None = None, parts: int = 0) -> int:
    """Write ``timeseries.parquet`` of ``directory`` from ``tables`` (one row group each; the
    schema of the first if ``schema`` is None), via a synced temporary file and a rename;
    returns the rows. On failure the partial file is removed and :class:`ResultsError` says
    why (and where the ``parts`` that keep the rows are, if any)."""
    directory = Path(directory)
    target = directory / TIMESERIES
    tmp = directory / f".{TIMESERIES}.tmp"
    rows = 0
    try:
        writer = None
        try:
            for table in tables:
                if writer is None:
                    writer = pq.ParquetWriter(tmp, schema or table.schema, use_dictionary=False)
                writer.write_table(table)
                rows += table.num_rows
            if writer is None:  # no rows at all: an empty, readable file
                writer = pq.ParquetWriter(tmp, schema, use_dictionary=False)
        finally:
            if writer is not None:
                writer.close()
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, target)
        _fsync_dir(directory)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        kept = (f"; the {parts} parts in {directory / PARTS} keep the rows, 'odin-cosim recover "
                f"{directory}' assembles them") if parts else ""
        raise ResultsError(f"{target}: the time series could not be written ({exc}){kept}") from None
    return rows


class RunLock:
    """An exclusive lock on a run directory (``.lock``, held while a process writes it)."""

    def __init__(self, directory: Path):
        self.directory = Path(directory)
        self.path = self.directory / LOCK
        self._fd: int | None = None

    def acquire(self) -> "RunLock":
        try:
            self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise ConfigError(f"{self.directory}: cannot write the run directory ({exc.strerror})") from None
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(self._fd)
            self._fd = None
            if exc.errno in (errno.EAGAIN, errno.EACCES):
                holder = ""
                try:
                    holder = f" (pid {self.path.read_text().strip()})"
                except OSError:
                    pass
                raise ConfigError(f"{self.directory}: another run is writing this directory"
                                  f"{holder}; wait for it, or choose another --out") from None
            raise
        os.ftruncate(self._fd, 0)
        os.write(self._fd, f"{os.getpid()}\n".encode())
        return self

    def release(self) -> None:
        if self._fd is not None:
            try:
                fcntl.flock(self._fd, fcntl.LOCK_UN)
            finally:
                os.close(self._fd)
                self._fd = None
            self.path.unlink(missing_ok=True)

    def __enter__(self) -> "RunLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def clear_run(directory: Path) -> None:
    """Remove what an earlier run left in ``directory`` (its files and parts), nothing else."""
    directory = Path(directory)
    for name in RUN_FILES:
        (directory / name).unlink(missing_ok=True)
    for part in part_files(directory):
        part.unlink()
    for tmp in directory.glob(".*.tmp"):
        tmp.unlink(missing_ok=True)


def recover(directory: str | Path) -> dict[str, Any]:
    """Make a run directory whole after a crash: assemble the parts, repair ``run.json``.

    A ``run.json`` that still says "running" (the process was killed: SIGKILL, power loss)
    becomes "killed", with the rows recovered and where the run stopped. Refused while a
    process holds the directory's lock. Returns the repaired metadata.
    """
    directory = Path(directory)
    if not (directory / "run.json").is_file():
        raise ResultsError(f"{directory}: no run.json (not a run directory)")
    with RunLock(directory):
        meta = json.loads((directory / "run.json").read_text())
        rows = assemble(directory)
        if meta.get("status") == "running":
            meta["status"] = "killed"
            meta["error"] = "the run process ended without finishing (killed?); recovered"
        meta["rows"] = rows
        if rows:
            t = _read_parquet(directory / TIMESERIES, columns=["time"]).column("time")
            meta["end_time"] = float(t[rows - 1].as_py())
            meta["stopped_at"] = f"after {rows} recorded rows, t = {meta['end_time']:g} s"
        meta["recovered"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        write_json_atomic(directory / "run.json", meta)
    return meta


def read_run(directory: str | Path, columns: list[str] | None = None):
    """Load a run directory: (metadata dict, pandas DataFrame of the time series).

    ``columns``: read only these (those the run did not record are left out), not all.
    """
    import pandas as pd

    directory = Path(directory)
    meta = json.loads((directory / "run.json").read_text())
    if columns is None:
        return meta, pd.read_parquet(directory / TIMESERIES)
    import pyarrow.parquet as pq

    have = set(pq.ParquetFile(directory / TIMESERIES).schema_arrow.names)
    return meta, pd.read_parquet(directory / TIMESERIES, columns=[c for c in columns if c in have])
