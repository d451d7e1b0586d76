# On the GPU machine: bash scripts/device/paper.sh SECONDS [--only NAME,...] [overrides...] runs (or resumes,
# from the stores carried in under .gpu/paper) `omninav paper --out .gpu/paper` (eval/paper.py: every study
# behind the paper's tables) for at most SECONDS, then copies every study's store and paper.md to
# $OUT/paper.tar (one file: a call brings back at most 8). Unpack it here (tar -xf paper.tar -C .gpu/paper)
# and commit (git add -f .gpu/paper) before the next call, also on a warm machine (each call sends this tree
# again: a store left there is not kept; a call on 2026-12-25 restarted the lambda study from empty).
# Untracked files do not survive a session's end.
# SECONDS counts from the script's start (the wheels' install included): give the call's limit minus ~10 s.
set -o pipefail
source scripts/device/on.sh
secs=$1; shift
mkdir -p .gpu/paper
call_limits $secs                  # left, pool_limit (on.sh)
timeout $left python3 -m omninav_jax.cli paper --out .gpu/paper wandb.mode=disabled progress=false "$@" \
  --time-limit $pool_limit 2>&1 | tee $OUT/paper.log | tail -60
(cd .gpu/paper && tar -cf $OUT/paper.tar $(ls paper.md */chunk_*.npz */manifest.json */results.md */results.csv \
  */curves.png 2>/dev/null))
tar -tvf $OUT/paper.tar | tail -5
bash scripts/device/cache_size.sh
