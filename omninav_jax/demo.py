"""The scene-memory demo on the analytic scene: beliefs frame by frame, and a plot of them.

A robot's head camera looks at a table with a mug and a book on it, in front of a wall. At frame 6 the
mug is moved to the other end of the table, and from frame 6 to 11 a box stands between the camera and
the book. The persistence filter removes the mug's old instance (its surface now reads as free space),
the mug at its new place becomes a new instance, and the occluded book keeps its belief.
"""
from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from . import analytic, geometry, memory
from .text import embedding, lexicon, vocabulary
from .types import Camera, DepthFrame

# name, category, caption, box lo, box hi
OBJECTS = [
    ("mug", "mug", "a small white ceramic mug", (1.50, -0.30, 0.60), (1.66, -0.14, 0.78)),
    ("mug", "mug", "a small white ceramic mug", (1.45, -0.55, 0.60), (1.61, -0.39, 0.78)),
    ("book", "book", "a brown paper book", (1.50, 0.15, 0.60), (1.72, 0.35, 0.68)),
    ("table", "table", "a large brown wooden table", (1.20, -0.60, 0.00), (2.00, 0.60, 0.60)),
    ("wall", "door", "a white wall", (3.00, -3.00, 0.00), (3.10, 3.00, 2.50)),
    ("box", "box", "a cardboard box", (0.90, 0.10, 0.00), (1.00, 0.45, 1.20)),
]
DETECTED = 4          # the mug (two places), book, table; the wall and the occluder are geometry only
TRACKS = ("mug", "mug (moved)", "book", "table")


def schedule(frames: int) -> np.ndarray:
    present = np.ones((frames, len(OBJECTS)), bool)
    present[6:, 0] = False                       # the mug leaves its first place ...
    present[:6, 1] = False                       # ... and appears at its second
    present[:, 5] = False
    present[6:12, 5] = True                      # occluder in front of the book
    return present


def run(out_dir: str | Path = "outputs/memory_demo", frames: int = 16, verbose: bool = True) -> dict:
    cfg = memory.MemoryConfig(max_instances=16, max_points=256, max_voxels=8192, max_regions=8,
                              world_origin=(-1.0, -3.0, -0.2), world_extent=(5.0, 6.0, 3.0),
                              voxel_size=0.05)    # a table-top scene 1-3 m away, built with 5 cm voxels
    params = memory.MemoryParams()
    cam = Camera.from_fov(64, 48)
    pose = geometry.camera_pose_from_base(0.0, 0.0, 0.0, 1.0, 0.3)
    lo = jnp.asarray([o[3] for o in OBJECTS], jnp.float32)
    hi = jnp.asarray([o[4] for o in OBJECTS], jnp.float32)
    cats = jnp.asarray([vocabulary.category_id(o[1]) for o in OBJECTS[:DETECTED]])
    emb = jnp.asarray(embedding.encode([o[2] for o in OBJECTS[:DETECTED]]))
    attrs = jnp.asarray(np.stack([lexicon.caption_attributes(o[2]) for o in OBJECTS[:DETECTED]]))

    @jax.jit
    def step(state, present, key):
        depth, ids = analytic.render(cam, pose, lo, hi, present)
        frame = DepthFrame.create(depth, pose, cam)
        dets = analytic.detections_from_ids(ids, cats, emb, attrs, DETECTED, 8)
        return memory.update(state, frame, dets, key, params, cfg)

    state = memory.init(cfg)
    key = jax.random.PRNGKey(0)
    plan = schedule(frames)
    history = {name: [] for name in TRACKS}           # belief per frame, NaN while not in memory
    counts = {name: [] for name in TRACKS}            # (n_s, n_e, n_o) per frame
    uid_of = {}
    if verbose:
        print("persistence belief b_t per object ('-': not in memory)")
        print("frame  " + "  ".join(f"{n:>11}" for n in history) + "   events")
    for t in range(frames):
        key, k = jax.random.split(key)
        prev_uid = np.asarray(state.objects.instances.uid)
        prev_valid = np.asarray(state.objects.instances.valid)
        state, info = step(state, jnp.asarray(plan[t]), k)
        inst = state.objects.instances
        assigned = np.asarray(info["assigned"])
        for d, name in enumerate(history):
            if assigned[d] >= 0 and name not in uid_of:
                uid_of[name] = int(inst.uid[assigned[d]])
        uids, valid, belief = np.asarray(inst.uid), np.asarray(inst.valid), np.asarray(inst.belief)
        events = []
        for name in history:
            u = uid_of.get(name, -2)
            was = prev_valid & (prev_uid == u)
            now = valid & (uids == u)
            if was.any():                               # filtered this frame (maybe died)
                slot = int(np.argmax(was))
                history[name].append(float(np.asarray(info["belief"])[slot]))
                counts[name].append(np.asarray(info["counts"])[slot].tolist())
                if bool(np.asarray(info["died"])[slot]):
                    events.append(f"{name} removed from memory (b < tau_death)")
            elif now.any():
                history[name].append(float(belief[now][0]))
                counts[name].append([0.0, 0.0, 0.0])
                events.append(f"{name}: new instance")
            else:
                history[name].append(float("nan"))
                counts[name].append([0.0, 0.0, 0.0])
        if t == 6:
            events.insert(0, "mug moved, box placed in front of the book")
        if t == 12:
            events.insert(0, "box removed")
        if verbose:
            cells = "  ".join(f"{'-':>11}" if np.isnan(history[n][-1]) else f"{history[n][-1]:11.3g}"
                              for n in history)
            print(f"{t:5d}  {cells}   {'; '.join(events)}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "beliefs.png"
    _plot(history, counts, float(params.tau_death), path)
    if verbose:
        print(f"instances: {int(state.objects.instances.valid.sum())}, overflow: {bool(state.overflow)}")
        print(f"plot: {path}")
    return dict(history=history, plot=str(path), state=state)


def _plot(history, counts, tau_death, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(2, 1, figsize=(6.4, 5.0), dpi=120, sharex=True)
    for name, b in history.items():
        b = np.asarray(b)
        ax.semilogy(np.arange(len(b)), np.clip(b, 1e-12, 1), marker="o", ms=3, label=name)
    ax.axhline(tau_death, color="k", ls="--", lw=0.8, label=r"$\tau_{death}$")
    for a_ in (ax, bx):
        a_.axvspan(5.5, 11.5, color="grey", alpha=0.15)
    ax.set_ylabel(r"belief $b_t$ (log)")
    ax.set_ylim(1e-12, 2)
    ax.legend(loc="lower left", fontsize=7, ncol=3)
    ax.set_title("Persistence filter, analytic scene: mug moved at frame 6, book occluded 6-11", fontsize=9)
    x = np.arange(len(counts["mug"]))
    for i, (name, shift) in enumerate((("mug", -0.2), ("book", 0.2))):
        c = np.asarray(counts[name])
        bottom = np.zeros(len(c))
        for j, (lab, col) in enumerate((("support", "tab:green"), ("empty", "tab:red"), ("occluded", "tab:grey"))):
            bx.bar(x + shift, c[:, j], 0.38, bottom=bottom, color=col, label=lab if i == 0 else None,
                   edgecolor="k" if name == "book" else None, lw=0.4)
            bottom += c[:, j]
    bx.set_ylabel("points (left: mug, right: book)")
    bx.set_xlabel("frame")
    bx.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
