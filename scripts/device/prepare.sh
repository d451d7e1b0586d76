#!/usr/bin/env bash
# Run here (not on the GPU machine), from the repository root, after scripts/env.sh made .venv:
# downloads the wheels the device tool's GPU image lacks, at the versions installed in .venv, into the
# git-ignored .whl/, and writes the caption embeddings (MiniLM, on this CPU) into the ignored .gpu/cache/
# (the experiments' caption table and benchmarks/map_fps.py's room captions).
# Then a device call carries [".whl", ".gpu"] and runs scripts/device/profile.sh or experiment.sh.
set -euo pipefail
py=.venv/bin/python
grep -qx '/.whl/' .git/info/exclude 2>/dev/null || printf '/.whl/\n/.gpu/\n' >> .git/info/exclude
pkgs="mujoco mujoco-core mujoco-studio mujoco-mjx glfw pyopengl trimesh brax jaxopt pyswarms pytorch_kinematics
      arm_pytorch_utilities pytorch-seed future"
pins=$($py - $pkgs <<'PY'
import sys
from importlib.metadata import version, PackageNotFoundError
out = []
for p in sys.argv[1:]:
    try:
        out.append(f"{p}=={version(p)}")
    except PackageNotFoundError:
        out.append(p)
print(" ".join(out))
PY
)
mkdir -p .whl .gpu/cache
$py -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
  --platform manylinux2014_x86_64 -d .whl $pins
HF_HUB_OFFLINE=1 $py -c "from pathlib import Path; from omninav_jax.eval import run; run.caption_table(Path('.gpu/cache'))"
# benchmarks/map_fps.py's caption embeddings (the image has no MiniLM): there, --embeddings reads them
HF_HUB_OFFLINE=1 $py benchmarks/map_fps.py --write-embeddings .gpu/cache/map_fps_embeddings.npz
du -sh .whl .gpu
