"""End to end in the MJX world: the whole OmniNav loop (render → perceive → memory → search → move) as one
compiled, vmapped rollout, on constructed episodes with real outcomes:

- ObjectNav with the target in view from the start succeeds (stops within 1 m of it);
- the relocated-target episode (a target seen in subtask 1 is moved before subtask 2 asks for it) is
  passed by OmniNav, whose persistence filter removes the stale instance, and failed by OmniNav*, which
  trusts its memory and stops at the old place;
- determinism: the same rows give the same records; a method's row gives the same record whether the
  batch holds other methods or only that one.

One compiled program (2 rows, 32 x 24 head depth, small memory) serves every test (~2-3 min to compile on
2 CPU cores)."""
import functools

import jax
import jax.numpy as jnp
import numpy as np

from omninav_jax.agent import methods, policy
from omninav_jax.agent.params import AgentConfig
from omninav_jax.eval import tasks
from omninav_jax.eval.rollout import Rollout
from omninav_jax.memory.params import MemoryConfig
from omninav_jax.search import cooccurrence
from omninav_jax.sim import env as wenv
from omninav_jax.sim import events, houses, perception as per, world
from omninav_jax.text import vocabulary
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
                                arm_home=ENV._data0.qpos[jnp.asarray(ENV.template.qpos_arm)]),
             perception=per.PerceptionParams(), captions=per.CaptionTable.build(fake_encode), max_steps=STEPS,
             num_steps=2 * STEPS)
RUN = RO.compiled(2)


def house(i):
    return jax.tree.map(lambda x: np.asarray(x[i]), BANK)


def free_cells(hi):
    """Centres of the free cells (robot clearance) of house `hi`: candidate starts."""
    cells = np.argwhere(tasks.free_grid(house(hi), HC))
    return np.asarray(HC.world_origin) + (cells + 0.5) * HC.cell_size


def episode(hi, start, queries, goals, schedule=None):
    n_truth = len(tasks.truth_categories(house(hi)))
    q, g = tasks._pad_subtasks(queries, goals, n_truth)
    return tasks.Episode(house=jnp.int32(hi), start=jnp.asarray(start, jnp.float32), task=jnp.int32(tasks.DYNAMIC),
                         level=jnp.int32(0), num_subtasks=jnp.int32(len(queries)), query=q, goal=jnp.asarray(g),
                         schedule=schedule if schedule is not None else events.Schedule.empty(4))


def rows(eps, names):
    ep = jax.tree.map(lambda *x: jnp.stack(x), *eps)
    return ep, methods.stack(names), jnp.stack([jax.random.PRNGKey(7)] * len(eps))


@functools.lru_cache(maxsize=None)
def run(key):
    """Cached runs by scenario name (each test reads the records it needs)."""
    ep, names = SCENARIOS[key]()
    return jax.tree.map(np.asarray, RUN(*rows(ep, names)))


def in_view():
    """The first house / furniture category (sofa, bed, table) with a start 1.2-2.5 m away facing it."""
    rng = np.random.default_rng(0)
    for hi in range(len(SEEDS)):
        cats = tasks.truth_categories(house(hi))
        for name in ("sofa", "bed", "table"):
            goal = cats == vocabulary.category_id(name)
            st = tasks.facing_start(rng, free_cells(hi), house(hi), goal) if goal.any() else None
            if st is not None:
                return episode(hi, st, [tasks.object_goal_query(vocabulary.category_id(name))[1]], [goal])
    raise AssertionError("no in-view ObjectNav start in the test houses")


def relocation():
    """Subtask 1: go to a piece of furniture (unique category) holding a movable object of a unique
    category; the object is then moved onto the floor elsewhere, >= 2.2 m away; subtask 2 asks for
    the object. OmniNav* trusts the instance it mapped in subtask 1."""
    rng = np.random.default_rng(1)
    for hi in range(len(SEEDS)):
        h = house(hi)
        cats = tasks.truth_categories(h)
        F = h.furn_mask.shape[0]
        free = tasks.free_grid(h, HC)
        for o in np.flatnonzero(h.obj_mask):
            sup = h.obj_support[o]
            if (sup < 0 or (cats == h.obj_category[o]).sum() != 1 or (cats == cats[sup]).sum() != 1
                    or h.obj_half[o].min() < 0.1 or h.furn_hi[sup, 2] > 0.8):      # big enough to detect at 32 x 24
                continue
            goal1 = cats == cats[sup]
            st = tasks.facing_start(rng, free_cells(hi), h, goal1)
            if st is None:
                continue
            # A free floor cell inside a room, 2.2-4 m from the support's footprint: the robot ends subtask
            # 1 within 0.9 m of that footprint, so it then stands > 1.1 m from the new place.
            cells = np.argwhere(free)
            xy = np.asarray(HC.world_origin) + (cells + 0.5) * HC.cell_size
            rlo, rhi = h.room_lo[h.room_mask], h.room_hi[h.room_mask]
            inside = np.any(np.all((xy[:, None] > rlo + 0.5) & (xy[:, None] < rhi - 0.5), -1), -1)
            flo, fhi = tasks.footprints(h)
            d = tasks.box_distance(xy, flo[sup][None], fhi[sup][None])[:, 0]
            ok = inside & (d >= 2.2) & (d <= 4.0)
            if not ok.any():
                continue
            dest = xy[np.flatnonzero(ok)[np.argmin(np.abs(d[ok] - 2.5))]]
            sched = events.Schedule.empty(4).add(0, int(o), after_subtask=1,
                                                 new_pos=(dest[0], dest[1], float(h.obj_half[o, 2])))
            q1 = tasks.object_goal_query(int(cats[sup]))[1]
            q2 = tasks.object_goal_query(int(h.obj_category[o]))[1]
            return episode(hi, st, [q1, q2], [goal1, np.arange(len(cats)) == F + o], sched)
    raise AssertionError("no relocation scenario in the test houses")


SCENARIOS = {
    "in_view": lambda: ([in_view(), in_view()], ["omninav", "nearest_frontier"]),
    "relocation": lambda: ([relocation(), relocation()], ["omninav", "omninav_star"]),
    "relocation_alone": lambda: ([relocation(), relocation()], ["omninav", "omninav"]),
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


def test_rows_are_independent_of_batch_company():
    a, b = run("relocation"), run("relocation_alone")
    for f in ("ended", "stopped", "success", "steps", "path_length", "start_xy"):
        np.testing.assert_array_equal(getattr(a, f)[0], getattr(b, f)[0], err_msg=f)
        np.testing.assert_array_equal(getattr(b, f)[0], getattr(b, f)[1], err_msg=f)


def test_same_rows_same_records():
    a = jax.tree.map(np.asarray, RUN(*rows(*SCENARIOS["in_view"]())))
    b = run("in_view")
    jax.tree.map(np.testing.assert_array_equal, a, b)
