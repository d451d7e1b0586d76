# Sourced by scripts/env.sh and scripts/lock.sh: is_312 CMD... and find_python (prints a Python >= 3.12).
# Override the interpreter with PYTHON=/path/to/python3.12.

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
