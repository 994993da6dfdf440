"""Results of a run: incremental parquet (and CSV) time series, and run metadata.

A run directory holds::

    timeseries.parquet   every recorded output, column "instance.variable", plus "time"
    timeseries.csv       the same, with --csv
    run.json             metadata; "status": "complete", or why not ("failed", "interrupted")
    scenario.toml        the resolved scenario

Rows are buffered in a fixed-size block and written as one parquet row group
(and appended to the CSV) whenever the block is full, so memory stays constant
however long the run. :meth:`TimeSeriesWriter.close` always leaves a readable
file with every row recorded so far; a run that fails keeps what it computed.
``run.json`` is replaced atomically (write, then rename).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

_ARROW = {"Real": pa.float64(), "Integer": pa.int64(), "Enumeration": pa.int64(), "Boolean": pa.bool_()}


def _arrow_column(col: np.ndarray, kind: pa.DataType) -> pa.Array:
    """A column from a numpy slice, without ``pa.array`` (which imports pandas)."""
    n = len(col)
    if pa.types.is_boolean(kind):
        return pa.Array.from_buffers(kind, n, [None, pa.py_buffer(np.packbits(col != 0.0, bitorder="little"))])
    if pa.types.is_integer(kind):
        return pa.Array.from_buffers(kind, n, [None, pa.py_buffer(col.astype(np.int64))])
    return pa.Array.from_buffers(kind, n, [None, pa.py_buffer(np.ascontiguousarray(col))])


class TimeSeriesWriter:
    """Record rows of live value arrays; write parquet row groups of ``block`` rows.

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
    csv : bool
        Also write ``timeseries.csv``.
    block : int
        Rows per row group.

    Each :meth:`append` copies the sources into one preallocated row (slice copies, no
    allocation); columns are selected and typed once per row group, with pyarrow directly
    and without dictionary encoding.
    """

    def __init__(self, directory: Path, columns: list[str], types: list[str],
                 sources: list[np.ndarray], select: np.ndarray, csv: bool = False,
                 block: int = 2048):
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.columns = ["time", *columns]
        self.types = ["Real", *types]
        self.schema = pa.schema([(c, _ARROW.get(t, pa.float64())) for c, t in zip(self.columns, self.types)])
        self.parquet_path = self.directory / "timeseries.parquet"
        self.csv_path = self.directory / "timeseries.csv" if csv else None
        for stale in (self.parquet_path, self.directory / "timeseries.csv"):
            stale.unlink(missing_ok=True)
        self._writer = pq.ParquetWriter(self.parquet_path, self.schema, use_dictionary=False)
        if self.csv_path is not None:
            self.csv_path.write_text(",".join(self.columns) + "\n")
        self._sources = list(sources)
        self._spans = []
        start = 1
        for src in self._sources:
            self._spans.append((start, start + len(src)))
            start += len(src)
        self._select = np.concatenate([[0], 1 + np.asarray(select, dtype=int)])
        self._buf = np.empty((block, start))
        self._n = 0
        self.rows = 0

    def append(self, t: float) -> None:
        """Record one row: the time and the sources' present values."""
        row = self._buf[self._n]
        row[0] = t
        for (a, b), src in zip(self._spans, self._sources):
            row[a:b] = src
        self._n += 1
        self.rows += 1
        if self._n == len(self._buf):
            self.flush()

    def flush(self) -> None:
        if self._n == 0:
            return
        block = self._buf[: self._n][:, self._select]
        arrays = [_arrow_column(block[:, j], field.type) for j, field in enumerate(self.schema)]
        self._writer.write_table(pa.Table.from_arrays(arrays, schema=self.schema))
        if self.csv_path is not None:
            with self.csv_path.open("a") as f:
                np.savetxt(f, block, delimiter=",", fmt="%.17g")
        self._n = 0

    def close(self) -> None:
        """Flush and close; the parquet file is complete and readable afterwards."""
        if self._writer is None:
            return
        try:
            self.flush()
        finally:
            self._writer.close()
            self._writer = None


def write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    """Write JSON to ``path`` via a temporary file and a rename (never half-written)."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=False, default=str) + "\n")
    os.replace(tmp, path)


def read_run(directory: str | Path):
    """Load a run directory: (metadata dict, pandas DataFrame of the time series)."""
    import pandas as pd

    directory = Path(directory)
    meta = json.loads((directory / "run.json").read_text())
    return meta, pd.read_parquet(directory / "timeseries.parquet")
