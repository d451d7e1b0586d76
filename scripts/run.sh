#!/usr/bin/env bash
# The main job: creates / reuses .venv (Python 3.12), installs the project, runs `omninav` with the
# given arguments (default: `omninav run configs/quick.yaml`).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$root"
if [ "$#" -eq 0 ]; then set -- run configs/quick.yaml; fi
exec python -m omninav_jax.cli "$@"
