#!/usr/bin/env bash
# The test command: creates / reuses .venv (Python 3.12), installs the project, runs the whole suite.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$root"
# Two worker processes, each taking whole files (a module's compiled programs stay in one process): most of
# the suite's time is tracing and XLA compiles that use ~1.3 cores, so on 2 cores this more than halves the wall time
# (measured 883 s vs 2,161 s). OMNINAV_TEST_WORKERS=0 runs in this process; later -n / --dist override.
exec python -m pytest -n "${OMNINAV_TEST_WORKERS:-2}" --dist loadfile "$@"
