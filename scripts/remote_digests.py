"""Every shipped scenario with components remote, against the same scenario in-process.

    .venv/bin/python scripts/remote_digests.py [--instance controller ...] [--via own,unix,tcp]
                                               [--scenario NAME ...] [--duration S]

For each shipped scenario that has the instances (default: the controller), runs it
in-process and with those instances behind proxy FMUs (``--via``: ``own`` = each instance
its own backend process, ``unix`` = a server on a Unix socket, ``tcp`` = a server on TCP
loopback), full length unless ``--duration``, and compares the time series with
scripts/scenario_digests.py's digest (every column's float64 bytes). Prints one line per
scenario and way; exits 1 if any differs.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))


def main(argv: list[str] | None = None) -> int:
    import pandas as pd

    from orchestration import config
    from orchestration.core.run import run_scenario
    from orchestration.core.scenario import load_scenario
    from orchestration.core.ssp import read_ssd
    from orchestration.remote.launcher import start_backend
    from orchestration.remote.scenarios import component_fmu, with_proxies
    from scenario_digests import digest

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--instance", action="append", help="instance to run remote (default: controller)")
    ap.add_argument("--via", default="own,unix,tcp", help="own, unix, tcp (comma-separated)")
    ap.add_argument("--scenario", action="append", help="only these scenarios (default: all shipped)")
    ap.add_argument("--duration", type=float, help="override the scenarios' durations [s]")
    args = ap.parse_args(argv)
    instances = args.instance or ["controller"]
    ways = [w for w in args.via.split(",") if w]
    names = args.scenario or sorted(p.stem for p in config.SCENARIO_DIR.glob("*.toml"))
    different = 0
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name in names:
            scenario = load_scenario(name)
            if args.duration is not None:
                scenario = scenario.with_overrides(duration=args.duration)
            if not set(instances) <= set(read_ssd(scenario.system).components):
                print(f"{name:24s} skipped (no {', '.join(instances)})", flush=True)
                continue

            def run(sc, out):
                res = run_scenario(sc, out, progress=False)
                if res.status != "complete":
                    raise SystemExit(f"{name}: {out.name} run {res.status}: {res.error}")
                return digest(pd.read_parquet(out / "timeseries.parquet"))

            want = run(scenario, tmp / name / "in-process")
            for way in ways:
                backends = []
                try:
                    connect = None
                    if way != "own":
                        backends = [start_backend(component_fmu(scenario, i),
                                                  None if way == "unix" else "tcp://127.0.0.1:0")
                                    for i in instances]
                        connect = {i: b.address for i, b in zip(instances, backends)}
                    remote = with_proxies(scenario, instances, tmp / name / f"proxies-{way}", connect)
                    got = run(remote, tmp / name / way)
                finally:
                    for b in backends:
                        b.stop()
                same = got == want
                different += not same
                print(f"{name:24s} {way:5s} {got}  {'identical' if same else 'DIFFERENT'}", flush=True)
    return 1 if different else 0


if __name__ == "__main__":
    from orchestration.procs import run_and_exit

    run_and_exit(main)
