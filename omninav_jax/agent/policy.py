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
  MANIP     (AgentConfig.manipulation only; the pick-and-place task) a verified stop on subtask 0 (pick
            the target) or 1 (place it on the receptacle) starts the manipulation skill
            (`manipulate.start`) instead of ending the subtask, and `manipulate.step` drives base, arm
            and gripper until the skill ends: DONE ends the subtask as stopped; FAILED with REPLAN_TASK
            invalidates the target's memory instance (rejected for the subtask, persistence belief 0:
            paper Section MR, "task-level recovery invalidates the stale instance") and search resumes
            for the same subtask; TERMINATE ends the episode. Between the pick and the place the gripper
            stays closed on the held object, the arm at its rest pose.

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
from ..memory.instances import Instances
from ..memory.step import MemoryState
from ..search import confirm, frontier, geodesic, region_belief
from ..search.query import QueryGraph
from ..types import DepthFrame, Detections
from ..interact import recovery
from ..robot import constants
from ..interact.robot import ArmChain
from ..interact.shell import Shell
from ..xla import sparse_cond
from . import manipulate, nav
from .params import AgentConfig, AgentParams

EXPLORE, APPROACH, VERIFY, DONE, MANIP = 0, 1, 2, 3, 4
MODE_NAMES = ("explore", "approach", "verify", "done", "manip")
DT = constants.CONTROL_DT              # control period (s)
STAGES = ("align_reached", "aligned", "grasp_reached", "grasped", "place_reached", "placed")
PICK_SUBTASK, PLACE_SUBTASK = 0, 1


@struct.dataclass
class Context:
    """Constants of a run: the co-occurrence table q [K, K] and the arm's rest pose [6]; for the
    manipulation agent (AgentConfig.manipulation) also the arm chain (`interact.robot.chain_for`)
    and the reachability shell (`interact.shell_store.get_shell`), None otherwise."""

    cooccurrence: Float[Array, "k k"]
    arm_home: Float[Array, "6"]
    chain: ArmChain | None = None
    shell: Shell | None = None


@struct.dataclass
class ManipTrack:
    """The manipulation agent's state (AgentConfig.manipulation only).

    ms: the skill's state (inert, phase DONE, between skills); its `rec` (the task's recovery state) is
    threaded from skill to skill, so rec.anomalies / rec.resolved count the whole episode. target: the
    skill's target (pick: the candidate's last perceived centroid; place: the place point). held_half:
    half height (m) of the picked instance's memory box, for the place height. stages: the stage flags
    of every skill run in the episode, OR-ed (order `STAGES`)."""

    ms: manipulate.ManipState
    target: Float[Array, "3"]
    held_half: Float[Array, ""]
    stages: Bool[Array, "6"]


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
    manip: ManipTrack | None = None    # AgentConfig.manipulation only


def _idle_skill(config: AgentConfig) -> manipulate.ManipState:
    """An inert ManipState (phase DONE, fresh recovery state) of the shapes `manipulate.start` gives for
    this config: the placeholder carried between skills."""
    p, w = config.manip_points, config.manip_window
    z, f, z6 = jnp.float32(0.0), jnp.bool_(False), jnp.zeros(6, jnp.float32)
    return manipulate.ManipState(
        phase=jnp.int32(manipulate.DONE), t=jnp.int32(0), steps=jnp.int32(0), kind=jnp.int32(manipulate.PICK),
        slot=jnp.int32(-1), endpoint=jnp.zeros(3, jnp.float32), energy=z, endpoint_ok=f,
        anchor=jnp.full(3, jnp.inf, jnp.float32), still=jnp.int32(0), q_hold=z6, q_pre=z6,
        q_goal=z6, q_lift=z6, approach=jnp.int32(-1), bias=z6, ik_ok=f, ik_err=z, action=jnp.int32(recovery.IDLE),
        rec=recovery.RecoveryState.init(), align_reached=f, aligned=f, grasp_reached=f, grasped=f,
        place_reached=f, placed=f, bad_input=f, align_timeouts=jnp.int32(0), ik_failures=jnp.int32(0),
        obstacle_pts=jnp.zeros((p, 3), jnp.float32), obstacle_mask=jnp.zeros(p, bool),
        occupied=jnp.zeros((w, w), bool), navigable=jnp.zeros((w, w), bool), origin=jnp.zeros(2, jnp.float32),
        cell_size=jnp.float32(config.memory.cell_size))


def init(config: AgentConfig, base: Float[Array, "3"]) -> AgentState:
    n = config.memory.max_instances
    manip = None
    if config.manipulation:
        manip = ManipTrack(ms=_idle_skill(config), target=jnp.zeros(3, jnp.float32), held_half=jnp.float32(0.05),
                           stages=jnp.zeros(len(STAGES), bool))
    return AgentState(memory=memory_step.init(config.memory), mode=jnp.int32(EXPLORE), subtask=jnp.int32(0),
                      cand=jnp.int32(-1), cand_uid=jnp.int32(-1), rejected=jnp.full(n, -1, jnp.int32),
                      vlm_score=jnp.zeros(n, jnp.float32), vlm_uid=jnp.full(n, -1, jnp.int32),
                      blocked=jnp.zeros(config.memory.grid_shape, bool), verify=jnp.float32(0.0),
                      turned=jnp.float32(0.0), backoff=jnp.float32(0.0), spin=jnp.float32(2 * math.pi),
                      goal=jnp.full(2, -1, jnp.int32), goal_age=jnp.float32(0.0), anchor=jnp.asarray(base[:2], jnp.float32),
                      t_sub=jnp.int32(0), overflow=jnp.bool_(False), manip=manip)


def _subtask_query(query: QueryGraph, s) -> QueryGraph:
    n = query.category.shape[0]
    return jax.tree.map(lambda x: x[jnp.clip(s, 0, n - 1)], query)


@jax.named_scope("confirm")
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
    cand_ok = inst.valid & (inst.category == qg.target) & (state.rejected != inst.uid) & (inst.n_obs >= p.min_obs)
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


@jax.named_scope("planning")
def planning(pm: progress_map.ProgressMap, base: Float[Array, "3"], params: AgentParams, config: AgentConfig):
    """(occupied, traversable, robot cell, planning map) from the progress map: the grids the geodesic
    field and the path follower use (`nav.planning_map`: obstacles inflated, the robot's cell free)."""
    mc = config.memory
    occ = progress_map.occupied(pm, params.memory)
    trav = progress_map.traversable(pm, params.memory)
    origin = jnp.asarray(mc.world_origin[:2], jnp.float32)
    rc = jnp.clip(geometry.world_to_cell(base[:2], origin, mc.cell_size), 0, jnp.asarray(mc.grid_shape) - 1)
    return occ, trav, rc, nav.planning_map(trav, occ, rc, config.inflate_cells)


@jax.named_scope("region_posterior")
def region_beliefs(mem: MemoryState, target, ctx: Context, params: AgentParams, config: AgentConfig):
    """(cell -> region map [gx, gy], region_belief.region_posterior's dict) for the target category:
    region centroids from the scene graph, cells assigned to regions, Explored / Observed counts per region,
    then DA-RPA + exploration progress (Eq. region_posterior)."""
    inst, graph, pm = mem.objects.instances, mem.graph, mem.progress
    mc = config.memory
    cent, _ = scene_graph.region_centroids(graph, inst.centroid, inst.valid)
    cell_region = progress_map.cell_regions(cent, graph.region_valid, inst.bbox_min, inst.bbox_max, graph.region_of,
                                            inst.valid, params.memory, mc)
    n_e, n_o = progress_map.region_cell_counts(pm.state, cell_region, mc.max_regions)
    rb = region_belief.region_posterior(inst.valid, inst.category, inst.belief, graph.region_of, graph.region_valid,
                                        n_e, n_o, target, ctx.cooccurrence, params.search, config.search)
    return cell_region, rb


@jax.named_scope("frontier")
def frontier_mask(pm: progress_map.ProgressMap, trav, dist, blocked, params: AgentParams):
    """The frontier cells the agent may choose: the paper's (and, with NavParams.unknown_frontiers, the
    known / unknown boundary), without specks, blacklisted cells and cells too near to explore."""
    pn = params.nav
    front = nav.frontier_cells(pm.state, progress_map.frontier(pm, params.memory), trav, pn.unknown_frontiers)
    # Isolated frontier specks (single Observed cells inside Explored floor, sensor noise) are dropped, as
    # frontier-based exploration drops clusters below a minimum size.
    front = front & (nav.box_count(front, 2) >= pn.min_frontier_cells)
    # Frontier cells the camera cannot see from where the robot stands (closer than min_frontier_dist:
    # inside the depth sensor's minimum range) are skipped: driving there cannot explore them.
    return front & ~blocked & (dist >= pn.min_frontier_dist)


@jax.named_scope("policy")
def step(state: AgentState, frame: DepthFrame, dets: Detections, vlm, base: Float[Array, "3"], query: QueryGraph,
         num_subtasks, budget_out, key, params: AgentParams, config: AgentConfig, ctx: Context, arm_obs=None):
    """One control step. `vlm(key, candidate_mask [h, w]) -> LocalGraph` is the VLM's view of this frame;
    `query` holds the QueryGraph of every subtask [S]; `budget_out`: the current subtask ran out of steps;
    `arm_obs` ({"arm_qpos" [6], "held"} of the env's observation): needed by the manipulation agent only.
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
    xs, ys = progress_map.cell_axes(mc)

    # ---- maps and the geodesic field from the robot
    occ, trav, rc, plan = planning(pm, base, params, config)
    sc = config.search
    dist, _, _ = geodesic.geodesic_distance(plan, rc, cs, sc.max_passes, sc.sweep_loop, sc.sweep_unroll)

    # ---- target search: region posterior and frontier choice (Section EE)
    qg = _subtask_query(query, state.subtask)
    cell_region, rb = region_beliefs(mem, qg.target, ctx, params, config)
    front = frontier_mask(pm, trav, dist, state.blocked, params)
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
    app, app_ok = nav.approach_cell(dist, xs, ys, lo, hi, pn.stop_dist - 0.5 * cs)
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

    # What the pictures show (eval.viz); unused outputs cost nothing under jit.
    # persistence_*: this frame's filter per slot of the previous memory (counts n_s, n_e, n_o; checked).
    maps = dict(frontier=front, frontier_score=fs, cell_region=cell_region,
                persistence_counts=minfo["counts"], persistence_checked=minfo["checked"])

    # ---- subtask bookkeeping
    active = state.mode != DONE
    if config.manipulation:
        # The skill's endpoint must stand on or next to floor seen free: cells farther than SEEN_FLOOR_CELLS
        # from any seen floor (behind walls, unexplored) count as occupied for its footprint check. Unknown
        # cells next to seen floor stay free: the low head camera leaves floor unseen along furniture edges,
        # exactly where a pick's endpoint stands.
        new, action, info = _step_manipulation(state, mem, base, num_subtasks, budget_out, key, params, config, ctx, arm_obs,
                                  occ | ~nav.dilate(trav, SEEN_FLOOR_CELLS), plan, dist, origin, dict(
                                      stop=stop, give_up=give_up, cand=cand, cand_uid=cand_uid, rejected=rejected,
                                      vlm_score=vlm_score, vlm_uid=vlm_uid, blocked=blocked, verify=verify,
                                      turned=turned, backoff=backoff, spin=spin, fcell=fcell, goal_age=goal_age,
                                      anchor=anchor, t_sub=t_sub, mode=mode, vx=vx, wz=wz, goal=goal, wp=wp,
                                      exhausted=exhausted, posterior=rb["posterior"], s_best=dec["s_best"]))
        return new, action, dict(info, maps=maps)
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
                s_best=dec["s_best"], maps=maps)
    return new, action, info


# ------------------------------------------------------------------------------------ manipulation

SEEN_FLOOR_CELLS = 3    # cells (0.3 m): see `step`, the skill's occupancy
OBSTACLE_RADIUS = 1.5   # m: memory points this close (xy) to the target feed the endpoint search (its PSO box)
PLACE_INSET = 0.1       # m: the place point lies this far past the receptacle's face nearest the robot
                        # (0.2 m put a 0.72 m cabinet top out of the arm's reach: IK failed, measured)
PLACE_CLEAR = 0.0       # m: release height above contact. The grasp point goes to the receptacle's memory top +
                        # the grasp's height above the support (held_half_height): the object's bottom meets the
                        # top (the memory tops' errors cancel to ~1 cm). A clearance costs reach: the place over a
                        # 0.72 m cabinet succeeds at 0, fails alignment at +1 cm (the shell's top; measured)
MIN_HALF, MAX_HALF, DEFAULT_HALF = 0.01, 0.2, 0.05   # m: clamp of the held object's half height
SUPPORT_RADIUS = 0.4    # m: a memory box this close (xy) under a picked object's centroid may be its support


def skill_inputs(inst: Instances, target: Float[Array, "3"], exclude, occupied, navigable, origin,
                 config: AgentConfig):
    """What `manipulate.start` needs, from the memory's instances and grids: obstacle points [P, 3] + mask
    (the valid instances' surface points nearest the target in xy, within OBSTACLE_RADIUS, except those of slot
    `exclude`: a pick's own target is not an obstacle), and windows of the occupancy / navigable grids
    (`manip_window` cells a side, clipped to the grid) around the target with their origin. A non-finite
    target gives an all-false mask (the skill then fails it as TASK_FAIL)."""
    n, p = inst.point_valid.shape
    finite = jnp.all(jnp.isfinite(target))
    t = jnp.where(finite, target, 0.0)
    pts = inst.points.reshape(n * p, 3)
    ok = (inst.valid[:, None] & inst.point_valid & (jnp.arange(n)[:, None] != exclude)).reshape(-1)
    ok = ok & jnp.all(jnp.isfinite(pts), -1)
    d = jnp.sqrt(jnp.sum((jnp.where(ok[:, None], pts, 0.0)[:, :2] - t[:2]) ** 2, -1))
    k = min(config.manip_points, n * p)
    val, idx = jax.lax.top_k(jnp.where(ok, -d, -jnp.inf), k)
    sel = jnp.where(jnp.isfinite(val)[:, None], pts[idx], 0.0)
    msk = jnp.isfinite(val) & (-val <= OBSTACLE_RADIUS) & finite
    pad = config.manip_points - k
    sel = jnp.concatenate([sel, jnp.zeros((pad, 3), sel.dtype)])
    msk = jnp.concatenate([msk, jnp.zeros(pad, bool)])
    shape = jnp.asarray(occupied.shape)
    w = min(config.manip_window, *occupied.shape)
    cs = config.memory.cell_size
    c0 = jnp.floor((t[:2] - origin) / cs).astype(jnp.int32) - w // 2
    c0 = jnp.clip(c0, 0, shape - w)
    occ_w = jax.lax.dynamic_slice(occupied, (c0[0], c0[1]), (w, w))
    nav_w = jax.lax.dynamic_slice(navigable, (c0[0], c0[1]), (w, w))
    if w < config.manip_window:      # a grid smaller than the window: pad as unknown, occupied
        e = config.manip_window - w
        occ_w = jnp.pad(occ_w, ((0, e), (0, e)), constant_values=True)
        nav_w = jnp.pad(nav_w, ((0, e), (0, e)), constant_values=False)
    return sel, msk, occ_w, nav_w, origin + c0.astype(jnp.float32) * cs


def place_point(lo: Float[Array, "3"], hi: Float[Array, "3"], base_xy: Float[Array, "2"], held_half):
    """Where the held object's centre is released on a receptacle with memory box [lo, hi]: PLACE_INSET
    past the box's point nearest the robot, in the direction from the robot to that point, at the top
    height + the object's half height + PLACE_CLEAR.

    Why not the box's centre or a point clipped to the box: the head camera (0.35 m) sits below most
    tops and sees only the near faces, so the memory box of a cabinet is a thin slab along its front
    face (measured: a point clipped into it dropped a mug 2 mm off the true edge); the top extends away
    from the robot, and the arm reaches ~0.64 m forward, so a point just past the near face is both on
    the top and in reach. Its height is the box's top (the faces' highest points)."""
    q = jnp.clip(base_xy, lo[:2], hi[:2])
    v = q - base_xy
    n = jnp.sqrt(jnp.sum(v * v))
    c = 0.5 * (lo[:2] + hi[:2]) - base_xy           # robot inside the box's footprint: toward its centre
    nc = jnp.sqrt(jnp.sum(c * c))
    u = jnp.where(n > 1e-6, v / jnp.maximum(n, 1e-6),
                  jnp.where(nc > 1e-6, c / jnp.maximum(nc, 1e-6), jnp.array([1.0, 0.0])))
    xy = q + PLACE_INSET * u
    return jnp.concatenate([xy, jnp.reshape(hi[2] + held_half + PLACE_CLEAR, (1,))])


def held_half_height(inst, c) -> Float[Array, ""]:
    """Height (m) of instance slot c's centroid above its support, for the place height: above the
    highest memory box top that lies below the centroid with its xy footprint within SUPPORT_RADIUS of the
    centroid's xy, else half the slot's own box height; clamped to [MIN_HALF, MAX_HALF].

    The pick grasps at the centroid, so this is the grasp point's height above the support: released at
    that height above the receptacle's top (+ PLACE_CLEAR), the object's bottom meets the receptacle's top
    whatever part of it the memory saw. Why not its own box: the low head camera sees a small object's upper
    part only (measured: a mug's box gave 3.3 cm for a true 6.2 cm, and its centroid lay 3 cm above the true
    centre), and a release whose bottom is under the receptacle's top drops the object to the floor. Why a
    radius and not containment: a table's memory box is a slab along the face the camera saw (its top is
    right, its footprint is not), and the object stands behind that face (measured: 0.15 m)."""
    n = inst.valid.shape[0]
    p = inst.centroid[c]
    gap = nav.box_distance(p[:2], inst.bbox_min[:, :2], inst.bbox_max[:, :2])
    under = inst.valid & (jnp.arange(n) != c) & (gap <= SUPPORT_RADIUS) & (inst.bbox_max[:, 2] < p[2])
    top = jnp.max(jnp.where(under, inst.bbox_max[:, 2], -jnp.inf))
    own = 0.5 * (inst.bbox_max[c, 2] - inst.bbox_min[c, 2])
    h = jnp.where(jnp.any(under), p[2] - top, own)
    return jnp.where(jnp.isfinite(h), jnp.clip(h, MIN_HALF, MAX_HALF), DEFAULT_HALF)


def _stage_flags(ms: manipulate.ManipState):
    """The skill's stage flags in STAGES order; a stage that succeeded counts as reached (the skill marks
    a reach by the grasp point within reach_tol of the target, a grasp / place by the env's looser 6 cm
    radius: a success without that reach still is a trial of the stage)."""
    f = {k: getattr(ms, k) for k in STAGES}
    f["align_reached"] = f["align_reached"] | f["aligned"]
    f["grasp_reached"] = f["grasp_reached"] | f["grasped"]
    f["place_reached"] = f["place_reached"] | f["placed"]
    return jnp.stack([f[k] for k in STAGES])


@jax.named_scope("manipulation")
def _step_manipulation(state: AgentState, mem: MemoryState, base, num_subtasks, budget_out, key, params: AgentParams,
                       config: AgentConfig, ctx: Context, arm_obs, occ, plan, dist, origin, nv: dict):
    """The subtask bookkeeping of the manipulation agent (module docstring, MANIP), after the navigation
    part of `step` computed `nv` (its would-be outputs). A verified stop on the pick / place subtask
    starts the skill; while the skill runs its action replaces the navigation action and the navigation
    state is frozen."""
    if arm_obs is None or ctx.chain is None or ctx.shell is None:
        raise ValueError("AgentConfig.manipulation needs arm_obs (arm_qpos, held) and Context.chain / shell")
    mc = config.manip
    inst = mem.objects.instances
    n = inst.valid.shape[0]
    held = jnp.asarray(arm_obs["held"], jnp.int32)
    holding = held >= 0
    tr = state.manip
    active = state.mode != DONE
    in_manip = active & (state.mode == MANIP)
    k_start, k_skill = jax.random.split(jax.random.fold_in(key, 1))

    # ---- start a skill on a verified stop of the pick / place subtask
    is_pick = state.subtask == PICK_SUBTASK
    manip_sub = state.subtask <= PLACE_SUBTASK
    begin = active & ~in_manip & nv["stop"] & manip_sub & ~budget_out
    # A place with nothing in the gripper (the object was lost on the way) cannot succeed: the subtask ends.
    begin_bad = begin & ~is_pick & ~holding
    begin_ok = begin & ~begin_bad
    cc = jnp.clip(nv["cand"], 0, n - 1)
    lo, hi = inst.bbox_min[cc], inst.bbox_max[cc]
    held_half = jnp.where(begin_ok & is_pick, held_half_height(inst, cc), tr.held_half)
    tgt0 = jnp.where(is_pick, inst.centroid[cc], place_point(lo, hi, base[:2], held_half))
    navig = plan & jnp.isfinite(dist)

    def _start(o):          # the endpoint search (PSO): only on a start's step, batched too (`sparse_cond`)
        inst, tgt0, is_pick, cc, occ, navig, origin, key, shell, ip, ms = o
        pts, msk, ow, nw, orig = skill_inputs(inst, tgt0, jnp.where(is_pick, cc, -1), occ, navig, origin, config)
        return manipulate.start(jnp.where(is_pick, manipulate.PICK, manipulate.PLACE), tgt0, pts, msk, ow, nw, orig,
                                config.memory.cell_size, key, shell, ip, mc, slot=-1, rec=ms.rec)

    ms_started = sparse_cond(begin_ok, _start, lambda o: o[-1],
                             (inst, tgt0, is_pick, cc, occ, navig, origin, k_start, ctx.shell, params.interact, tr.ms))

    # ---- run the skill; the pick's target is the candidate as the memory sees it now
    c = jnp.clip(state.cand, 0, n - 1)
    alive = (state.cand >= 0) & inst.valid[c] & (inst.uid[c] == state.cand_uid)
    lifted = tr.ms.grasped        # after the grasp the instance moves with the gripper: keep the last target
    pick_now = jnp.where(alive & ~lifted, inst.centroid[c], jnp.where(lifted, tr.target, jnp.nan))
    target_now = jnp.where(tr.ms.kind == manipulate.PICK, pick_now, tr.target)
    obs = dict(base=base, arm_qpos=arm_obs["arm_qpos"], held=held)
    ms_run, act_skill, _ = manipulate.step(tr.ms, obs, target_now, k_skill, ctx.chain, ctx.shell, params.interact, mc)
    skill_done = in_manip & (ms_run.phase == manipulate.DONE)
    failed = in_manip & (ms_run.phase == manipulate.FAILED)
    # After a failed place the object is lost unless still in hand: nothing left to replan for.
    replan = failed & (ms_run.action == recovery.REPLAN_TASK) & ((ms_run.kind == manipulate.PICK) | holding)
    terminate = failed & ~replan

    # ---- bookkeeping
    nav_end = (nv["stop"] & ~begin) | begin_bad | nv["give_up"] | budget_out
    ended = active & jnp.where(in_manip, skill_done | terminate | budget_out, nav_end)
    stop = jnp.where(in_manip, skill_done, nv["stop"] & ~begin)
    subtask = state.subtask + ended.astype(jnp.int32)
    subtask = jnp.where(terminate, jnp.maximum(subtask, num_subtasks), subtask)
    finished = subtask >= num_subtasks
    mode = jnp.where(in_manip, jnp.where(replan, EXPLORE, MANIP), jnp.where(begin_ok, MANIP, nv["mode"]))
    mode = jnp.where(ended, jnp.where(finished, DONE, EXPLORE), mode)
    mode = jnp.where(active, mode, DONE)
    hold_nav = in_manip & ~ended & ~replan          # the skill goes on: the navigation state is frozen
    reset = ended | replan
    # task-level recovery: the stale instance is invalidated (rejected for the subtask, belief 0)
    inval = replan & (jnp.arange(n) == c) & (inst.uid == state.cand_uid)
    rejected = jnp.where(hold_nav, state.rejected, nv["rejected"])
    rejected = jnp.where(inval, state.cand_uid, rejected)
    mem = mem.replace(objects=mem.objects.replace(instances=inst.replace(belief=jnp.where(inval, 0.0,
                                                                                          inst.belief))))

    def frz(a, b):
        return jnp.where(hold_nav, a, b)

    cand = frz(state.cand, nv["cand"])
    cand_uid = frz(state.cand_uid, nv["cand_uid"])

    # ---- the skill's state and the episode's stage flags
    ms = jax.tree.map(lambda a, b, c_: jnp.where(in_manip, a, jnp.where(begin_ok, b, c_)), ms_run, ms_started, tr.ms)
    ms = jax.tree.map(lambda a, b: jnp.where(ended | replan, a, b),
                      ms.replace(phase=jnp.where(ms.phase < manipulate.DONE, manipulate.DONE, ms.phase)), ms)
    target = jnp.where(begin_ok, tgt0, jnp.where(in_manip & (tr.ms.kind == manipulate.PICK) & alive & ~lifted,
                                                  inst.centroid[c], tr.target))
    stages = tr.stages | jnp.where(in_manip | begin_ok, _stage_flags(ms), False)
    track = ManipTrack(ms=ms, target=target, held_half=held_half, stages=stages)

    # ---- action: the skill's while it runs; otherwise navigation, the gripper closed on a held object
    stand = (mode == DONE) | ended | begin_ok
    vx, wz = jnp.where(stand, 0.0, nv["vx"]), jnp.where(stand, 0.0, nv["wz"])
    nav_act = jnp.concatenate([jnp.stack([vx, 0.0, wz]), ctx.arm_home, holding.astype(jnp.float32)[None]])
    action = jnp.where(in_manip, act_skill, nav_act)
    action = jnp.where(jnp.isfinite(action), action, 0.0)

    new = AgentState(memory=mem, mode=mode.astype(jnp.int32), subtask=subtask.astype(jnp.int32),
                     cand=jnp.where(reset, -1, cand).astype(jnp.int32),
                     cand_uid=jnp.where(reset, -1, cand_uid).astype(jnp.int32),
                     rejected=jnp.where(ended, -1, rejected), vlm_score=nv["vlm_score"], vlm_uid=nv["vlm_uid"],
                     blocked=jnp.where(ended, False, frz(state.blocked, nv["blocked"])),
                     verify=jnp.where(reset | hold_nav, 0.0, nv["verify"]),
                     turned=jnp.where(reset | hold_nav, 0.0, nv["turned"]),
                     backoff=jnp.where(reset | hold_nav, 0.0, nv["backoff"]), spin=frz(state.spin, nv["spin"]),
                     goal=jnp.where(reset | hold_nav | (mode != EXPLORE), -1, nv["fcell"]),
                     goal_age=jnp.where(reset | hold_nav, 0.0, nv["goal_age"]),
                     anchor=jnp.where(hold_nav | replan, base[:2], nv["anchor"]),
                     t_sub=jnp.where(ended, 0, nv["t_sub"]), overflow=state.overflow | mem.overflow, manip=track)
    info = dict(ended=ended, stopped=ended & stop, gave_up=ended & nv["give_up"] & ~stop & ~in_manip,
                ended_subtask=state.subtask, mode=mode, goal=nv["goal"], waypoint=nv["wp"], cand=cand,
                exhausted=nv["exhausted"], posterior=nv["posterior"], s_best=nv["s_best"],
                manip_phase=jnp.where(in_manip | begin_ok, ms.phase, -1), replan=replan, terminate=terminate)
    return new, action, info
