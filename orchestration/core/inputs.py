"""Input files: a CSV that drives unconnected inputs over time, as FMPy's ``--input-file``.

The file has a header line; its first column is ``time`` [s], non-decreasing, and every
other column is named ``instance.variable`` (an unconnected Real input of the system)::

    time,plant.thrust[1],plant.thrust[3]
    0.0,5.0,5.0
    10.0,5.0,5.0
    10.0,0.0,0.0          # a repeated time: a jump (the later row holds from there)
    60.0,0.0,0.0

At every communication point t_k (and at the start time, before initialization ends) the
master sets each driven input to the file's value at t_k: interpolated linearly between
rows (``"linear"``, FMPy's default for continuous inputs) or held from the last row at or
before t_k (``"zoh"``). Before the first row the first value holds, after the last row the
last one. Problems (no time column, times decreasing, a value that is not a finite number,
a column that is not an unconnected Real input) are :class:`ScenarioError` s naming the
file, line and column.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ScenarioError

INTERPOLATIONS = ("linear", "zoh")


@dataclass
class InputTable:
    """The rows of an input file (see the module docstring)."""

    path: Path
    columns: list[str]
    times: np.ndarray          # (n,)
    values: np.ndarray         # (n, len(columns))
    interpolation: str = "linear"

    @classmethod
    def from_csv(cls, path: str | Path, interpolation: str = "linear") -> "InputTable":
        path = Path(path)
        if interpolation not in INTERPOLATIONS:
            raise ScenarioError(f"--input-interpolation must be one of {', '.join(INTERPOLATIONS)}, "
                                f"got {interpolation!r}")
        try:
            with path.open(newline="") as fh:
                rows = list(csv.reader(fh))
        except UnicodeDecodeError:
            raise ScenarioError(f"{path}: not a text (CSV) file") from None
        except OSError as exc:
            raise ScenarioError(f"{path}: cannot be read ({exc.strerror})") from None
        if not rows or [c.strip() for c in rows[0]][:1] != ["time"]:
            raise ScenarioError(f"{path}: the first line must be a header starting with 'time'")
        header = [c.strip() for c in rows[0]]
        columns = header[1:]
        if not columns:
            raise ScenarioError(f"{path}: no input columns after 'time'")
        for c in columns:
            if "." not in c:
                raise ScenarioError(f"{path}: column {c!r} is not named instance.variable")
        if len(set(columns)) != len(columns):
            raise ScenarioError(f"{path}: a column appears twice")
        data = []
        for line, row in enumerate(rows[1:], start=2):
            if not row or all(not x.strip() for x in row):
                continue
            if len(row) != len(header):
                raise ScenarioError(f"{path}, line {line}: {len(row)} fields, the header has {len(header)}")
            try:
                numbers = [float(x) for x in row]
            except ValueError:
                raise ScenarioError(f"{path}, line {line}: every field must be a number") from None
            for name, x in zip(header, numbers):
                if not math.isfinite(x):
                    raise ScenarioError(f"{path}, line {line}, column {name}: {x!r} is not finite")
            if data and numbers[0] < data[-1][0]:
                raise ScenarioError(f"{path}, line {line}: time {numbers[0]!r} is before the "
                                    f"previous row's {data[-1][0]!r} (times must not decrease)")
            data.append(numbers)
        if not data:
            raise ScenarioError(f"{path}: no rows")
        arr = np.array(data, dtype=float)
        return cls(path, columns, arr[:, 0].copy(), arr[:, 1:].copy(), interpolation)

    def at(self, t: float) -> np.ndarray:
        """The values of every column at time ``t`` (see the module docstring)."""
        times, values = self.times, self.values
        if self.interpolation == "zoh" or len(times) == 1:
            i = int(np.searchsorted(times, t, side="right")) - 1
            return values[max(i, 0)]
        # linear; at a repeated time the later row holds from there on
        i = int(np.searchsorted(times, t, side="right"))
        if i == 0:
            return values[0]
        if i == len(times):
            return values[-1]
        t0, t1 = times[i - 1], times[i]
        w = (t - t0) / (t1 - t0)
        return values[i - 1] + w * (values[i] - values[i - 1])
