#!/usr/bin/env bash
# Upgrades constraints.txt, the lock file scripts/env.sh installs with (README, "Pinned versions"):
#   bash scripts/lock.sh              # fresh venv in a temporary folder, `pip install .[test,bench]` with no
#                                     # constraints (today's newest releases), its freeze -> constraints.txt
#   bash scripts/lock.sh --from VENV  # no install: write VENV's freeze (e.g. a venv you upgraded by hand)
# Then review `git diff constraints.txt`, run the suite (bash scripts/test.sh reinstalls .venv from the new
# lock, since its stamp hashes constraints.txt) and commit the lock with the code it passed with.
# "Without constraints" means without this file: pip's own config still applies (PIP_CONSTRAINT, a pip.conf
# `constraint`; `pip config list` shows them), and its caps end up in the lock.
# Needs Python >= 3.12 (PYTHON=/path/to/python3.12 picks one); the fresh install downloads about 7 GB.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$root/scripts/find_python.sh"
out="$root/constraints.txt"

if [ "${1:-}" = "--from" ]; then
  [ -n "${2:-}" ] && [ -x "$2/bin/python" ] || { echo "usage: $0 [--from VENV]  (VENV/bin/python must exist)" >&2; exit 2; }
  vpy="$2/bin/python"
elif [ -n "${1:-}" ]; then
  echo "usage: $0 [--from VENV]" >&2; exit 2
else
  py="$(find_python)"
  tmp="$(mktemp -d "${TMPDIR:-/tmp}/omninav-lock.XXXXXX")"
  trap 'rm -rf "$tmp"' EXIT
  echo "creating a fresh venv in $tmp with $py; installing .[test,bench] without constraints (several minutes)" >&2
  "$py" -m venv "$tmp/venv"
  vpy="$tmp/venv/bin/python"
  # (this machine's pip config names local indexes that may be absent: drop those warnings)
  "$vpy" -m pip install --quiet --upgrade pip 2>&1 | grep -v 'is ignored: it is neither' >&2 || true
  "$vpy" -m pip install --quiet -e "$root[test,bench]" 2>&1 | grep -v 'is ignored: it is neither' >&2 || true
  "$vpy" -c 'import omninav_jax, jax, mujoco' || { echo "install failed; constraints.txt left as it was" >&2; exit 1; }
fi

freeze="$(mktemp "${TMPDIR:-/tmp}/omninav-freeze.XXXXXX")"
"$vpy" -m pip freeze --exclude-editable 2>/dev/null > "$freeze" || { rm -f "$freeze"; echo "pip freeze failed" >&2; exit 1; }
"$vpy" - "$freeze" "$out" <<'PY' || { rm -f "$freeze"; exit 1; }
import datetime, platform, re, sys
lines, dropped = [], []
for line in open(sys.argv[1]):
    line = line.strip()
    if not line or line.startswith("#"):
        continue
    if re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*==[^\s;@]+", line):
        lines.append(line)
    else:  # `name @ file://...`, VCS or local installs: not reproducible from an index
        dropped.append(line)
if not any(l.lower().startswith(("jax==", "mujoco==")) for l in lines):
    sys.exit("the freeze has no jax / mujoco pin: not writing constraints.txt")
lines.sort(key=lambda l: re.sub(r"[-_.]+", "-", l.split("==")[0]).lower())
v = sys.version_info
header = f"""\
# constraints.txt: the exact versions of every package the suite passes with (pip constraints, a lock file).
# scripts/env.sh installs with `pip install -c constraints.txt -e .[test,bench]`; its stamp hashes this file,
# so a changed lock reinstalls .venv. Constraints only pin versions: a package listed here that a platform
# does not need (the nvidia-* CUDA wheels off Linux) is not installed.
# Made {datetime.date.today().isoformat()} with Python {v.major}.{v.minor}.{v.micro} on {sys.platform} {platform.machine()} (`pip freeze --exclude-editable`).
# Upgrade: `bash scripts/lock.sh` (a fresh venv in a temporary folder, no constraints, today's releases;
# writes its freeze here), then run the suite (`bash scripts/test.sh`) and commit this file with the code.
"""
open(sys.argv[2], "w").write(header + "\n".join(lines) + "\n")
for d in dropped:
    print(f"lock.sh: dropped non-index line: {d}", file=sys.stderr)
print(f"wrote {sys.argv[2]}: {len(lines)} pins", file=sys.stderr)
PY
rm -f "$freeze"
echo "next: git diff constraints.txt; bash scripts/test.sh; commit constraints.txt" >&2
