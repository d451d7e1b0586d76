# On the GPU machine (device call with carry [".whl", ".gpu"]): the interaction benchmarks with
# PseudoInverseIK on CPU and CUDA, then the closed loop's stage profile at 1024 rows with the accelerator's
# default voxel merge; then, by the first argument, `sort`: again with the sort merge, or `cmdbuf`: again
# with while loops and conditionals as CUDA-graph nodes (XLA command buffers: no host round trip per loop
# iteration). Results and the updated BENCHMARKS.md come back in $OUT.
set -o pipefail
source scripts/device/on.sh
timeout 170 python3 benchmarks/interact.py --torch-devices cpu,cuda --record 2>&1 | tee $OUT/interact.txt
cp BENCHMARKS.md $OUT/BENCHMARKS_gpu.md
timeout 280 python3 benchmarks/profile_loop.py --rows 1024 --steps 20 --record 2>&1 | tee $OUT/profile_auto.txt
cp BENCHMARKS.md $OUT/BENCHMARKS_gpu.md
if [ "${1:-}" = sort ]; then
  timeout 120 python3 benchmarks/profile_loop.py --rows 1024 --steps 20 memory.voxel_merge=sort 2>&1 | tee $OUT/profile_sort.txt
elif [ "${1:-}" = cmdbuf ]; then
  XLA_FLAGS="--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL" \
    timeout 110 python3 benchmarks/profile_loop.py --rows 1024 --steps 20 2>&1 | tee $OUT/profile_cmdbuf.txt
fi
