#!/usr/bin/env bash
# Sourced by the README's commands: find a Python >= 3.12, create or reuse .venv, install the project at the
# versions pinned in constraints.txt (README, "Pinned versions"; scripts/lock.sh upgrades them).
# Override the interpreter with PYTHON=/path/to/python3.12.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${OMNINAV_VENV:-$root/.venv}"

source "$root/scripts/find_python.sh"   # is_312, find_python

if [ ! -x "$venv/bin/python" ] || ! is_312 "$venv/bin/python"; then
  py="$(find_python)"
  echo "creating $venv with $py" >&2
  rm -rf "$venv"
  "$py" -m venv "$venv"
fi
stamp="$venv/.omninav-installed"
# A changed pyproject.toml or lock reinstalls.
want="$(cat "$root/pyproject.toml" "$root/constraints.txt" | sha256sum | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "installing omninav-jax and its dependencies into $venv (first time: several minutes)" >&2
  # (this machine's pip config names local indexes that may be absent: drop those warnings)
  "$venv/bin/python" -m pip install --quiet --upgrade pip 2>&1 | grep -v 'is ignored: it is neither' >&2 || true
  "$venv/bin/python" -m pip install --quiet -c "$root/constraints.txt" -e "$root[test,bench]" 2>&1 | grep -v 'is ignored: it is neither' >&2 || true
  "$venv/bin/python" -c 'import omninav_jax, jax, mujoco' || { echo "install failed" >&2; exit 1; }
  echo "$want" > "$stamp"
fi
export PATH="$venv/bin:$PATH"
export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1 WANDB_MODE="${WANDB_MODE:-offline}"
