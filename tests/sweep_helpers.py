"""Small helpers the campaign tests share: a pair of controllers and a sweep file writer."""

from __future__ import annotations

import textwrap
from pathlib import Path

#: The paper's station-keeping pair, set-point tracking the baseline.
PAIR = """
baseline = "setpoint"
[controllers.setpoint]
scenario = "station-setpoint"
[controllers.hinf]
scenario = "station-hinf"
"""


def write(tmp_path: Path, body: str, name: str = "sw.toml") -> Path:
    """Write a sweep file (``body`` dedented) into ``tmp_path``; its path."""
    p = tmp_path / name
    p.write_text(textwrap.dedent(body))
    return p
