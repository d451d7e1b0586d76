"""`python experiments/sweep.py CONFIG --grid KEY=V1,V2,... [...]`: the same as `omninav sweep` (the sweep
lives in omninav_jax/eval/sweep.py; `omninav sweep --help` gives its arguments and grid grammar)."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from omninav_jax import cli  # noqa: E402

if __name__ == "__main__":
    sys.exit(cli.main(["sweep", *sys.argv[1:]]))
