"""OmniNav as one pure control step (paper Eq. overall_formulate, composed as in its Fig. framework).

Each step: the memory factor integrates the frame and detections (instances, persistence, scene graph,
progress map); the search factor computes the region posterior (DA-RPA + exploration progress), the
frontier decision and the confirmation scores of the target-category candidates (memory subgraph + the
VLM's view of a candidate it can see), then the exploration–exploitation transition picks what to do;
the navigation controller drives the base along the grid path. Modes:

  EXPLORE   go to the frontier f* (Eq. frontier_select); with none reachable, turn in place to map the
            surroundings, and give the subtask up after `give_up_turns` full turns.
  APPROACH  go to the reachable cell nearest a candidate (accepted, or exploited by the E-E rule).
  VERIFY    at the candidate, face it and watch it for `verify_steps` frames; stop if it is still there
            and accepted (S_confirm > τ_confirm), otherwise reject it and explore again. A candidate the
            persistence filter removes (it was moved) ends the approach at once: the stale instance is
            gone from memory and search resumes (paper, Section 3SM). OmniNav* (trust_memory) stops on
            arrival.
  DONE      all subtasks ended; the base stands still.

Which method runs is decided by `AgentParams` values only (see methods.py).
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct
from jaxtyping import Array, Bool, Float, Int

from .. import geometry
from ..memory import progress_map, scene_graph
from ..memory import step as memory_step
from ..memory.step import MemoryState
from ..search import confirm, frontier, geodesic, region_belief
from ..search.query import QueryGraph
from ..types import DepthFrame, Detections
from . import nav
from .params import AgentConfig, AgentParams

EXPLORE, APPROACH, VERIFY, DONE = 0, 1, 2, 3
MODE_NAMES = ("explore", "approach", "verify", "done")
DT = 0.1                               # control period (s): the world's 0.02 s x 5 substeps


@struct.dataclass
class Context:
    """Constants of a run: the co-occurrence table q [K, K] and the arm's rest pose [6]."""

    cooccurrence: Float[Array, "k k"]
    arm_home: Float[Array, "6"]


@struct.dataclass
class AgentState:
    memory: MemoryState
    mode: Int[Array, ""]
    subtask: Int[Array, ""]
    cand: Int[Array, ""]               # memory slot pursued (-1 none)
    cand_uid: Int[Array, ""]           # its uid: a reused slot is another instance
    rejected: Int[Array, "n"]          # uid rejected in this subtask, per slot (-1 none)
    vlm_score: Float[Array, "n"]       # last S_vlm per slot, valid while vlm_uid matches the slot's uid
    vlm_uid: Int[Array, "n"]
    blocked: Bool[Array, "gx gy"]      # frontier cells blacklisted after getting stuck
    verify: Float[Array, ""]
    turned: Float[Array, ""]           # rad turned in place with nothing to do
    backoff: Float[Array, ""]
    spin: Float[Array, ""]             # rad left of the initial look-around turn
    goal: Int[Array, "2"]              # frontier cell being explored (-1, -1 none)
    goal_age: Float[Array, ""]         # steps since it was chosen
    anchor: Float[Array, "2"]          # base xy at the last stuck check
    t_sub: Int[Array, ""]              # steps in the current subtask
    overflow: Bool[Array, ""]          # a capacity ran out at some step


def init(config: AgentConfig, base: Float[Array, "3"]) -> AgentState:
    n = config.memory.max_instances
    return AgentState(memory=memory_step.init(config.memory), mode=jnp.int32(EXPLORE), subtask=jnp.int32(0),
                      cand=jnp.int32(-1), cand_uid=jnp.int32(-1), rejected=jnp.full(n, -1, jnp.int32),
                      vlm_score=jnp.zeros(n, jnp.float32), vlm_uid=jnp.full(n, -1, jnp.int32),
                      blocked=jnp.zeros(config.memory.grid_shape, bool), verify=jnp.float32(0.0),
                      turned=jnp.float32(0.0), backoff=jnp.float32(0.0), spin=jnp.float32(2 * math.pi),
                      goal=jnp.full(2, -1, jnp.int32), goal_age=jnp.float32(0.0), anchor=jnp.asarray(base[:2], jnp.float32),
                      t_sub=jnp.int32(0), overflow=jnp.bool_(False))


def _subtask_query(query: QueryGraph, s) -> QueryGraph:
    n = query.category.shape[0]
    return jax.tree.map(lambda x: x[jnp.clip(s, 0, n - 1)], query)


def candidate_scores(mem: MemoryState, qg: QueryGraph, state: AgentState, assigned, dets: Detections, vlm, key,
                     params: AgentParams, config: AgentConfig):
    """S_confirm for every memory slot (Eq. score_fusion), the candidate mask, and the VLM cache after
    asking the VLM about the best candidate detected in this frame."""
    inst, graph = mem.objects.instances, mem.graph
    n = inst.valid.shape[0]
    p = params.search

    def s_mem(i):
        g = confirm.memory_subgraph(i, inst.valid, inst.category, inst.attributes, inst.n_obs, graph.edges,
                                    config.search.max_subgraph)
        return confirm.source_score(qg, g, p)

    smem = jax.vmap(s_mem)(jnp.arange(n))
    cand_ok = inst.valid & (inst.category == qg.target) & (state.rejected != inst.uid)
    seen = jnp.any((assigned[:, None] == jnp.arange(n)[None, :]) & dets.valid[:, None], 0)
    pick = cand_ok & seen
    v = jnp.argmax(jnp.where(pick, smem, -1.0))
    mask = jnp.any(dets.mask & ((assigned == v) & dets.valid)[:, None, None], 0)
    g = vlm(key, mask)
    sv = confirm.source_score(qg, g, p)
    ask = jnp.any(pick) & g.available
    vlm_score = jnp.where(ask & (jnp.arange(n) == v), sv, state.vlm_score)
    vlm_uid = jnp.where(ask & (jnp.arange(n) == v), inst.uid, state.vlm_uid)
    unseen = jnp.where(qg.num_constraints > 0, p.neutral, 1.0)       # an unavailable source's S_x
    svlm = jnp.where(vlm_uid == inst.uid, vlm_score, unseen)
    a = confirm.alpha(inst.n_obs, p)
    return a * smem + (1.0 - a) * svlm, cand_ok, vlm_score, vlm_uid


def step(state: AgentState, frame: DepthFrame, dets: Detections, vlm, base: Float[Array, "3"], query: QueryGraph,
         num_subtasks, budget_out, key, params: AgentParams, config: AgentConfig, ctx: Context):
    """One control step. `vlm(key, candidate_mask [h, w]) -> LocalGraph` is the VLM's view of this frame;
    `query` holds the QueryGraph of every subtask [S]; `budget_out`: the current subtask ran out of steps.
    Returns (state, action [10], info)."""
    mc, pn = config.memory, params.nav
    k_mem, k_vlm = jax.random.split(key)
    # Far detection pixels are not fused: beyond fuse_range their points are sparser than the voxels,
    # views stop overlapping and each would start a duplicate instance.
    near = frame.valid & (frame.depth <= pn.fuse_range)
    mask = dets.mask & near[None]
    dets = dets.replace(mask=mask, valid=dets.valid & (jnp.sum(mask, (1, 2)) > 0))
    mem, minfo = memory_step.update(state.memory, frame, dets, k_mem, params.memory, mc)
    inst, graph, pm = mem.objects.instances, mem.graph, mem.progress
    origin = jnp.asarray(mc.world_origin[:2], jnp.float32)
    cs = mc.cell_size
    shape = mc.grid_shape
    centres = progress_map.cell_centres(mc)

    # ---- maps and the geodesic field from the robot
    occ = progress_map.occupied(pm, params.memory)
    trav = progress_map.traversable(pm, params.memory)
    rc = jnp.clip(geometry.world_to_cell(base[:2], origin, cs), 0, jnp.asarray(shape) - 1)
    plan = nav.planning_map(trav, occ, rc, config.inflate_cells)
    dist, _, _ = geodesic.geodesic_distance(plan, rc, cs, config.search.max_passes)

    # ---- target search: region posterior and frontier choice (Section EE)
    qg = _subtask_query(query, state.subtask)
    cent, _ = scene_graph.region_centroids(graph, inst.centroid, inst.valid)
    cell_region = progress_map.cell_regions(cent, graph.region_valid, inst.bbox_min, inst.bbox_max, graph.region_of,
                                            inst.valid, params.memory, mc)
    n_e, n_o = progress_map.region_cell_counts(pm.state, cell_region, mc.max_regions)
    rb = region_belief.region_posterior(inst.valid, inst.category, inst.belief, graph.region_of, graph.region_valid,
                                        n_e, n_o, qg.target, ctx.cooccurrence, params.search, config.search)
    # Frontier cells the camera cannot see from where the robot stands (closer than min_frontier_dist:
    # inside the depth sensor's minimum range) are skipped: driving there cannot explore them.
    front = nav.frontier_cells(pm.state, progress_map.frontier(pm, params.memory), trav, pn.unknown_frontiers)
    # Isolated frontier specks (single Observed cells inside Explored floor, sensor noise) are dropped, as
    # frontier-based exploration drops clusters below a minimum size.
    front = front & (nav.box_count(front, 2) >= pn.min_frontier_cells)
    front = front & ~state.blocked & (dist >= pn.min_frontier_dist)
    fs = frontier.scores(front, dist, cell_region, rb["posterior"], graph.region_valid, params.search)
    fcell, _, _, exhausted = frontier.select(fs, dist)
    # Commitment: the chosen frontier is kept while it is still a reachable frontier, for up to
    # commit_steps; re-deciding every step makes the robot dither between near-equal frontiers.
    g = jnp.clip(state.goal, 0, jnp.asarray(shape) - 1)
    keep_goal = ((state.goal[0] >= 0) & front[g[0], g[1]] & jnp.isfinite(dist[g[0], g[1]])
                 & (state.goal_age < pn.commit_steps))
    fcell = jnp.where(keep_goal, state.goal, fcell)
    exhausted = exhausted & ~keep_goal
    goal_age = jnp.where(keep_goal, state.goal_age + 1.0, 0.0)

    # ---- candidates, confirmation and the E-E transition (Section FGTC)
    s_conf, cand_ok, vlm_score, vlm_uid = candidate_scores(mem, qg, state, minfo["assigned"], dets, vlm, k_vlm,
                                                           params, config)
    eta = confirm.search_progress(jnp.sum(pm.state == progress_map.EXPLORED),
                                  jnp.sum(pm.state == progress_map.OBSERVED))
    dec = confirm.decide(s_conf, cand_ok, eta, params.search)
    n = inst.valid.shape[0]
    c = jnp.clip(state.cand, 0, n - 1)
    alive = (state.cand >= 0) & cand_ok[c] & (inst.uid[c] == state.cand_uid)
    pursuing = (state.mode == APPROACH) | (state.mode == VERIFY)
    keep = pursuing & alive
    go = dec["accept"] | dec["exploit"]
    cand = jnp.where(keep, state.cand, jnp.where(go, dec["best"], -1)).astype(jnp.int32)
    cc = jnp.clip(cand, 0, n - 1)
    cand_uid = jnp.where(cand >= 0, inst.uid[cc], -1)
    mode = jnp.where(keep, state.mode, jnp.where(go, APPROACH, EXPLORE))
    lo, hi = inst.bbox_min[cc, :2], inst.bbox_max[cc, :2]
    near = (cand >= 0) & (nav.box_distance(base[:2], lo, hi) <= pn.stop_dist)
    mode = jnp.where((mode == APPROACH) & near, VERIFY, mode)
    mode = jnp.where(state.mode == DONE, DONE, mode)

    # ---- VERIFY: face the candidate, watch it, then stop or reject
    wz_face, err = nav.face(base, inst.centroid[cc, :2], pn.w_max, pn.k_turn)
    facing = err < pn.face_tol
    verify = jnp.where((mode == VERIFY) & (state.mode == VERIFY), state.verify, 0.0)
    verify = verify + ((mode == VERIFY) & facing).astype(jnp.float32)
    watched = (mode == VERIFY) & (verify >= pn.verify_steps)
    arrived_trusting = (mode == VERIFY) & pn.trust_memory
    accepted = s_conf[cc] > params.search.tau_confirm
    stop = arrived_trusting | (watched & accepted)
    reject = watched & ~accepted & ~pn.trust_memory
    rejected = jnp.where(reject & (jnp.arange(n) == cc), cand_uid, state.rejected)
    mode = jnp.where(reject, EXPLORE, mode)

    # ---- motion: a waypoint on the grid path to the goal cell
    app, app_ok = nav.approach_cell(dist, centres, lo, hi, pn.stop_dist - 0.5 * cs)
    to_cand = (mode == APPROACH) & app_ok
    goal = jnp.where(to_cand, app, fcell)
    has_goal = to_cand | ~exhausted
    wp, wp_ok = nav.waypoint(dist, goal, config.lookahead_cells * cs, config.max_backtrack)
    wp_xy = origin + (wp.astype(jnp.float32) + 0.5) * cs
    vx, wz = nav.drive(base, wp_xy, pn.v_max, pn.w_max, pn.k_turn)
    idle = (mode != VERIFY) & ~(has_goal & wp_ok)
    vx = jnp.where(idle | (mode == VERIFY), 0.0, vx)
    wz = jnp.where(idle, pn.w_max, jnp.where(mode == VERIFY, wz_face, wz))
    turned = jnp.where(idle, state.turned + pn.w_max * DT, 0.0)
    give_up = idle & (turned >= pn.give_up_turns * 2 * math.pi)

    # ---- stuck: blacklist the goal area and back off
    t_sub = state.t_sub + 1
    check = (t_sub % jnp.maximum(pn.stuck_steps, 1.0).astype(jnp.int32)) == 0
    moved = jnp.linalg.norm(base[:2] - state.anchor)
    driving = (mode != VERIFY) & ~idle
    stuck = check & driving & (moved < pn.stuck_dist)
    blocked = state.blocked | (stuck & nav.disk(shape, goal, 3))
    backoff = jnp.where(stuck, pn.backoff_steps, jnp.maximum(state.backoff - 1.0, 0.0))
    anchor = jnp.where(check, base[:2], state.anchor)
    vx = jnp.where(backoff > 0, -0.2, vx)
    wz = jnp.where(backoff > 0, 0.0, wz)
    # The initial look-around (a full turn in place, as ObjectNav agents commonly start).
    spinning = pn.initial_spin & (state.spin > 0) & (mode == EXPLORE)
    vx, wz = jnp.where(spinning, 0.0, vx), jnp.where(spinning, pn.w_max, wz)
    spin = jnp.where(spinning, state.spin - pn.w_max * DT, jnp.where(mode == EXPLORE, state.spin, 0.0))

    # ---- subtask bookkeeping
    active = state.mode != DONE
    ended = active & (stop | give_up | budget_out)
    subtask = state.subtask + ended.astype(jnp.int32)
    finished = subtask >= num_subtasks
    mode = jnp.where(ended, jnp.where(finished, DONE, EXPLORE), mode)
    reset = ended
    stand = (mode == DONE) | ended
    vx, wz = jnp.where(stand, 0.0, vx), jnp.where(stand, 0.0, wz)
    action = jnp.concatenate([jnp.stack([vx, 0.0, wz]), ctx.arm_home, jnp.zeros(1)])
    new = AgentState(memory=mem, mode=mode.astype(jnp.int32), subtask=subtask, cand=jnp.where(reset, -1, cand),
                     cand_uid=jnp.where(reset, -1, cand_uid), rejected=jnp.where(reset, -1, rejected),
                     vlm_score=vlm_score, vlm_uid=vlm_uid, blocked=jnp.where(reset, False, blocked),
                     verify=jnp.where(reset, 0.0, verify), turned=jnp.where(reset, 0.0, turned),
                     backoff=jnp.where(reset, 0.0, backoff), spin=spin,
                     goal=jnp.where(reset | (mode != EXPLORE), -1, fcell), goal_age=jnp.where(reset, 0.0, goal_age),
                     anchor=anchor, t_sub=jnp.where(reset, 0, t_sub),
                     overflow=state.overflow | mem.overflow)
    info = dict(ended=ended, stopped=ended & stop, gave_up=ended & give_up & ~stop, ended_subtask=state.subtask,
                mode=mode, goal=goal, waypoint=wp, cand=cand, exhausted=exhausted, posterior=rb["posterior"],
                s_best=dec["s_best"])
    return new, action, info
