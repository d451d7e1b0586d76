"""Does an ablation's switch change OmniNav's frontier decision? `python experiments/counterfactual.py CONFIG
[--episodes 0-23] [--ablations without_dpa,without_progress] [--batch 8] [--out FILE] [key=value ...]`.

Re-runs OmniNav on episodes of a config (never a test config) and, at every step, also takes the search
factor's step (`search.step.step`) with each ablation's SearchParams on OmniNav's own memory, detections,
pose and committed search state of that step (`state.search`: the committed goal and its age): a
counterfactual decision, the same inputs with only the switch changed (`agent.methods`: use_dpa,
use_progress). OmniNav's own trajectory is the package's (`policy.step`'s stages called in its order;
`--check K` compares its first K episodes with `eval.viz.trace_rows`, and each ablation's own rollout with
the prediction below). Per ablation, over the EXPLORE steps of each episode (before it ended):
  goal differs     the committed frontier goal (SearchView.fcell) differs from OmniNav's; the commit test
                   (`keep_goal`: a kept goal still a reachable frontier, younger than commit_steps) reads
                   no switch, so the two keep or re-decide together and a kept goal never differs: the
                   counts are also given over re-decisions (steps where OmniNav's goal_age is 0, i.e. it
                   re-chose a goal, with a frontier to choose);
  argmax differs   the best-scored frontier cell before the commit (`frontier.select` of frontier_score);
  distance         metres between the two goal cells where they differ (median / p90), and how often the
                   ablation's goal lies in another region (cell_region) than OmniNav's;
  posterior        TV distance between the two region posteriors, each normalised over the valid regions
                   (steps where either sums to 0 are skipped), and how often the posterior moves at all;
  first divergence per episode, the first step whose goal differs among the steps OmniNav drives to its
                   frontier goal: with common random numbers the ablation's own rollout is OmniNav's bit
                   for bit up to that step (`--check K` verifies it on K episodes).
The confirmation (InstanceNav's ablations: use_vlm, use_ee), over the live steps with a candidate: how
often the best candidate, accept or exploit differ from OmniNav's, and at OmniNav's accept / exploit
steps the memory's weight α(N_obs) = 1 - exp(-N_obs / N0) of its best candidate (1 - α is the VLM's) and
whether the VLM had scored that candidate at all; and what the agent acts on: on steps where it was not
already pursuing a candidate, whether the pursuit (accept or exploit, and which candidate) differs, and on
VERIFY steps whether the pursued candidate's acceptance differs (the first such step is where the
ablation's own rollout can first depart).
Also per step, OmniNav's DA-RPA groups: placed instances (valid, in a valid region) and dependency
components among them (`region_belief.region_prior`'s labels); groups == instances means use_dpa cannot
change the prior. Why: the "w/o DA-RPA" and "w/o exploration progress" ablations are near-nulls on the test
houses (results/README.md, objectnav); this tells whether their switches seldom change the chosen frontier.
"""
from __future__ import annotations

import argparse
import datetime
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from behaviour import parse_range  # noqa: E402

from omninav_jax.agent import policy  # noqa: E402

ABLATIONS = "without_dpa,without_progress"
FIELDS = ("cell", "arg", "region", "arg_region", "goal_age", "post",    # per view (OmniNav, each ablation)
          "best", "accept", "exploit", "cand_accepted")


# ---------------------------------------------------------------- the traced counterfactual episode (JAX)

def refuse_test(config: dict) -> None:
    """This script looks at single episodes: a test-split config is refused outright (one-line ValueError),
    whether or not its table is written (dev episodes only)."""
    if config.get("split") == "test":
        raise ValueError(f"{config.get('name', 'config')}: split test: counterfactual traces look at single "
                         "episodes; run it on a dev config (configs/objectnav_dev.yaml)")


def switches(base, names: list[str]) -> dict:
    """{SearchParams field: [A] values} of the ablations `names` (agent.methods applied to `base`): the
    fields any of them changes. An ablation that changes anything outside SearchParams is refused."""
    import jax

    from omninav_jax.agent import methods

    ps = [methods.get(n, base) for n in names]
    for n, p in zip(names, ps):
        same = jax.tree.map(lambda a, b: bool(np.array_equal(a, b)), p.replace(search=base.search), base)
        if not all(jax.tree.leaves(same)):
            raise ValueError(f"{n}: changes params outside SearchParams; not a counterfactual search step")
    fields = [f for f in base.search.__dataclass_fields__
              if any(not np.array_equal(getattr(p.search, f), getattr(base.search, f)) for p in ps)]
    return {f: np.stack([np.asarray(getattr(p.search, f)) for p in ps]) for f in fields}


def decision(sv, dist, cand, tau_confirm):
    """What the counterfactual compares of one SearchView: the committed goal, the argmax before the commit,
    their regions, the goal's age and the region posterior; the confirmation's best candidate, accept,
    exploit, and whether OmniNav's pursued candidate `cand` (-1: none) is accepted
    (S_confirm > tau_confirm: what VERIFY reads)."""
    import jax.numpy as jnp

    from omninav_jax.search import frontier

    arg = frontier.select(sv.frontier_score, dist)[0]
    at = lambda c: jnp.where(c[0] >= 0, sv.cell_region[jnp.maximum(c[0], 0), jnp.maximum(c[1], 0)], -1)
    return dict(cell=sv.fcell, arg=arg, region=at(sv.fcell), arg_region=at(arg), goal_age=sv.goal_age,
                post=sv.posterior, best=sv.best, accept=sv.accept, exploit=sv.exploit,
                cand_accepted=(cand >= 0) & (sv.s_conf[jnp.maximum(cand, 0)] > tau_confirm))


def best_evidence(mem, sv, sp):
    """OmniNav's best candidate: its N_obs, α(N_obs) (the memory's weight in S_confirm) and whether the VLM
    has scored it (its cached VLM score is this instance's); zeros / False without a candidate."""
    import jax.numpy as jnp

    from omninav_jax.search import confirm

    inst = mem.objects.instances
    b = jnp.maximum(sv.best, 0)
    has = sv.best >= 0
    n = jnp.where(has, inst.n_obs[b], 0.0)
    return dict(n_obs_best=n, alpha_best=jnp.where(has, confirm.alpha(n, sp), 0.0),
                vlm_best=has & (sv.vlm_uid[b] == inst.uid[b]))


def dpa_groups(mem, target, params, config, ctx):
    """(placed instances, DA-RPA groups among them) in OmniNav's memory for the target."""
    import jax.numpy as jnp

    from omninav_jax.search import region_belief

    inst, graph = mem.objects.instances, mem.graph
    _, aux = region_belief.region_prior(inst.valid, inst.category, inst.belief, graph.region_of, graph.region_valid,
                                        target, ctx.cooccurrence, params.search, config.search)
    placed = inst.valid & region_belief._in_valid_region(graph.region_of, graph.region_valid)
    roots = placed & (aux["label"] == jnp.arange(placed.shape[0]))
    return jnp.sum(placed), jnp.sum(roots)


def agent_step(state, obs, instruction, vlm, budget_out, key, params, config, ctx, alts: dict):
    """`policy.step` of the navigation agent (its stages, in its order, on the same keys) plus the search step
    with each ablation's switch values `alts` ({field: [A]}) on the same inputs. Returns (state, command,
    trace of the step)."""
    import jax
    import jax.numpy as jnp

    from omninav_jax.search import step as search_step

    k_mem, k_vlm = jax.random.split(key)
    mem, minfo, dets = policy._update_memory(state, obs, k_mem, params, config)
    qg = search_step.subtask_query(instruction.query, state.subtask)

    def search(sp):
        return search_step.step(mem, minfo["assigned"], dets, obs.base, qg, state.search, vlm, k_vlm, ctx.cooccurrence,
                                params.memory, sp, config.memory, config.search)

    sv = search(params.search)
    nd = policy.navigate(state, mem, sv, obs.base, params, config)
    new, action, info = policy._end_navigation(state, mem, nd, sv, instruction.num_subtasks, budget_out, ctx)
    # only the switches are batched: whatever reads none of them (maps, geodesic, frontier mask) is shared
    tau = params.search.tau_confirm
    alt = jax.vmap(lambda v: decision(search(params.search.replace(**v)), sv.dist, nd.cand, tau))(alts)
    own = decision(sv, sv.dist, nd.cand, tau)
    placed, groups = dpa_groups(mem, qg.target, params, config, ctx)
    out = {k: jnp.concatenate([own[k][None], alt[k]]) for k in FIELDS}
    out.update(mode=nd.mode, exhausted=sv.exhausted, valid=mem.graph.region_valid, placed=placed, groups=groups,
               base=obs.base, goal=info["goal"], end_mode=info["mode"], **best_evidence(mem, sv, params.search))
    return new, policy._command(action, info), out


def counterfactual_episode(ro, alts: dict, ep, params, key):
    """One episode as `Rollout.episode` steps it (sense -> agent -> task env), with `agent_step` as the
    agent: (record, trace [T, ...]). `live`: the step ran before the episode was done."""
    import jax

    def step(slot, _):
        es, ag = slot.es, slot.ag
        k_per, k_ag = jax.random.split(slot.keys[jax.numpy.minimum(slot.t, ro.num_steps - 1)])
        obs, _, vlm = ro.sense(k_per, es)
        ag, command, out = agent_step(ag, obs, ro.task_env.instruction(es), vlm, ag.nav.t_sub >= ro.max_steps - 1,
                                      k_ag, params, ro.config, ro.ctx, alts)
        return slot.replace(es=ro.task_env.step(es, command), ag=ag), dict(out, live=~slot.done)

    slot, tr = jax.lax.scan(step, ro.start(ep, params, key), None, length=ro.num_steps)
    return ro.finish(slot, ep), tr


def traced(exp, rows: np.ndarray, alts: dict, batch: int):
    """Yield (row, its trace as host arrays, success, steps) for `rows`, `batch` at a time (the last batch
    padded, so one program compiles)."""
    import functools

    import jax

    if exp.rollout.config.manipulation:
        raise ValueError("the counterfactual search step is the navigation agent's (not pick-and-place)")
    alts = {k: jax.numpy.asarray(v) for k, v in alts.items()}
    fn = jax.jit(jax.vmap(functools.partial(counterfactual_episode, exp.rollout, alts)))
    for i in range(0, len(rows), batch):
        idx = rows[i:i + batch]
        ep, pr, keys, _, _ = exp.rows(np.concatenate([idx, np.repeat(idx[-1:], batch - len(idx))]))
        rec, tr = jax.tree.map(np.asarray, fn(ep, pr, keys))
        for j, r in enumerate(idx):
            yield int(r), {k: v[j] for k, v in tr.items()}, bool(rec.success[j, 0]), int(rec.steps[j, 0])


# ---------------------------------------------------------------- counting (host, NumPy)

def tv_distance(p, q, valid):
    """Total variation distance between posteriors p, q [..., R], each normalised over the valid regions;
    NaN where either has no mass there."""
    p, q = np.where(valid, p, 0.0), np.where(valid, q, 0.0)
    sp, sq = p.sum(-1, keepdims=True), q.sum(-1, keepdims=True)
    ok = (sp > 0) & (sq > 0)
    tv = 0.5 * np.abs(p / np.where(ok, sp, 1.0) - q / np.where(ok, sq, 1.0)).sum(-1, keepdims=True)
    return np.where(ok, tv, np.nan)[..., 0]


def first_true(x) -> int:
    """Index of the first True of x, -1 if none."""
    i = np.flatnonzero(x)
    return int(i[0]) if i.size else -1


def views(tr: dict, k: str, a: int):
    """(OmniNav's, ablation a's) values of per-view field `k` of a trace ([T, V, ...]: view 0 is OmniNav)."""
    x = np.asarray(tr[k])
    return x[:, 0], x[:, a + 1]


def compare(tr: dict, a: int, cell_size: float) -> dict:
    """The counts of the module docstring for ablation `a` (view a + 1; view 0 is OmniNav) of one episode's
    trace: live, mode, exhausted [T], goal [T, 2] (OmniNav's driven goal), cell / arg [T, V, 2], region /
    arg_region / goal_age [T, V], post / valid [T, V, R] / [T, R]. Steps are counted where live and mode is
    EXPLORE; `first` is the first step where the goal differs among the steps where OmniNav drives to its
    frontier goal (live, not VERIFY, goal == cell: EXPLORE, or APPROACH without an approach cell), the step
    where the ablation's own rollout can first depart; `first_arg` the first EXPLORE step whose argmax differs."""
    ex = np.asarray(tr["live"]) & (np.asarray(tr["mode"]) == policy.EXPLORE)
    pick = lambda k: views(tr, k, a)                                           # noqa: E731
    (c0, c1), (g0, g1), (r0, r1) = pick("cell"), pick("arg"), pick("region")
    (age0, age1), (p0, p1) = pick("goal_age"), pick("post")
    redo = ex & ~np.asarray(tr["exhausted"]) & (age0 == 0)
    diff = ex & np.any(c0 != c1, -1)
    adiff = ex & np.any(g0 != g1, -1)
    both = diff & (c0[:, 0] >= 0) & (c1[:, 0] >= 0)
    tv = tv_distance(p0, p1, np.asarray(tr["valid"]))
    moved = np.any(np.where(np.asarray(tr["valid"]), p0 != p1, False), -1)
    steer = (np.asarray(tr["live"]) & (np.asarray(tr["mode"]) != policy.VERIFY)
             & np.all(np.asarray(tr["goal"]) == c0, -1))
    return dict(explore=int(ex.sum()), redo=int(redo.sum()), diff=int(diff.sum()), diff_redo=int((diff & redo).sum()),
                argdiff=int(adiff.sum()), argdiff_redo=int((adiff & redo).sum()),
                age_mismatch=int((ex & (age0 != age1)).sum()), other_region=int((both & (r0 != r1)).sum()),
                dist=cell_size * np.linalg.norm((c0 - c1)[both].astype(float), axis=-1),
                tv=tv[ex & np.isfinite(tv)], moved=int((ex & moved).sum()),
                first=first_true(steer & np.any(c0 != c1, -1)), first_arg=first_true(adiff))


def compare_confirm(tr: dict, a: int) -> dict:
    """The confirmation's decision for ablation `a` against OmniNav's: over the live steps with a candidate
    (OmniNav's best >= 0), steps where the best candidate, accept or exploit differ; OmniNav's accept /
    exploit steps, α(N_obs) and N_obs of its best candidate there, and how often the VLM had scored it;
    the first live step where any of the three differs (-1: none). What the agent acts on: the steps free
    to take up a candidate and those where the pursuit differs, the VERIFY steps and those where the
    pursued candidate's acceptance differs, and the first step of either (`first_act`)."""
    live = np.asarray(tr["live"])
    pick = lambda k: views(tr, k, a)                                           # noqa: E731
    (b0, b1), (ac0, ac1), (ex0, ex1) = pick("best"), pick("accept"), pick("exploit")
    cand = live & (b0 >= 0)
    any_diff = live & ((b0 != b1) | (ac0 != ac1) | (ex0 != ex1))
    dec = cand & (ac0 | ex0)
    # what the agent acts on: a new pursuit is taken only when it was not pursuing (`_pursue`'s keep needs
    # the mode before the step, the previous step's end mode, in APPROACH / VERIFY), and VERIFY reads
    # whether the pursued candidate is accepted
    prev = np.concatenate([[policy.EXPLORE], np.asarray(tr["end_mode"])[:-1]])
    free = live & ~np.isin(prev, (policy.APPROACH, policy.VERIFY))
    go0, go1 = ac0 | ex0, ac1 | ex1
    act_go = free & ((go0 != go1) | (go0 & go1 & (b0 != b1)))
    ca0, ca1 = pick("cand_accepted")
    verify = live & (np.asarray(tr["mode"]) == policy.VERIFY)
    act_verify = verify & (ca0 != ca1)
    return dict(cand=int(cand.sum()), best_diff=int((cand & (b0 != b1)).sum()),
                free=int(free.sum()), act_go=int(act_go.sum()), verify=int(verify.sum()),
                act_verify=int(act_verify.sum()), first_act=first_true(act_go | act_verify),
                accept_diff=int((live & (ac0 != ac1)).sum()), exploit_diff=int((live & (ex0 != ex1)).sum()),
                accept=int((live & ac0).sum()), exploit=int((live & ex0).sum()),
                alpha=np.asarray(tr["alpha_best"])[dec], n_obs=np.asarray(tr["n_obs_best"])[dec],
                vlm=int((dec & np.asarray(tr["vlm_best"])).sum()), decisions=int(dec.sum()),
                first=first_true(any_diff))


def confirm_table(per_ep: list[dict], names: list[str]) -> str:
    """Per ablation, over every episode's `compare_confirm` dicts (per_ep[e][name])."""
    head = ("| ablation | episodes | steps with a candidate | best differs | accept differs | exploit differs | "
            "OmniNav accept / exploit steps | α(N_obs) of its best there, median / p10 | N_obs median | "
            "VLM had scored it | episodes diverged | first divergence median | steps free to pursue | "
            "pursuit differs there | VERIFY steps | acceptance of the pursued candidate differs | "
            "episodes whose action differs | first such step median |")
    lines = [head, "|" + "---|" * head.count(" | ") + "---|"]
    for n in names:
        c = [e[n] for e in per_ep]
        s = lambda k: sum(x[k] for x in c)                   # noqa: E731
        al, no = np.concatenate([x["alpha"] for x in c]), np.concatenate([x["n_obs"] for x in c])
        f = np.asarray([x["first"] for x in c if x["first"] >= 0])
        fa = np.asarray([x["first_act"] for x in c if x["first_act"] >= 0])
        lines.append(f"| {n} | {len(c)} | {s('cand')} | {_frac(s('best_diff'), s('cand'))} | {s('accept_diff')} | "
                     f"{s('exploit_diff')} | {s('accept')} / {s('exploit')} | {_q(al, 0.5, 3)} / {_q(al, 0.1, 3)} | "
                     f"{_q(no, 0.5, 0)} | {_frac(s('vlm'), s('decisions'))} | {len(f)}/{len(c)} | {_q(f, 0.5, 0)} | "
                     f"{s('free')} | {s('act_go')} | {s('verify')} | {s('act_verify')} | {len(fa)}/{len(c)} | "
                     f"{_q(fa, 0.5, 0)} |")
    return "\n".join(lines)


def groups(tr: dict) -> dict:
    """DA-RPA groups over one episode's EXPLORE steps: steps, sums of placed instances and of groups, steps
    where every placed instance is its own group."""
    ex = np.asarray(tr["live"]) & (np.asarray(tr["mode"]) == policy.EXPLORE)
    n, g = np.asarray(tr["placed"])[ex], np.asarray(tr["groups"])[ex]
    return dict(steps=int(ex.sum()), placed=int(n.sum()), groups=int(g.sum()), alone=int((n == g).sum()))


def _q(x, q, digits: int = 2) -> str:
    return f"{np.quantile(x, q):.{digits}f}" if len(x) else "-"


def _frac(a, b) -> str:
    return f"{a / b:.3f} ({a}/{b})" if b else "-"


def table(per_ep: list[dict], names: list[str]) -> str:
    """Per ablation, over every episode's `compare` dicts (per_ep[e][name]): the fractions of EXPLORE steps
    and of re-decisions whose goal / argmax differ, distance and TV quantiles, first divergences."""
    head = ("| ablation | episodes | EXPLORE steps | re-decisions | goal differs (EXPLORE) | goal differs "
            "(re-decisions) | argmax differs (EXPLORE) | argmax differs (re-decisions) | distance m median / p90 "
            "| other region | posterior moved | TV median / p90 / mean |")
    lines = [head, "|" + "---|" * head.count(" | ") + "---|"]
    div = ["", "| ablation | episodes diverged | first divergence step median / p10 / p90 | argmax: diverged | "
           "first argmax divergence median |", "|---|---|---|---|---|"]
    for n in names:
        c = [e[n] for e in per_ep]
        s = lambda k: sum(x[k] for x in c)                   # noqa: E731
        cat = lambda k: np.concatenate([x[k] for x in c])    # noqa: E731
        d, tv = cat("dist"), cat("tv")
        lines.append(f"| {n} | {len(c)} | {s('explore')} | {s('redo')} | {_frac(s('diff'), s('explore'))} | "
                     f"{_frac(s('diff_redo'), s('redo'))} | {_frac(s('argdiff'), s('explore'))} | "
                     f"{_frac(s('argdiff_redo'), s('redo'))} | {_q(d, 0.5)} / {_q(d, 0.9)} | "
                     f"{_frac(s('other_region'), len(d))} | {_frac(s('moved'), s('explore'))} | "
                     f"{_q(tv, 0.5, 3)} / {_q(tv, 0.9, 3)} / {(f'{tv.mean():.3f}' if len(tv) else '-')} |")
        f = np.asarray([x["first"] for x in c if x["first"] >= 0])
        fa = np.asarray([x["first_arg"] for x in c if x["first_arg"] >= 0])
        div.append(f"| {n} | {len(f)}/{len(c)} | {_q(f, 0.5)} / {_q(f, 0.1)} / {_q(f, 0.9)} | {len(fa)}/{len(c)} | "
                   f"{_q(fa, 0.5)} |")
    return "\n".join(lines + div)


def age_line(per_ep: list[dict], names: list[str]) -> str:
    """The commit test reads no switch: the goal ages must agree on every EXPLORE step (a sanity count)."""
    return "goal-age mismatches (EXPLORE steps): " + ", ".join(
        f"{n} {sum(e[n]['age_mismatch'] for e in per_ep)}" for n in names)


def group_line(gs: list[dict]) -> str:
    s = lambda k: sum(g[k] for g in gs)                      # noqa: E731
    st = max(s("steps"), 1)
    return (f"DA-RPA groups (OmniNav's memory, EXPLORE steps): {s('placed') / st:.1f} placed instances and "
            f"{s('groups') / st:.1f} groups per step; every instance its own group on {_frac(s('alone'), s('steps'))} "
            "steps")


# ---------------------------------------------------------------- the run

PAIRS = (("base", "base"), ("end_mode", "mode"), ("goal", "goal"))     # (here, eval.viz.trace_rows)


def departure(tr: dict, a: int, cell_size: float) -> tuple[int, str | None]:
    """(step, kind): the first step where ablation `a`'s own rollout can depart from OmniNav's. "goal": the
    committed frontier goal differs (`compare`'s first); "act": in a trace with the confirmation's views,
    what the agent acts on differs first (`compare_confirm`'s first_act: the VLM / E-E ablations depart
    there, with the same frontier goals); (-1, None): neither, on the live steps."""
    f = compare(tr, a, cell_size)["first"]
    fa = compare_confirm(tr, a)["first_act"] if "best" in tr else -1
    if fa >= 0 and (f < 0 or fa < f):
        return fa, "act"
    return (f, "goal") if f >= 0 else (-1, None)


def agrees(tr: dict, ref: dict, a: int, cell_size: float) -> bool:
    """Whether the package's own traced row of ablation `a` (`ref`: base, mode, goal [T, ...]) is what the
    counterfactual predicts from OmniNav's trace `tr`: the same base poses up to and at the departure step
    (`departure`; all live steps if none), the same modes before it (and at it, for a goal departure), and
    at a goal departure its goal is the counterfactual's (an "act" departure's mode is the ablation's own)."""
    d, kind = departure(tr, a, cell_size)
    n = d + 1 if d >= 0 else int(np.sum(tr["live"]))
    m = d if kind == "act" else n
    same = np.array_equal(tr["base"][:n], ref["base"][:n]) and np.array_equal(tr["end_mode"][:m], ref["mode"][:m])
    return same and (kind != "goal" or np.array_equal(ref["goal"][d], tr["cell"][d, a + 1]))


def check_rows(config: dict, base, names: list[str], eps, trs: list[dict], cell_size: float, batch: int) -> list[str]:
    """OmniNav's traces here against the package's own traced rows (`eval.viz.trace_rows`; its mode is the
    mode after the subtask's bookkeeping, end_mode here), bit for bit, and each ablation's own row against
    the counterfactual (`agrees`). The rows are padded to `batch`, the row count the traces here ran at: on
    the CPU the same row traced in programs of 6 and 8 rows differed by ~2e-6 m in its base pose from step 1
    (measured), which then grows."""
    from omninav_jax.agent import methods
    from omninav_jax.eval import run as run_mod, viz

    exp = run_mod.build(config, variants=[("omninav", base)] + [(n, methods.get(n, base)) for n in names])
    m = 1 + len(names)
    rows = np.asarray([e * m + k for e in eps for k in range(m)])
    if len(rows) > batch:
        raise ValueError(f"--check: {len(eps)} episodes x {m} methods do not fit a batch of {batch} rows")
    _, ref = viz.trace_rows(exp, np.concatenate([rows, np.repeat(rows[-1:], batch - len(rows))]))
    row = lambda i: {k: ref[k][i] for k in ("base", "mode", "goal")}     # noqa: E731
    own = sum(all(np.array_equal(t[a], ref[b][j * m]) for a, b in PAIRS) for j, t in enumerate(trs))
    out = [f"check (eval.viz.trace_rows, {batch} rows, episodes {', '.join(map(str, eps))}): OmniNav's trace "
           f"identical (base, mode, goal) in {own}/{len(trs)}"]
    for k, n in enumerate(names):
        ok = sum(agrees(t, row(j * m + 1 + k), k, cell_size) for j, t in enumerate(trs))
        out.append(f"check: {n}'s own rollout = OmniNav's up to the predicted first divergence, with the "
                   f"counterfactual goal there, in {ok}/{len(trs)}")
    return out


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config")
    ap.add_argument("overrides", nargs="*", help="key=value config overrides")
    ap.add_argument("--episodes", default="0-23", help="episode ids: 0-23 or 1,4,9-12")
    ap.add_argument("--ablations", default=ABLATIONS, help="comma-separated agent.methods names (search switches)")
    ap.add_argument("--batch", type=int, default=8, help="episodes traced at once")
    ap.add_argument("--check", type=int, default=0, metavar="K",
                    help="also trace the first K episodes of OmniNav and each ablation (K x (1 + ablations) <= "
                         "batch rows) with eval.viz.trace_rows and compare (check_rows)")
    ap.add_argument("--save", default="", help="also save the compact traces (npz) to this file")
    ap.add_argument("--out", default="", help="also write the report to this file")
    return ap


def main(argv=None) -> int:
    import jax

    from omninav_jax.eval import config as cfg_mod, run as run_mod

    a = parser().parse_intermixed_args(argv)
    t0 = time.time()
    for path in (a.save, a.out):            # their folders exist before the traces run, not after
        if path:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
    config = cfg_mod.load(a.config, a.overrides)
    refuse_test(config)
    eps = parse_range(a.episodes)
    config["episodes"] = max(config["episodes"], int(eps.max()) + 1)   # episode i is the same for any count
    base = run_mod.base_params(config)
    names = [n for n in a.ablations.split(",") if n]
    alts = switches(base, names)
    exp = run_mod.build(config, variants=[("omninav", base)])         # row r = episode r
    cs = float(exp.rollout.config.memory.cell_size)
    per_ep, conf, gs, trs, log, saved = [], [], [], [], [], []
    for r, tr, succ, steps in traced(exp, eps, alts, a.batch):
        c = {n: compare(tr, k, cs) for k, n in enumerate(names)}
        per_ep.append(c)
        conf.append({n: compare_confirm(tr, k) for k, n in enumerate(names)})
        saved.append(tr)
        gs.append(groups(tr))
        if len(trs) < min(a.check, a.batch, len(eps)):
            trs.append(tr)
        line = (f"episode {r}: {'success' if succ else 'failure'}, {steps} steps; "
                + ", ".join(f"{n}: {c[n]['diff']} goal / {c[n]['argdiff']} argmax diffs, first {c[n]['first']}"
                            for n in names))
        log.append(line)
        print(f"{line} [{time.time() - t0:.0f} s]", flush=True)
    check = check_rows(config, base, names, eps[:len(trs)], trs, cs, a.batch) if trs else []
    report = [f"# counterfactual search steps: {config['name']}, episodes {a.episodes} (n = {len(eps)})",
              "command: python experiments/counterfactual.py " + " ".join(argv if argv is not None else sys.argv[1:]),
              f"date {datetime.date.today().isoformat()}; machine: CPU, 2 cores ({platform.processor() or 'cpu'}); "
              f"jax {jax.__version__}; lambda {float(base.search.lam)}, "
              f"commit_steps {float(base.search.commit_steps)}; "
              f"wall {time.time() - t0:.0f} s", "", table(per_ep, names), "", age_line(per_ep, names), group_line(gs),
              "", "confirmation (every live step with a candidate):", "", confirm_table(conf, names)]
    report += check
    report += ["", "per episode:"] + log
    text = "\n".join(report)
    print("\n" + text)
    if a.out:
        Path(a.out).write_text(text + "\n")
    if a.save:
        np.savez_compressed(a.save, episodes=eps, names=np.asarray(names),
                            **{k: np.stack([t[k] for t in saved]) for k in saved[0]})
    return 0


if __name__ == "__main__":
    sys.exit(main())
