"""Write omninav_jax/text/delta_e_tables.npz: the ΔE00 tables of the lexicon's colour words and of the world's
rendered swatches as `text.colour.delta_e_eager` computes them on this CPU, once per XLA_FLAGS setting of
`colour.SHIPPED_FLAGS` (each in its own process: XLA reads the flags at start-up). Run after changing either
palette; tests/search/test_confirm.py checks that the shipped file holds the tables of its own setting."""
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
ONE = """
import json, sys
from omninav_jax.sim import perception
from omninav_jax.text import colour
out = {colour.table_key(rgb): colour.delta_e_eager(rgb).tolist() for rgb in (colour.palette_rgb(), perception.swatch_rgb())}
print(json.dumps(out))
"""

if __name__ == "__main__":
    import numpy as np

    from omninav_jax.text import colour

    tables = {}
    for flags in colour.SHIPPED_FLAGS:
        env = dict(os.environ, XLA_FLAGS=flags, JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT))
        r = subprocess.run([sys.executable, "-c", ONE], env=env, capture_output=True, text=True, check=True)
        got = json.loads(r.stdout.strip().splitlines()[-1])
        tables.update({k: np.asarray(v, np.float32) for k, v in got.items()})
        print(repr(flags), *got)
    colour.write_tables(tables)
