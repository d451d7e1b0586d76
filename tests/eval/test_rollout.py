"""End to end in the MJX world: the whole OmniNav loop (render → perceive → memory → search → move) as one
compiled, vmapped rollout, on constructed episodes with real outcomes:

- ObjectNav with the target in view from the start succeeds (stops within 1 m of it);
- the relocated-target episode (a target seen in subtask 1 is moved before subtask 2 asks for it) is
  passed by OmniNav, whose persistence filter removes the stale instance, and failed by OmniNav*, which
  trusts its memory and stops at the old place;
- every row's stop reasons, stop categories and distances agree with its success / stopped / ended /
  steps, and OmniNav*'s stale stop is a wrong stop at something else than the moved target;
- a method's row gives the same record whether the batch holds other methods or only that one (that
  the same rows give the same records on a re-run is tests/test_golden_episodes.py's, across processes);
- pictures (eval.viz) of the traced relocation episode: one video frame a step, the trajectory drawn where
  the base went, the relocation event shown.

One compiled program (2 rows, 32 x 24 head depth, small memory) serves every test (~2-3 min to compile on
2 CPU cores)."""
import functools

import jax
import jax.numpy as jnp
import numpy as np

from omninav_jax.agent import methods, policy
from omninav_jax.agent.params import AgentConfig
from omninav_jax.eval import scenarios, tasks, viz
from omninav_jax.eval.rollout import Rollout
from omninav_jax.memory.params import MemoryConfig
from omninav_jax.search import cooccurrence
from omninav_jax.sim import env as wenv
from omninav_jax.sim import houses, perception as per, world
from record_checks import assert_stop_reasons_agree
from stand_ins import fake_encode

HC = houses.HouseConfig(min_rooms=2, max_rooms=2)
SEEDS = (5, 6, 7, 8)
BANK, _ = houses.generate_batch(SEEDS, HC)
ENV = wenv.WorldEnv(BANK, wenv.EnvConfig(world=world.WorldConfig(house=HC), head=(32, 24), rgb=False,
                                         starts_per_house=32))
CFG = AgentConfig(memory=MemoryConfig(max_instances=64, max_voxels=8192, max_points=128, max_regions=16,
                                      voxel_size=0.1))
STEPS = 200


# Stand-in caption embeddings: the loop only needs them to be consistent.
RO = Rollout(env=ENV, config=CFG,
             ctx=policy.Context(cooccurrence=jnp.asarray(cooccurrence.default_table()),
                                arm_home=ENV.arm_home),
             perception=per.PerceptionParams(), captions=per.CaptionTable.build(fake_encode), max_steps=STEPS,
             num_steps=2 * STEPS, trace=True)
RUN = RO.compiled(2)


def rows(eps, names):
    ep = jax.tree.map(lambda *x: jnp.stack(x), *eps)
    return ep, methods.stack(names), jnp.stack([jax.random.PRNGKey(7)] * len(eps))


@functools.lru_cache(maxsize=None)
def traced(key):
    """Cached runs by scenario name: (records, per-step traces) on the host."""
    ep, names = SCENARIOS[key]()
    rec, tr, _ = RUN(*rows(ep, names))
    return jax.tree.map(np.asarray, rec), jax.tree.map(np.asarray, tr)


def run(key):
    return traced(key)[0]


SCENARIOS = {
    "in_view": lambda: ([scenarios.in_view(BANK, HC)] * 2, ["omninav", "nearest_frontier"]),
    "relocation": lambda: ([scenarios.relocation(BANK, HC)] * 2, ["omninav", "omninav_star"]),
    "relocation_alone": lambda: ([scenarios.relocation(BANK, HC)] * 2, ["omninav", "omninav"]),
}


def test_objectnav_target_in_view_succeeds():
    rec = run("in_view")
    assert rec.ended[:, 0].all() and rec.stopped[:, 0].all()
    assert rec.success[:, 0].all(), rec.success
    assert (rec.path_length[:, 0] > 0).all() and (rec.steps[:, 0] < STEPS).all()


def test_relocated_target_passed_by_omninav_failed_by_omninav_star():
    rec = run("relocation")
    assert rec.success[:, 0].all(), "both reach the first target"
    assert rec.success[0, 1], "OmniNav re-finds the moved object"
    assert rec.stopped[1, 1] and not rec.success[1, 1], "OmniNav* stops at the stale place"


def test_stop_reasons_and_stop_targets_agree_with_the_record():
    """Issue 34's per-subtask fields, on every scenario row: success iff the reason is success, a stop
    that failed is a wrong stop, a give-up ended without a stop before the budget, out_of_steps never
    ended or ended as the budget ran out; a stop has a true category and a distance, nothing else does.
    OmniNav*'s stale stop in the relocation episode is a wrong stop at something else than the target."""
    from omninav_jax.eval import metrics

    for key in SCENARIOS:
        rec = run(key)
        ep = SCENARIOS[key]()[0][0]
        assert_stop_reasons_agree(rec, [int(ep.num_subtasks)] * rec.success.shape[0], STEPS, key)
    rec = run("relocation")
    ep = SCENARIOS["relocation"]()[0][0]
    target = tasks.truth_categories(scenarios.house(BANK, int(ep.house)))[np.flatnonzero(np.asarray(ep.goal[1]))[0]]
    assert rec.stop_reason[1, 1] == metrics.WRONG_STOP and rec.stop_category[1, 1] != target
    assert rec.stop_reason[:, 0].tolist() == [metrics.SUCCESS] * 2 and (rec.stop_dist[:, 0] <= tasks.SUCCESS_DIST).all()


def test_rows_are_independent_of_batch_company():
    a, b = run("relocation"), run("relocation_alone")
    for f in ("ended", "stopped", "success", "steps", "path_length", "start_xy", "stop_reason", "stop_category",
              "stop_dist"):
        np.testing.assert_array_equal(getattr(a, f)[0], getattr(b, f)[0], err_msg=f)
        np.testing.assert_array_equal(getattr(b, f)[0], getattr(b, f)[1], err_msg=f)


def test_viz_of_the_relocation_episode(tmp_path):
    from PIL import Image

    rec, tr = traced("relocation")
    row = jax.tree.map(lambda x: x[0], tr)                     # OmniNav's row
    ep = SCENARIOS["relocation"]()[0][0]
    lg = viz.logged_from(row, jax.tree.map(lambda x: x[0], rec), CFG.memory, viz.subtask_targets(ep.query), "test")
    # one target per subtask (the rings follow the subtask in progress): each subtask's goal instances are of it
    cats = tasks.truth_categories(scenarios.house(BANK, int(ep.house)))
    for s in range(int(ep.num_subtasks)):
        assert set(cats[np.flatnonzero(np.asarray(ep.goal[s]))]) == {lg.target_category[s]}
    ended = np.flatnonzero(row["mode"] == policy.DONE)
    assert lg.num_steps == (ended[0] + 1 if ended.size else row["mode"].shape[0])
    n = viz.write_video(lg, tmp_path / "ep.gif", px=120)
    gif = Image.open(tmp_path / "ep.gif")
    assert n == lg.num_steps == gif.n_frames
    assert any("relocated" in viz._events(row, t) for t in range(lg.num_steps))
    full = viz.summary_png(lg, tmp_path / "ep.png", px=400)
    assert np.array_equal(np.asarray(Image.open(tmp_path / "ep.png"))[..., :3], full)
    assert full.shape == (400, 400 + int(round(viz.PANEL * 400)), 3)
    lines = viz.outcome_lines(lg)
    assert lines and all(l.startswith(f"subtask {i + 1}: ") for i, l in enumerate(lines))
    assert ("success" in lines[0]) == bool(np.asarray(lg.record.success)[0])
    panel = full[:, 400:]
    assert (panel.min(-1) < 128).mean() > 0.01                     # the side panel holds text and a legend
    img = full[:, :400]                                             # the map
    # the trajectory: pure red pixels at (or next to) the base positions, none far from the path
    red = (img[..., 0] == 255) & (img[..., 1] == 0) & (img[..., 2] == 0)
    pix = np.round(viz.world_to_pixel(lg, row["base"][:lg.num_steps, :2], img.shape)).astype(int)
    pix = np.clip(pix, 1, np.array(img.shape[:2]) - 2)
    near = np.array([red[r - 1:r + 2, c - 1:c + 2].any() for r, c in pix])
    assert near.mean() > 0.95, near.mean()
    rr, cc = np.nonzero(red)
    d = np.min(np.hypot(rr[:, None] - pix[None, :, 0], cc[:, None] - pix[None, :, 1]), 1)
    assert d.max() <= 4 and red.sum() > 50


def test_trace_goal_fields_count_goal_pixels_and_detections():
    from omninav_jax.eval.rollout import _trace_goals

    rng = np.random.default_rng(3)
    n, S = 9, 4
    inst = rng.integers(-1, n, (24, 32))
    depth = np.where(rng.uniform(size=inst.shape) < 0.2, 0.0, 1.0).astype(np.float32)
    goal = rng.uniform(size=(S, n)) < 0.3
    ids, valid = np.array([2, -1, 5, 7]), np.array([True, True, True, False])
    ep = scenarios.relocation(BANK, HC).replace(goal=jnp.asarray(goal))
    raw = per.RawDetections(mask=jnp.zeros((4,) + inst.shape, bool), category=jnp.zeros(4, jnp.int32),
                            instance=jnp.asarray(ids), valid=jnp.asarray(valid))
    out = _trace_goals(ep, {"depth": jnp.asarray(depth), "instance": jnp.asarray(inst)}, raw)
    ref_px = [int(sum(goal[s, i] for i, d in zip(inst.ravel(), depth.ravel()) if i >= 0 and d > 0)) for s in range(S)]
    ref_det = [any(goal[s, i] for i, v in zip(ids, valid) if i >= 0 and v) for s in range(S)]
    np.testing.assert_array_equal(np.asarray(out["goal_px"]), ref_px)
    np.testing.assert_array_equal(np.asarray(out["goal_detected"]), ref_det)


def test_the_relocated_target_was_in_view_and_detected_before_it_moved():
    _, tr = traced("relocation")
    before = tr["subtask"][0] == 0                      # OmniNav's row, subtask 1 (the move comes after it)
    assert tr["goal_px"][0][before, 1].max() >= 8 and tr["goal_detected"][0][before, 1].any()
    assert (tr["goal_px"][0] <= tr["inst_px"][0][:, None]).all()
