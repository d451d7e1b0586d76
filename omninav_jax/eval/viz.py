"""Pictures of what the agent did: a top-down video (GIF, or MP4 where imageio-ffmpeg is installed) of one
episode, one frame a step, and a summary PNG, drawn with matplotlib (Agg, no GUI) from the per-step trace
of the rollout (`Rollout(trace=True)`; `rollout._trace_maps` lists what is logged).

    omninav viz CONFIG EPISODE [--method omninav] [--out DIR] [--format gif|mp4] [--png-only] [key=value ...]

Each frame shows the agent's own maps: the progress map (Unknown dark, Observed blue-grey, Explored
light), occupancy (black), cells tinted by their region's posterior P(ξ_r | M_t, Q) (yellow = likely),
frontier cells (cyan) with the TRACE_FRONTIERS best-scored ones ringed, coloured by score (cyan low → magenta
high, Eq. frontier_score), memory instances (circles; opacity = persistence
belief, red ring = the target category), the trajectory so far (pure red), the base, the current goal
(yellow star) and the step's events (relocation, grasp, release, slip, recovery) in the title.
The episode is re-run from its config and index, so the pictures show exactly the run of `omninav run`
(same keys, same params).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

TRAJ_RGB = (1.0, 0.0, 0.0)          # the trajectory's colour (tests look for it)
STATE_RGB = np.array([[0.16, 0.16, 0.18], [0.55, 0.66, 0.78], [0.95, 0.95, 0.93]])   # U / O / E


@dataclasses.dataclass
class Logged:
    """One traced episode, on the host: `trace` arrays have a leading step axis [T]."""

    trace: dict
    record: dict
    origin: np.ndarray               # world xy of grid cell (0, 0)'s corner
    cell_size: float
    target_category: np.ndarray      # per subtask [S]
    title: str
    num_steps: int                   # steps until every subtask ended (+1), at most T
    view: tuple = ()                 # (x0, x1, y0, y1) of every picture

    def __post_init__(self):
        if not self.view:
            self.view = _view(self)


def _host(tree):
    import jax

    return jax.tree.map(np.asarray, tree)


_TRACED: dict = {}      # rollout digest -> the jitted, vmapped traced episode program


def trace_rows(exp, rows):
    """Rows `rows` of an experiment (`eval.run.Experiment`) re-run traced: (record, traces) as host arrays
    with a leading row axis (traces [rows, T, ...]). One compiled program per rollout and row count.
    Refused for a test-split experiment before its table is written (`splits.check_may_look`)."""
    import jax

    from . import splits

    splits.check_may_look(exp.config, "trace_rows")
    ro = dataclasses.replace(exp.rollout, trace=True)
    key = ro.digest()
    if key not in _TRACED:
        _TRACED[key] = jax.jit(jax.vmap(ro.episode))
    ep, pr, keys, _, _ = exp.rows(np.asarray(rows))
    rec, tr, _ = _TRACED[key](ep, pr, keys)
    return _host(rec), _host(tr)


def check_row(config: dict, episode: int, method: str):
    """The row (episode, method) is one of the config's experiment (checked before it is built)."""
    if method not in config["methods"]:
        raise ValueError(f"method {method!r} is not in the config's methods {config['methods']}")
    if not 0 <= episode < config["episodes"]:
        raise ValueError(f"episode {episode} is not in 0..{config['episodes'] - 1}")


def trace_episode(config: dict, episode: int, method: str, captions=None, log=None) -> Logged:
    """Re-run episode `episode` of the config's experiment with `method` (one row), traced; `log` gets a
    line before and after each stage (building, compiling and running). A test-split config's episodes
    are refused until its table is written (`splits.check_may_look`)."""
    import jax

    from . import run as run_mod, splits
    from .startup import stage

    splits.check_may_look(config, "trace_episode")
    check_row(config, episode, method)
    with stage(log, "building the experiment", "houses, world, episodes, caption embeddings"):
        exp = run_mod.build(config, captions=captions)
    with stage(log, f"compiling and running episode {episode} ({method}) traced",
               "traced, then compiled (minutes on a CPU) or loaded from the compile cache"):
        rec, tr = trace_rows(exp, [episode * len(exp.methods) + exp.methods.index(method)])
    tr = jax.tree.map(lambda x: x[0], tr)
    rec = {f.name: np.asarray(getattr(rec, f.name))[0] for f in dataclasses.fields(rec)}
    return logged_from(tr, rec, exp.rollout.config.memory, subtask_targets(exp.episodes.query)[episode],
                       f"{config.get('name', config['task'])} · episode {episode} · {method}")


def subtask_targets(query) -> np.ndarray:
    """The target category of each subtask [..., S] of an episode's (or a batch's) query graphs [..., S, N]:
    `QueryGraph.target` mapped over the leading axes (called on the stacked graphs directly, it would
    index their first axis: subtask 0's node categories, or episode 0's graphs)."""
    import jax

    target = lambda q: q.target
    for _ in range(np.ndim(query.category) - 1):
        target = jax.vmap(target)
    return np.asarray(target(query))


def logged_from(trace: dict, record: dict, memory_config, target_category, title: str) -> Logged:
    """A Logged episode from one row's host trace and record (e.g. a test's own traced rollout)."""
    from ..agent import policy

    mode = np.asarray(trace["mode"])
    done = np.flatnonzero(mode == policy.DONE)
    n = int(done[0]) + 1 if done.size else mode.shape[0]
    return Logged(trace=trace, record=record, origin=np.asarray(memory_config.world_origin[:2], np.float64),
                  cell_size=float(memory_config.cell_size), target_category=np.asarray(target_category),
                  title=title, num_steps=n)


def _view(lg: Logged):
    """A square world window holding everything the agent mapped and its trajectory, with 0.5 m margin."""
    seen = np.argwhere(lg.trace["progress"][lg.num_steps - 1] > 0)
    pts = [np.asarray(lg.trace["base"])[:lg.num_steps, :2]]
    if seen.size:
        pts.append(lg.origin + (seen + 0.5) * lg.cell_size)
    pts = np.concatenate(pts)
    lo, hi = pts.min(0) - 0.5, pts.max(0) + 0.5
    c, half = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo))
    return (c[0] - half, c[0] + half, c[1] - half, c[1] + half)


def world_to_pixel(lg: Logged, xy, shape) -> np.ndarray:
    """Pixel (row, col) of world points in a picture of `shape` (h, w) drawn by `frame`."""
    x0, x1, y0, y1 = lg.view
    xy = np.atleast_2d(np.asarray(xy, np.float64))
    h, w = shape[:2]
    col = (xy[:, 0] - x0) / (x1 - x0) * w
    row = (1.0 - (xy[:, 1] - y0) / (y1 - y0)) * h
    return np.stack([row, col], -1)


def _map_rgb(lg: Logged, t: int) -> np.ndarray:
    """[gy, gx, 3] image of step t: progress states, region posterior tint, occupancy."""
    tr = lg.trace
    state = np.asarray(tr["progress"][t]).astype(int)
    rgb = STATE_RGB[np.clip(state, 0, 2)]
    region = np.asarray(tr["cell_region"][t]).astype(int)
    post = np.asarray(tr["posterior"][t])
    tinted = (region >= 0) & (state > 0)
    p = np.where(tinted, post[np.clip(region, 0, len(post) - 1)], 0.0)
    yellow = np.array([1.0, 0.85, 0.1])
    a = 0.6 * np.clip(p, 0.0, 1.0)[..., None] * tinted[..., None]
    rgb = (1 - a) * rgb + a * yellow
    rgb[np.asarray(tr["occupied"][t])] = 0.0
    return np.transpose(rgb, (1, 0, 2))


def _events(tr: dict, t: int) -> str:
    ev = tr["events"]
    out = []
    if np.any(ev["fired"][t]):
        out.append("relocated")
    for k, name in (("attached", "grasp"), ("released", "release"), ("slipped", "slip"),
                    ("disturbed", "disturbed")):
        if bool(ev[k][t]):
            out.append(name)
    if t > 0 and tr["manip_phase"][t] != tr["manip_phase"][t - 1] and tr["manip_phase"][t] >= 0:
        out.append(f"skill phase {int(tr['manip_phase'][t])}")
    return " · ".join(out)


def draw(ax, lg: Logged, t: int, trail_to: int | None = None, annotate: bool = True):
    """Draw step t onto a matplotlib axes (its limits are `lg.view`)."""
    import matplotlib
    tr = lg.trace
    gx, gy = tr["progress"].shape[1:]
    x0, y0 = lg.origin
    ax.imshow(_map_rgb(lg, t), origin="lower", interpolation="nearest",
              extent=(x0, x0 + gx * lg.cell_size, y0, y0 + gy * lg.cell_size))
    cs = lg.cell_size
    front = np.argwhere(np.asarray(tr["frontier"][t]))
    if front.size:
        f = lg.origin + (front + 0.5) * cs
        ax.scatter(f[:, 0], f[:, 1], s=2, c="c", marker="s", linewidths=0)
    ok = np.isfinite(tr["frontier_scores"][t])
    if np.any(ok):
        best = lg.origin + (np.asarray(tr["frontier_cells"][t])[ok].astype(float) + 0.5) * cs
        sc = np.asarray(tr["frontier_scores"][t])[ok]
        span = max(float(sc.max() - sc.min()), 1e-9)
        ax.scatter(best[:, 0], best[:, 1], s=30, facecolors="none", linewidths=0.9,
                   edgecolors=matplotlib.colormaps["cool"]((sc - sc.min()) / span))
    valid = np.asarray(tr["inst_valid"][t])
    sub = int(np.clip(tr["subtask"][t], 0, len(lg.target_category) - 1))
    for i in np.flatnonzero(valid):
        xy, b = tr["inst_xy"][t][i], float(np.clip(tr["inst_belief"][t][i], 0.0, 1.0))
        is_target = tr["inst_category"][t][i] == lg.target_category[sub]
        ax.add_patch(_circle(xy, 0.12, face=(0.2, 0.45, 0.9, 0.2 + 0.8 * b),
                             edge="m" if is_target else "none"))
    end = t + 1 if trail_to is None else trail_to
    path = np.asarray(tr["base"])[:end, :2]
    ax.plot(path[:, 0], path[:, 1], color=TRAJ_RGB, lw=2.0, solid_capstyle="round", antialiased=False)
    b = np.asarray(tr["base"][min(end, len(tr["base"])) - 1])
    ax.plot([b[0], b[0] + 0.35 * np.cos(b[2])], [b[1], b[1] + 0.35 * np.sin(b[2])], color="w", lw=1.5)
    g = np.asarray(tr["goal"][t])
    if np.all(g >= 0):
        gw = lg.origin + (g + 0.5) * cs
        ax.scatter([gw[0]], [gw[1]], s=90, marker="*", c="gold", edgecolors="k", linewidths=0.5, zorder=5)
    ax.set_xlim(lg.view[0], lg.view[1])
    ax.set_ylim(lg.view[2], lg.view[3])
    ax.set_axis_off()
    if annotate:
        from ..agent.policy import MODE_NAMES

        mode = MODE_NAMES[int(tr["mode"][t])] if 0 <= int(tr["mode"][t]) < len(MODE_NAMES) else "?"
        ev = _events(tr, t)
        ax.text(0.01, 0.99, f"step {t} · subtask {int(tr['subtask'][t]) + 1} · {mode}" + (f" · {ev}" if ev else ""),
                transform=ax.transAxes, va="top", ha="left", fontsize=7, color="w",
                bbox=dict(facecolor="k", alpha=0.55, lw=0, pad=1.5))


def _circle(xy, r, face, edge):
    from matplotlib.patches import Circle

    return Circle((float(xy[0]), float(xy[1])), r, facecolor=face, edgecolor=edge, lw=1.2)


def frame(lg: Logged, t: int, px: int = 320, trail_to: int | None = None, annotate: bool = True) -> np.ndarray:
    """The picture of step t as uint8 [px, px, 3], drawn on a standalone Agg canvas (pyplot and its
    backend, e.g. a notebook's inline one, are left alone)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(px / 100, px / 100), dpi=100)
    canvas = FigureCanvasAgg(fig)
    draw(fig.add_axes((0, 0, 1, 1)), lg, t, trail_to=trail_to, annotate=annotate)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def write_video(lg: Logged, path, px: int = 320, fps: int = 10) -> int:
    """One frame a step (steps 0 .. num_steps - 1) to `path` (.gif with Pillow; .mp4 with imageio-ffmpeg).
    Returns the number of frames."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    frames = [frame(lg, t, px) for t in range(lg.num_steps)]
    if path.suffix == ".mp4":
        import imageio.v3 as iio              # optional: pip install imageio imageio-ffmpeg

        iio.imwrite(path, np.stack(frames), fps=fps)
    else:
        from PIL import Image

        ims = [Image.fromarray(f) for f in frames]
        ims[0].save(path, save_all=True, append_images=ims[1:], duration=int(1000 / fps), loop=0)
    return len(frames)


PANEL = 0.6   # the summary's side panel (title, outcome, legend) as a fraction of the map's side


def outcome_lines(lg: Logged) -> list[str]:
    """One line per subtask of the episode's record (its real subtasks, up to the last one it began): its
    target and how it ended, the task layer's `stop_reason` (metrics.STOP_REASONS) in words."""
    from ..text import vocabulary
    from .metrics import STOP_REASONS, STOP_UNKNOWN

    words = {"success": "success", "wrong_stop": "stopped, not at the goal", "give_up": "gave up",
             "out_of_steps": "out of steps"}
    rec = lg.record if isinstance(lg.record, dict) else {f.name: getattr(lg.record, f.name)
                                                         for f in dataclasses.fields(lg.record)}
    out = []
    for s, k in enumerate(np.asarray(lg.target_category)):
        if s > 0 and not bool(np.asarray(rec["ended"])[s - 1]):
            break
        code = int(np.asarray(rec["stop_reason"])[s])
        if s > 0 and code == STOP_UNKNOWN:       # a padding subtask: the episode has no more
            break
        name = vocabulary.CATEGORIES[int(k)] if 0 <= int(k) < len(vocabulary.CATEGORIES) else "?"
        how = words[STOP_REASONS[code]] if 0 <= code < len(STOP_REASONS) else "unknown"
        out.append(f"subtask {s + 1}: {name.replace('_', ' ')}: {how} ({int(np.asarray(rec['steps'])[s])} steps)")
    return out


def _legend_handles():
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    return [Patch(color=STATE_RGB[0], label="unknown"), Patch(color=STATE_RGB[1], label="observed"),
            Patch(color=STATE_RGB[2], label="explored"), Patch(color="k", label="occupied"),
            Patch(color=(1.0, 0.85, 0.1), alpha=0.6, label="region posterior (tint)"),
            Line2D([], [], ls="", marker="s", ms=4, color="c", label="frontier cells"),
            Line2D([], [], ls="", marker="o", ms=7, mfc="none", mec="m", label="scored frontier (colour: score)"),
            Line2D([], [], ls="", marker="o", ms=7, color=(0.2, 0.45, 0.9), label="instance (opacity: belief)"),
            Line2D([], [], ls="", marker="o", ms=7, mfc=(0.2, 0.45, 0.9), mec="m", label="instance of the target"),
            Line2D([], [], color=TRAJ_RGB, lw=2, label="trajectory"),
            Line2D([], [], ls="", marker="*", ms=10, color="gold", mec="k", label="current goal")]


def summary_png(lg: Logged, path, px: int = 640) -> np.ndarray:
    """The last step's maps with the whole trajectory in the left px x px square, and a side panel with
    the title (config, episode, method, targets), each subtask's outcome (`outcome_lines`) and the legend;
    as a PNG; returns the picture [px, px + PANEL px, 3] (`world_to_pixel` holds for its left square)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from PIL import Image

    t = lg.num_steps - 1
    w = px + int(round(PANEL * px))
    fig = Figure(figsize=(w / 100, px / 100), dpi=100)
    canvas = FigureCanvasAgg(fig)
    draw(fig.add_axes((0, 0, px / w, 1)), lg, t, trail_to=lg.num_steps, annotate=False)
    side = fig.add_axes((px / w, 0, 1 - px / w, 1))
    side.set_axis_off()
    size = max(5.0, px / 80)
    side.text(0.04, 0.98, "\n".join(lg.title.split(" · ")), va="top", ha="left", fontsize=size * 1.2,
              weight="bold", transform=side.transAxes, wrap=True)
    side.text(0.04, 0.80, "\n".join(outcome_lines(lg)) or "no subtask", va="top", ha="left", fontsize=size,
              transform=side.transAxes)
    side.legend(handles=_legend_handles(), loc="lower left", bbox_to_anchor=(0.02, 0.01), fontsize=size * 0.9,
                frameon=False)
    canvas.draw()
    img = np.asarray(canvas.buffer_rgba())[..., :3].copy()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img).save(path)
    return img
