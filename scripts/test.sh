#!/usr/bin/env bash
# The test command: creates / reuses .venv (Python 3.12), installs the project, runs the whole suite.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$root"
exec python -m pytest "$@"
