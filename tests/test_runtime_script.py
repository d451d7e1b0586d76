"""experiments/runtime.py --quick runs and prints the paper's runtime table with a measured time beside the
paper's number for every online module (an empty or unmeasured table fails)."""
import math
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ONLINE = {"Scene memory update": 0.30, "Frontier selection": 0.52, "Target confirmation": 4.58,
          "Base-pose optimization": 2.85}
OFFLINE = {"Co-occurrence prior construction": 15.71, "Reachability-shell construction": 1125.40}


def table_rows(text: str) -> dict[str, list[str]]:
    """module -> its cells, from the markdown table (header and separator skipped)."""
    rows = {}
    for line in text.splitlines():
        if line.startswith("| ") and not line.startswith("| module"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            rows[cells[0]] = cells
    return rows


def test_quick_prints_every_module_with_a_measured_time():
    out = subprocess.run([sys.executable, str(ROOT / "experiments" / "runtime.py"), "--quick"], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    rows = table_rows(out.stdout)
    for name, paper in ONLINE.items():
        assert name in rows, f"no row for {name!r} in:\n{out.stdout}"
        cells = rows[name]
        ours = float(cells[1])
        assert math.isfinite(ours) and ours > 0, cells
        assert float(cells[2]) == paper, cells
        assert cells[4].endswith("x"), cells                     # speed-up printed
    # Offline rows are present too; the shell build is skipped in --quick and says so.
    for name, paper in OFFLINE.items():
        assert name in rows and float(rows[name][2]) == paper, rows.get(name)
    assert float(rows["Co-occurrence prior construction"][1]) > 0
    assert rows["Reachability-shell construction"][1] == "not run" and "quick" in rows["Reachability-shell construction"][5]
