"""End to end on hand-built memory (paper Fig. explo_progress_posterior): two regions, the semantically
likely one already explored without the target; the posterior sends the robot to the other one, while
the w/o-exploration-progress ablation keeps searching the explored region."""
import jax
import jax.numpy as jnp
import numpy as np

from omninav_jax.agent.methods import get as method_params
from omninav_jax.memory import progress_map as pm
from omninav_jax.memory import scene_graph as sg
from omninav_jax.memory.params import MemoryConfig, MemoryParams
from omninav_jax.search import cooccurrence, frontier, region_belief
from omninav_jax.search.params import SearchConfig, SearchParams
from omninav_jax.text import vocabulary

MCFG = MemoryConfig(max_instances=6, max_regions=3, world_origin=(-3.0, -3.0, -0.5),
                    world_extent=(6.0, 6.0, 3.0), cell_size=0.25)
MP = MemoryParams(r_max=3.0)
GX, GY = MCFG.grid_shape
cid = vocabulary.category_id


def box(x, y, half=0.3, h=0.8):
    return np.array([x - half, y - half, 0.0], np.float32), np.array([x + half, y + half, h], np.float32)


def scene():
    # Region 0 (x < 0): an office corner — desk, chair, shelf: where books are likely.
    # Region 1 (x > 0): a living corner — sofa and tv: books less likely.
    names = [("desk", -1.5, 1.0, 0), ("chair", -1.0, 1.5, 0), ("shelf", -2.0, 0.5, 0),
             ("sofa", 1.8, -0.5, 1), ("tv", 2.2, 0.5, 1)]
    n = MCFG.max_instances
    valid = np.zeros(n, bool)
    cat = np.zeros(n, np.int32)
    cen = np.zeros((n, 3), np.float32)
    bmin = np.zeros((n, 3), np.float32)
    bmax = np.zeros((n, 3), np.float32)
    region_of = np.full(n, -1, np.int32)
    for i, (c, x, y, r) in enumerate(names):
        valid[i], cat[i], region_of[i] = True, cid(c), r
        bmin[i], bmax[i] = box(x, y)
        cen[i] = (bmin[i] + bmax[i]) / 2
    graph = sg.init(MCFG).replace(region_of=jnp.asarray(region_of),
                                  region_valid=jnp.array([True, True, False]))
    state = np.full((GX, GY), pm.OBSERVED, np.int8)
    state[:12, :] = pm.EXPLORED                     # region 0 searched almost completely ...
    state[0:3, 18:24] = pm.OBSERVED                 # ... but for one corner
    state[12:17, :] = pm.EXPLORED                   # region 1 only seen from its border
    progress = pm.init(MCFG).replace(state=jnp.asarray(state))
    return dict(valid=valid, cat=cat, cen=cen, bmin=bmin, bmax=bmax, graph=graph, progress=progress,
                belief=np.ones(n, np.float32))


def decide(s, params, robot_xy=(-1.0, 0.5)):
    graph, progress = s["graph"], s["progress"]
    rc, _ = sg.region_centroids(graph, s["cen"], s["valid"])
    cell_region = pm.cell_regions(rc, graph.region_valid, s["bmin"], s["bmax"], graph.region_of, s["valid"],
                                  MP, MCFG)
    n_e, n_o = pm.region_cell_counts(progress.state, cell_region, MCFG.max_regions)
    q = cooccurrence.default_table()
    post = region_belief.region_posterior(s["valid"], s["cat"], s["belief"], graph.region_of, graph.region_valid,
                                          n_e, n_o, jnp.int32(cid("book")), q, params)
    robot = ((np.asarray(robot_xy) - MCFG.world_origin[:2]) / MCFG.cell_size).astype(np.int32)
    out = frontier.decide(pm.traversable(progress, MP), pm.frontier(progress, MP), cell_region, post["posterior"],
                          graph.region_valid, robot, MCFG.cell_size, params, SearchConfig())
    return out, post, cell_region


DECIDE = jax.jit(decide)


def test_posterior_redirects_search_to_unexplored_region():
    s = scene()
    out, post, cell_region = DECIDE(s, SearchParams())
    cell_region = np.asarray(cell_region)
    prior, eta, p = (np.asarray(post[k]) for k in ("prior", "eta", "posterior"))
    assert prior[0] > prior[1] > 0                        # the office is the semantically likely region
    assert eta[0] > 0.9 and eta[1] < 0.5                  # ... but it has been searched
    assert p[1] > p[0]                                    # negative evidence flips the belief
    cell = tuple(np.asarray(out.cell))
    assert not bool(out.exhausted) and bool(out.converged)
    assert cell_region[cell] == 1                         # the robot is sent to the other region
    # Without exploration progress the likely-but-searched region keeps the robot, and its frontier
    # is the nearer one: the posterior, not distance, made the difference.
    out2, _, cr2 = DECIDE(s, method_params("without_progress").search)
    assert np.asarray(cr2)[tuple(np.asarray(out2.cell))] == 0
    assert float(out2.distance) < float(out.distance)
