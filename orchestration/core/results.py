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


class TimeSeriesWriter:
    """Append rows of floats; write parquet row groups of ``block`` rows.

    Parameters
    ----------
    directory : Path
        Run directory (created).
    columns : list of str
        ``instance.variable`` names (without ``time``).
    types : list of str
        FMI type of each column (Real, Integer, Boolean) for the parquet schema.
    csv : bool
        Also write ``timeseries.csv``.
    block : int
        Rows per row group.
    """

    def __init__(self, directory: Path, columns: list[str], types: list[str], csv: bool = False,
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
        self._writer = pq.ParquetWriter(self.parquet_path, self.schema)
        if self.csv_path is not None:
            self.csv_path.write_text(",".join(self.columns) + "\n")
        self._buf = np.empty((block, len(self.columns)))
        self._n = 0
        self.rows = 0

    def append(self, t: float, values: np.ndarray) -> None:
        """Record one row: the time and the values in column order."""
        row = self._buf[self._n]
        row[0] = t
        row[1:] = values
        self._n += 1
        self.rows += 1
        if self._n == len(self._buf):
            self.flush()

    def flush(self) -> None:
        if self._n == 0:
            return
        block = self._buf[: self._n]
        arrays = []
        for j, field in enumerate(self.schema):
            col = block[:, j]
            if pa.types.is_boolean(field.type):
                arrays.append(pa.array(col != 0.0))
            elif pa.types.is_integer(field.type):
                arrays.append(pa.array(col.astype(np.int64)))
            else:
                arrays.append(pa.array(col))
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
