# On the GPU machine: bash scripts/device/experiment.sh CONFIG NAME SECONDS [overrides...] runs (or resumes,
# when .gpu/NAME was carried back in) `omninav run CONFIG` into .gpu/NAME for at most SECONDS, then copies the
# store (chunks, manifest, tables) to $OUT/NAME. Copy them into .gpu/NAME here to resume in the next call.
set -o pipefail
source scripts/device/on.sh
cfg=$1; name=$2; secs=$3; shift 3
mkdir -p .gpu/$name
timeout $secs python3 -m omninav_jax.cli run $cfg out=.gpu/$name wandb.mode=disabled progress=false "$@" 2>&1 | tail -40
mkdir -p $OUT/$name
cp .gpu/$name/chunk_*.npz .gpu/$name/manifest.json .gpu/$name/results.md $OUT/$name/ 2>/dev/null
ls -la $OUT/$name
