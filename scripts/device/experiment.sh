# On the GPU machine: bash scripts/device/experiment.sh CONFIG NAME SECONDS [overrides...] runs (or resumes,
# when .gpu/NAME was carried back in) `omninav run CONFIG` into .gpu/NAME for at most SECONDS, then copies the
# store (chunks, manifest, tables) to $OUT/NAME.tar (one file: a call brings back at most 8). Unpack it
# into .gpu/NAME here (tar -xf NAME.tar -C .gpu/NAME) to resume in the next call. SECONDS counts from the
# script's start (the wheels' install included): give the call's limit minus ~10 s; the log streams to $OUT/NAME.log.
# Commit .gpu/NAME after unpacking each call's tar (git add -f .gpu/NAME): untracked files do not survive
# the end of a session (a 2,721-row dynamic test store was lost that way on 2026-12-24).
set -o pipefail
source scripts/device/on.sh
cfg=$1; name=$2; secs=$3; shift 3
mkdir -p .gpu/$name
call_limits $secs                  # left, pool_limit (on.sh); `timeout` stays as the backstop
timeout $left python3 -m omninav_jax.cli run $cfg out=.gpu/$name wandb.mode=disabled progress=false "$@" \
  --time-limit $pool_limit 2>&1 | tee $OUT/$name.log | tail -40
(cd .gpu/$name && tar -cf $OUT/$name.tar $(ls chunk_*.npz manifest.json results.md 2>/dev/null))
tar -tvf $OUT/$name.tar
