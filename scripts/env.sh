#!/usr/bin/env bash
# Sourced by the README's commands: find a Python >= 3.12, create or reuse .venv, install the project.
# Override the interpreter with PYTHON=/path/to/python3.12.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${OMNINAV_VENV:-$root/.venv}"

is_312() { "$@" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 12) else 1)' >/dev/null 2>&1; }

find_python() {
  if [ -n "${PYTHON:-}" ]; then
    is_312 "$PYTHON" && { echo "$PYTHON"; return; }
    echo "PYTHON=$PYTHON is not Python >= 3.12" >&2; exit 1
  fi
  # 3.12 is what the project is tested on; newer ones are a fallback.
  command -v python3.12 >/dev/null 2>&1 && is_312 python3.12 && { command -v python3.12; return; }
  # pyenv shims only run with a version selected: ask pyenv for an installed 3.12, then newer.
  if command -v pyenv >/dev/null 2>&1; then
    for v in $(pyenv versions --bare 2>/dev/null | grep -E '^3\.12(\.[0-9]+)?$' | sort -V -r) \
             $(pyenv versions --bare 2>/dev/null | grep -E '^3\.(1[3-9])(\.[0-9]+)?$' | sort -V); do
      p="$(pyenv root)/versions/$v/bin/python"
      is_312 "$p" && { echo "$p"; return; }
    done
  fi
  for c in python3 python python3.13; do
    command -v "$c" >/dev/null 2>&1 && is_312 "$c" && { command -v "$c"; return; }
  done
  echo "no Python >= 3.12 found; set PYTHON=/path/to/python3.12" >&2; exit 1
}

if [ ! -x "$venv/bin/python" ] || ! is_312 "$venv/bin/python"; then
  py="$(find_python)"
  echo "creating $venv with $py" >&2
  rm -rf "$venv"
  "$py" -m venv "$venv"
fi
stamp="$venv/.omninav-installed"
want="$(cat "$root/pyproject.toml" | sha256sum | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "installing omninav-jax and its dependencies into $venv (first time: several minutes)" >&2
  # (this machine's pip config names local indexes that may be absent: drop those warnings)
  "$venv/bin/python" -m pip install --quiet --upgrade pip 2>&1 | grep -v 'is ignored: it is neither' >&2 || true
  "$venv/bin/python" -m pip install --quiet -e "$root[test,bench]" 2>&1 | grep -v 'is ignored: it is neither' >&2 || true
  "$venv/bin/python" -c 'import omninav_jax, jax, mujoco' || { echo "install failed" >&2; exit 1; }
  echo "$want" > "$stamp"
fi
export PATH="$venv/bin:$PATH"
export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1 WANDB_MODE="${WANDB_MODE:-offline}"
