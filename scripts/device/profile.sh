# On the GPU machine (device call with carry [".whl", ".gpu"]): the closed loop's stage profile at 1024
# rows, once per variant named in the arguments (default: `auto span`), each under its own timeout;
# results and the updated BENCHMARKS.md (the first variant is recorded) come back in $OUT.
#   auto     the code's defaults on this backend (on a GPU the geodesic's sweeps as one Pallas kernel per grid)
#   scan     the geodesic's row loop as a static-length scan (the accelerators' default before 2026-12-20)
#   span     the geodesic's row loop as the CPU's fori_loop over the traversable span (traced trip count)
#   attr     defaults with XLA's command buffers off, so every kernel is attributed to its stage
#   attrlate attr, mid-episode (as late)
#   cmdbuflate cmdbuf, mid-episode (as late)
#   cmdbuf   defaults with while loops and conditionals as CUDA-graph nodes (no host round trip per loop
#            iteration: XLA command buffers +WHILE,+CONDITIONAL)
#   late     defaults, mid-episode: the episode pool advanced 6 calls of 25 steps, then one call profiled
#   late2k   late at 2,048 rows (the pool's throughput at twice the batch)
#   late4k   late at 4,096 rows
#   kernel   the geodesic's sweeps as one Pallas-Triton kernel per grid (agent.search.sweep_loop=kernel; = auto)
#   geo      the geodesic's forms alone at 1024 grids (benchmarks/geodesic_forms.py, bit-equality checked)
#   sort     the voxel merge by sort (memory.voxel_merge=sort) instead of the accelerator's scatter
#   interact the interaction benchmarks (PSO, IK incl. PseudoInverseIK on CPU and CUDA, shell build)
set -o pipefail
source scripts/device/on.sh
rec=--record
prof() { # name, timeout, then profile_loop arguments
  local name=$1 t=$2; shift 2
  timeout $t python3 benchmarks/profile_loop.py --rows 1024 --steps 20 --top 25 $rec "$@" 2>&1 | tee $OUT/profile_$name.txt
  rec=
}
for v in "${@:-auto span}"; do
  for w in $v; do
    case $w in
      auto) prof auto 200 ;;
      span) prof span 200 agent.search.sweep_loop=span ;;
      scan) prof scan 200 agent.search.sweep_loop=scan ;;
      attr) XLA_FLAGS="--xla_gpu_enable_command_buffer=" prof attr 200 ;;
      attrlate) XLA_FLAGS="--xla_gpu_enable_command_buffer=" prof attrlate 260 --steps 25 --after 6 ;;
      cmdbuf) XLA_FLAGS="--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL" prof cmdbuf 200 ;;
      cmdbuflate) XLA_FLAGS="--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL" prof cmdbuflate 260 --steps 25 --after 6 ;;
      late) prof late 260 --steps 25 --after 6 ;;      # the later --steps wins (argparse)
      late2k) prof late2k 320 --steps 25 --after 6 --rows 2048 ;;   # the later --rows wins
      late4k) prof late4k 420 --steps 25 --after 6 --rows 4096 ;;
      kernel) prof kernel 200 agent.search.sweep_loop=kernel ;;
      geo) timeout 150 python3 benchmarks/geodesic_forms.py --rows 1024 --record 2>&1 | tee $OUT/geodesic_forms.txt ;;
      sort) prof sort 200 memory.voxel_merge=sort ;;
      interact) timeout 170 python3 benchmarks/interact.py --torch-devices cpu,cuda --record 2>&1 | tee $OUT/interact.txt ;;
      *) echo "unknown variant $w"; exit 2 ;;
    esac
    cp BENCHMARKS.md $OUT/BENCHMARKS_gpu.md
  done
done
