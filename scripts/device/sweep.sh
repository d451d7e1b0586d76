# On the GPU machine: bash scripts/device/sweep.sh CONFIG NAME SECONDS GRID [overrides...] runs (or resumes,
# when .gpu/NAME was carried back in) `omninav sweep CONFIG --grid GRID` (params grids: one store, one
# program) into .gpu/NAME for at most SECONDS, then copies the store to $OUT/NAME.tar, as experiment.sh does.
# Commit .gpu/NAME after unpacking each call's tar (git add -f .gpu/NAME): untracked files do not survive
# the end of a session (a 2,721-row dynamic test store was lost that way on 2026-12-24).
# The pool stops at --time-limit between its calls (a few seconds each); the 40 s after it are for the
# tables (~25 s at 3,000 rows): a kill while they are written loses no row (chunks are written whole)
# and `omninav run` writes them again from the store here. (75 s left ~100 s of a 600 s call unused.)
set -o pipefail
source scripts/device/on.sh
cfg=$1; name=$2; secs=$3; grid=$4; shift 4
mkdir -p .gpu/$name
left=$((secs - SECONDS - 20))      # the wheels' install and the imports came first; 20 s for the tar
timeout $left python3 -m omninav_jax.cli sweep $cfg --grid "$grid" out=.gpu/$name wandb.mode=disabled progress=false \
  "$@" --time-limit $((left - 40)) 2>&1 | tee $OUT/$name.log | tail -60
(cd .gpu/$name && tar -cf $OUT/$name.tar $(ls chunk_*.npz manifest.json results.md results.csv curves.png 2>/dev/null))
tar -tvf $OUT/$name.tar
bash scripts/device/cache_size.sh
