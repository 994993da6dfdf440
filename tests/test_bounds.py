"""Every size and count a user gives has a bound with a clear error, or costs memory in
proportion to what it holds (issue 20, item 7).

Expected values: the bounds of docs/guarantees.md (``--workers`` at most 4 per CPU; at most
``$ODIN_COSIM_MAX_RUNS`` = 10 000 runs per campaign; sweep and scenario files of at most 16
MiB); an input file's values parsed by numpy's reader are the values Python's ``float``
reads (the row-by-row reader, compared), and parsing allocates in proportion to the
values (tracemalloc's count of bytes, not a time).
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from orchestration import cli  # noqa: E402
from orchestration.campaign.executor import check_options, check_workers, max_workers  # noqa: E402
from orchestration.campaign.spec import load_sweep  # noqa: E402
from orchestration.core import inputs  # noqa: E402
from orchestration.core.inputs import InputTable  # noqa: E402
from orchestration.errors import ScenarioError, SweepError  # noqa: E402
from tests.sweep_helpers import write  # noqa: E402


def one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


# --------------------------------------------------------------------------- workers, runs
def test_a_hundred_billion_workers_are_refused_at_once(tmp_path, capsys, monkeypatch):
    """Issue 20: ``sweep S.toml --workers 100000000000`` grew to 23 GiB until the OOM killer
    ended it. Refused before any cluster is started (start_client is never reached)."""
    from orchestration.campaign import executor

    def no_cluster(*a, **k):
        raise AssertionError("a cluster was started")

    monkeypatch.setattr(executor, "start_client", no_cluster)
    p = write(tmp_path, "base = 'station-hinf'\nduration = 0.1\n[grid]\nseed = [1]\n")
    assert cli.main(["sweep", str(p), "--out", str(tmp_path / "o"), "--quiet",
                     "--workers", "100000000000"]) == 2
    line = one_line(capsys)
    assert line.startswith("odin-cosim sweep: --workers: 100000000000 worker processes, more than")
    assert not (tmp_path / "o").exists()
    assert cli.main(["paper", "--workers", "100000000000", "--out", str(tmp_path / "p")]) == 2
    assert "--workers: 100000000000" in one_line(capsys) and not (tmp_path / "p").exists()


def test_the_worker_bound_is_four_per_cpu():
    assert check_workers(max_workers()) == max_workers()
    with pytest.raises(SweepError, match=rf"more than {max_workers()} \(4 per CPU"):
        check_options(workers=max_workers() + 1)


@pytest.mark.parametrize("text, says", [
    ("[sample]\nn = 1000000000\nseed = 1\n[sample.params]\nseed = { randint = [0, 9] }\n",
     "1000000000 runs (1 x 1000000000: controllers, grid values, sample points)"),
    ("[grid]\nseed = [" + ", ".join(map(str, range(200))) + "]\n\"current.speed_mean\" = ["
     + ", ".join(f"{0.001 * i}" for i in range(1, 101)) + "]\n", "20000 runs (1 x 200 x 100"),
])
def test_a_campaign_of_too_many_runs_is_refused_before_it_is_planned(tmp_path, text, says):
    p = write(tmp_path, "base = 'station-hinf'\nduration = 0.1\n" + text)
    with pytest.raises(SweepError, match=r"more than the limit of 10000 runs per campaign; raise "
                                         r"\$ODIN_COSIM_MAX_RUNS") as exc:
        load_sweep(p)
    assert says in str(exc.value)


def test_the_run_limit_can_be_raised(tmp_path, monkeypatch):
    p = write(tmp_path, "base = 'station-hinf'\nduration = 0.1\n[grid]\nseed = [1, 2, 3]\n")
    monkeypatch.setenv("ODIN_COSIM_MAX_RUNS", "2")
    with pytest.raises(SweepError, match="3 runs"):
        load_sweep(p)
    monkeypatch.setenv("ODIN_COSIM_MAX_RUNS", "3")
    assert len(load_sweep(p).grid[0].values) == 3


def test_paper_seed_counts_are_bounded_by_the_campaign_limit(tmp_path, capsys):
    assert cli.main(["paper", "--seeds", "1000000000", "--out", str(tmp_path / "p")]) == 2
    assert "--seeds 1000000000: 2000000000 runs in one campaign" in one_line(capsys)
    assert not (tmp_path / "p").exists()


def test_a_huge_sweep_file_is_refused_unread(tmp_path):
    p = tmp_path / "big.toml"
    p.write_text("base = 'station-hinf'\n" + "# padding\n" * (2 * 1024**2))
    with pytest.raises(SweepError, match="more than a sweep file may have"):
        load_sweep(p)


# --------------------------------------------------------------------------- the input file
def _csv(path, times, values, fmt=repr):
    with open(path, "w") as f:
        f.write("time," + ",".join(f"plant.thrust[{i + 1}]" for i in range(values.shape[1])) + "\n")
        for t, row in zip(times, values):
            f.write(",".join(fmt(float(x)) for x in (t, *row)) + "\n")


@settings(max_examples=60, deadline=None)
@given(st.lists(st.lists(st.floats(allow_nan=False, allow_infinity=False, width=64), min_size=3, max_size=3),
                min_size=1, max_size=40),
       st.sampled_from([repr, lambda x: f"{x:.17g}", lambda x: f" {x!r} ", lambda x: f'"{x!r}"']))
def test_the_fast_reader_reads_what_pythons_float_reads(tmp_path_factory, rows, fmt):
    """Property: numpy's reader and the row-by-row reader (Python's float) give the same
    float64 values, bit for bit, for any finite values however written."""
    values = np.array(rows)
    times = np.arange(len(values), dtype=float)
    p = tmp_path_factory.mktemp("csv") / "in.csv"
    _csv(p, times, values, fmt)
    fast = InputTable.from_csv(p)
    with open(p, newline="") as fh:
        cols, _, width = inputs._header(p, fh)
        slow = inputs._rows(p, fh, cols, width)
    assert fast.values.tobytes() == slow[:, 1:].tobytes() and fast.times.tobytes() == slow[:, 0].tobytes()


def test_a_big_input_file_costs_memory_in_proportion_to_its_values(tmp_path):
    """Issue 20: a 41 MB --input CSV took 1.35 GB (a list of Python rows). The bytes
    allocated while parsing (tracemalloc, numpy's buffers included) stay within a small
    multiple of the float64 values themselves: 8 bytes a value."""
    n, k = 200_000, 8
    rng = np.random.default_rng(7)
    _csv(tmp_path / "big.csv", np.arange(n) * 0.01, rng.uniform(-50, 50, (n, k)), fmt=lambda x: f"{x:.6f}")
    tracemalloc.start()
    try:
        table = InputTable.from_csv(tmp_path / "big.csv")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    values = n * (k + 1) * 8
    assert table.values.shape == (n, k)
    assert peak < 4 * values + (1 << 20), (peak, values)


def test_a_problem_in_a_big_file_is_still_named_by_its_line(tmp_path):
    n = 50_000
    p = tmp_path / "bad.csv"
    _csv(p, np.arange(n) * 0.01, np.ones((n, 2)))
    lines = p.read_text().splitlines()
    lines[40_001] = "400.0,1.0,abc"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(ScenarioError, match=r"bad\.csv, line 40002: every field must be a number"):
        InputTable.from_csv(p)
    lines[40_001] = "1e-3,1.0,1.0"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(ScenarioError, match=r"line 40002: time 0\.001 is before the previous row's 399\.99"):
        InputTable.from_csv(p)


def test_huge_scenario_and_system_files_are_refused_unread(tmp_path):
    from orchestration.core.scenario import load_scenario
    from orchestration.core.ssp import read_ssd
    from orchestration.errors import SystemFileError

    p = tmp_path / "big.toml"
    p.write_text("system = 'closed_loop'\n" + "# padding\n" * (2 * 1024**2))
    with pytest.raises(ScenarioError, match="more than a scenario file may have"):
        load_scenario(p)
    s = tmp_path / "big.ssd"
    with open(s, "wb") as f:
        f.truncate(65 * 1024**2)  # sparse: no disk used
    with pytest.raises(SystemFileError, match="more than a system file may have"):
        read_ssd(s)
