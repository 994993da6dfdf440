"""``odin-cosim``: build, check and run the ODIN co-simulation.

Sub-commands are small functions over the library; each returns an exit code
(0 success, non-zero with a one-line reason on stderr).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


class CliError(Exception):
    """A user-facing error: printed as one line, exit code 2."""


def cmd_build(args) -> int:
    from fmus.build import build_all

    for built in build_all(Path(args.out), args.models or None):
        print(f"built {built.path}  guid {built.guid}")
    return 0


def _fmu_files(args) -> list[Path]:
    from fmus import FMU_SOURCES, FMUS_DIR

    if args.fmus:
        return [Path(f) for f in args.fmus]
    return [Path(FMUS_DIR) / f"{name}.fmu" for name in FMU_SOURCES]


def cmd_validate(args) -> int:
    from orchestration.checks import check_fmu

    failed = 0
    for path in _fmu_files(args):
        problems = check_fmu(path)
        if problems:
            failed += 1
            for p in problems:
                print(p)
        else:
            print(f"{path.name}: no problems")
    if failed:
        raise CliError(f"{failed} FMU(s) with problems")
    return 0


def cmd_info(args) -> int:
    from fmpy import read_model_description

    path = Path(args.fmu)
    if not path.is_file():
        from fmus import FMUS_DIR

        candidate = Path(FMUS_DIR) / f"{args.fmu}.fmu"
        if not candidate.is_file():
            raise CliError(f"no FMU file {args.fmu!r} (nor {candidate})")
        path = candidate
    md = read_model_description(str(path))
    print(f"{md.modelName}  (FMI {md.fmiVersion}, guid {md.guid})")
    if md.description:
        print(f"  {md.description}")
    if md.defaultExperiment is not None:
        de = md.defaultExperiment
        print(f"  default experiment: start {de.startTime}, stop {de.stopTime}, step {de.stepSize}")
    for causality in ("parameter", "input", "output"):
        vs = [v for v in md.modelVariables if v.causality == causality]
        print(f"  {causality}s ({len(vs)}):")
        for v in vs:
            start = f" = {v.start}" if v.start is not None else ""
            print(f"    {v.name:24s} {v.type:8s}{start}  {v.description or ''}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from fmus import FMUS_DIR

    parser = argparse.ArgumentParser(prog="odin-cosim", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("build", help="build every FMU into build/fmus/<ModelName>.fmu")
    p.add_argument("models", nargs="*", help="model names (default: all)")
    p.add_argument("--out", default=str(FMUS_DIR), help="destination folder (default: %(default)s)")
    p.set_defaults(func=cmd_build)

    p = sub.add_parser("validate", help="fmpy's checks and ours on every FMU; non-zero exit on a problem")
    p.add_argument("fmus", nargs="*", help="FMU files (default: every built FMU)")
    p.set_defaults(func=cmd_validate)

    p = sub.add_parser("info", help="describe one FMU (file or model name)")
    p.add_argument("fmu")
    p.set_defaults(func=cmd_info)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from fmus.build import BuildError

    try:
        return args.func(args)
    except (CliError, BuildError) as exc:
        print(f"odin-cosim {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"odin-cosim {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
