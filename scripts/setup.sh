#!/usr/bin/env bash
# Install odin-cosim and what it needs on a fresh machine (Debian/Ubuntu or any
# machine with Python 3.10+).
#   bash scripts/setup.sh        -> the package and the paper job
#   bash scripts/setup.sh test   -> also the test and cross-check tools
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
extra=""
if [ "${1:-}" = "test" ]; then
    extra="[test]"
    # ecospy (the Ecos FMI master, used by the cross-check tests) links against
    # Debian's libtbb12.
    if ! ldconfig -p 2>/dev/null | grep -q libtbb.so.12; then
        if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
            apt-get update -qq && apt-get install -y -qq libtbb12 >/dev/null
        else
            echo "scripts/setup.sh: libtbb12 missing; install it (apt-get install libtbb12) for the Ecos cross-checks" >&2
        fi
    fi
fi
"$PY" -m pip install --quiet --disable-pip-version-check -e ".${extra}"
