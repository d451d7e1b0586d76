"""docs/kernels.md runs as written, and its results are what its text says.

Every ```python block of the guide is extracted in order. Blocks are grouped by their `## ` section and
each section runs in one fresh namespace, its blocks in order (the guide states that its sections are
independent and that a section's blocks build on each other). A block that raises fails its section's
test; after the run, the test checks the claims of that section's prose on the namespace it left.
"""
import re
from pathlib import Path

import numpy as np
import pytest

GUIDE = Path(__file__).resolve().parents[1] / "docs" / "kernels.md"


def sections() -> dict[str, list[str]]:
    """{section title: [python block source, ...]} in document order."""
    out, title = {}, None
    fence = re.compile(r"^```python\n(.*?)^```", re.S | re.M)
    for part in re.split(r"^## ", GUIDE.read_text(), flags=re.M)[1:]:
        title = part.splitlines()[0].strip()
        out[title] = fence.findall(part)
    return out


SECTIONS = sections()


def run(prefix: str) -> dict:
    (title,) = [t for t in SECTIONS if t.startswith(prefix)]
    blocks = SECTIONS[title]
    assert blocks, f"section {title!r} has no python block"
    ns = {"__name__": f"kernels_guide_{prefix[0]}"}
    for i, src in enumerate(blocks):
        exec(compile(src, f"{GUIDE.name}[{title}, block {i + 1}]", "exec"), ns)
    return ns


def test_guide_has_the_four_kernels():
    assert [t.split(".")[0] for t in SECTIONS] == ["1", "2", "3", "4"]
    text = GUIDE.read_text()
    for name in ("persistence.filter_update", "persistence.update", "region_belief.region_posterior",
                 "frontier.decide", "base_pose.optimize", "jax.vmap", "jax.grad"):
        assert name in text, name


def test_persistence_section():
    ns = run("1.")
    b = ns["b_filter"]
    assert b[0] > 0.9 > b[1]                                # support raises, empty lowers
    assert b[2] == pytest.approx(0.9 * (1 - 0.01), rel=1e-6)  # occlusion: prediction only
    out = ns["out"]
    np.testing.assert_array_equal(np.asarray(out["counts"]), [[24, 0, 0], [0, 24, 0], [0, 0, 24]])
    np.testing.assert_array_equal(np.asarray(out["checked"]), [True, True, False])
    np.testing.assert_array_equal(np.asarray(out["died"]), [False, True, False])
    nb = np.asarray(out["belief"])
    assert nb[0] > 0.99 and nb[1] < 0.1 and nb[2] == pytest.approx(0.9)
    np.testing.assert_allclose(ns["batched"], ns["looped"], atol=1e-6)
    assert ns["batched"].shape == (ns["B"], 3)
    g = np.asarray(ns["db_dphi"])
    assert np.all(np.isfinite(g)) and g[0] > 0 > g[1]
    # the gradient is the real derivative: a central finite difference agrees
    h = 1e-3
    fd = (np.asarray(ns["b_new"](ns["params"].phi_s_pos + h, ns["few"][0]))
          - np.asarray(ns["b_new"](ns["params"].phi_s_pos - h, ns["few"][0]))) / (2 * h)
    assert g[0] == pytest.approx(float(fd), rel=1e-2, abs=1e-6)


def test_region_posterior_section():
    ns = run("2.")
    out = {k: np.asarray(v) for k, v in ns["out"].items()}
    for k in ("prior", "eta", "posterior"):
        assert out[k].shape == (ns["R"],)
        assert np.all(np.isfinite(out[k])) and np.all((out[k] >= 0) & (out[k] <= 1))
    # invalid regions and a region with no member: 0; the posterior never exceeds the prior (η >= 0)
    assert out["posterior"][3] == 0 and out["prior"][2] == 0
    assert np.all(out["posterior"] <= out["prior"] + 1e-7)
    assert out["prior"][0] > 0                               # kitchen furniture is evidence for a mug
    np.testing.assert_allclose(out["eta"][:2], [50 / 200, 200 / 210], rtol=1e-6)
    posts = np.asarray(ns["posts"])
    assert posts.shape == (len(ns["targets"]), ns["R"])
    d_prior = np.asarray(ns["dpost_dprior"])
    eta, prior = out["eta"], out["prior"]
    inside = (prior > 0) & (prior < 1)                       # at 0 / 1 the clip halves it (guide's text)
    assert inside[:2].all()
    np.testing.assert_allclose(d_prior[inside], ((1 - eta) / ((1 - eta) * prior + 1 - prior) ** 2)[inside],
                               rtol=1e-5)
    assert np.all(d_prior >= 0)
    d_eta = np.asarray(ns["dpost_deta"])
    assert np.all(np.isfinite(d_eta)) and np.all(d_eta <= 0) and d_eta[:2].min() < 0


def test_frontier_section():
    ns = run("3.")
    d, near = ns["d"], ns["near"]
    np.testing.assert_array_equal(np.asarray(d.cell), [35, 5])
    np.testing.assert_array_equal(np.asarray(near.cell), [5, 5])
    assert not bool(d.exhausted) and bool(d.converged)
    assert float(d.distance) > 2.7                           # around the wall, not through it (2.7 m)
    cells = np.asarray(ns["cells"])
    assert cells.shape == (4, 2)
    np.testing.assert_array_equal(np.asarray(ns["per_method"]), [[35, 5], [5, 5]])
    np.testing.assert_allclose(np.asarray(ns["dscore_dpost"]), [0.0, 0.5], atol=1e-7)


def test_base_pose_section():
    ns = run("4.")
    res = ns["res"]
    pose = np.asarray(res.pose)
    assert pose.shape == (3,) and np.all(np.isfinite(pose)) and -np.pi <= pose[2] <= np.pi
    assert bool(res.valid_input) and bool(res.has_obstacles)
    assert bool(res.reachable)                                # the mug ends up inside the shell
    # the pose is better than simply standing 1.2 m short of the target
    assert float(res.energy) < float(ns["J"](ns["x0"]))
    many = ns["many"]
    assert np.asarray(many.pose).shape == (3, 3) and np.all(np.isfinite(np.asarray(many.energy)))
    g = np.asarray(ns["dJ_dx"])
    assert g.shape == (3,) and np.all(np.isfinite(g)) and np.linalg.norm(g) > 0
    assert float(ns["J"](ns["x0"] - 0.05 * ns["dJ_dx"])) < float(ns["J"](ns["x0"]))


def test_import_stays_light_and_lazy_names_resolve():
    import subprocess
    import sys

    code = ("import sys, omninav_jax; light = [m for m in ('jax', 'mujoco') if m in sys.modules]; "
            "from omninav_jax.search import region_posterior, frontier; "
            "from omninav_jax.interact import Shell, optimize; "
            "print(light, 'mujoco' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[] False"   # base_pose needs no MuJoCo
