# On the GPU machine: bash scripts/device/sweep.sh CONFIG NAME SECONDS GRID [overrides...] runs (or resumes,
# when .gpu/NAME was carried back in) `omninav sweep CONFIG --grid GRID` (params grids: one store, one
# program) into .gpu/NAME for at most SECONDS, then copies the store to $OUT/NAME.tar, as experiment.sh does.
# Commit .gpu/NAME after unpacking each call's tar (git add -f .gpu/NAME): untracked files do not survive
# the end of a session (a 2,721-row dynamic test store was lost that way on 2026-12-24).
set -o pipefail
source scripts/device/on.sh
cfg=$1; name=$2; secs=$3; grid=$4; shift 4
mkdir -p .gpu/$name
call_limits $secs                  # left, pool_limit (on.sh)
timeout $left python3 -m omninav_jax.cli sweep $cfg --grid "$grid" out=.gpu/$name wandb.mode=disabled progress=false \
  "$@" --time-limit $pool_limit 2>&1 | tee $OUT/$name.log | tail -60
(cd .gpu/$name && tar -cf $OUT/$name.tar $(ls chunk_*.npz manifest.json results.md results.csv curves.png 2>/dev/null))
tar -tvf $OUT/$name.tar
bash scripts/device/cache_size.sh
