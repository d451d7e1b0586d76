"""Plain NumPy / Python references for the interaction factor (paper Section MR), loop by loop.

Written independently of the kernels: each equation as printed, with explicit loops over points; the
arm's forward kinematics from the generated URDF's numbers (4x4 homogeneous matrices, roll-pitch-yaw);
OK-Robot's endpoint score as in its path planner; the recovery machine as if/else.
"""
from __future__ import annotations

import math

import numpy as np


# --- Eqs. outer_ellipsoid, inner_ellipsoid, reachability_shell --------------------------------------

def ellipsoid_distance(p, c, E):
    v = [p[i] - c[i] for i in range(3)]
    return sum(v[i] * E[i][j] * v[j] for i in range(3) for j in range(3))


def in_shell(p, shell):
    return ellipsoid_distance(p, shell["c_out"], shell["E_out"]) <= 1.0 and \
        ellipsoid_distance(p, shell["c_in"], shell["E_in"]) >= 1.0


# --- Eq. point_reachability, Eq. high_reachability ------------------------------------------------

def psi(valid_per_hypothesis, n_ik):
    """ψ(p) = N_valid(p) / N_IK from a [positions][N_IK] table of booleans."""
    out = []
    for row in valid_per_hypothesis:
        n_valid = 0
        for v in row:
            if v:
                n_valid += 1
        out.append(n_valid / n_ik)
    return np.array(out)


def high_reachability(points, psis, psi_th):
    return [p for p, s in zip(points, psis) if s >= psi_th]


# --- Base frame and the energy (Eqs. base_objective … chassis) -------------------------------------

def to_base(x, p):
    c, s = math.cos(x[2]), math.sin(x[2])
    dx, dy, dz = p[0] - x[0], p[1] - x[1], p[2]
    return (c * dx + s * dy, -s * dx + c * dy, dz)


def relu(v):
    return v if v > 0 else 0.0


def sigmoid(v):
    return 1.0 / (1.0 + math.exp(-v)) if v >= 0 else math.exp(v) / (1.0 + math.exp(v))


def softplus(v):
    return max(v, 0.0) + math.log1p(math.exp(-abs(v)))


def j_align(x, target):
    d = (target[0] - x[0], target[1] - x[1])
    n = math.hypot(*d)
    if n == 0.0:
        return 0.0                          # undefined direction: no penalty (documented in the kernel)
    d_base = (math.cos(x[2]), math.sin(x[2]))
    return 1.0 - (d_base[0] * d[0] + d_base[1] * d[1]) / n


def j_target(x, target, shell):
    pt = to_base(x, target)
    do = ellipsoid_distance(pt, shell["c_out"], shell["E_out"])
    di = ellipsoid_distance(pt, shell["c_in"], shell["E_in"])
    return relu(do - 1.0) ** 2 + relu(1.0 - di) ** 2


def j_shell(x, obstacles, valid, shell):
    total, n = 0.0, 0
    for p, v in zip(obstacles, valid):
        if not v:
            continue
        pt = to_base(x, p)
        do = ellipsoid_distance(pt, shell["c_out"], shell["E_out"])
        di = ellipsoid_distance(pt, shell["c_in"], shell["E_in"])
        total += relu(1.0 - do) * sigmoid(di - 1.0)
        n += 1
    return total / n if n else 0.0


def j_collision(x, obstacles, valid, r_b, delta_safe):
    total, n = 0.0, 0
    for p, v in zip(obstacles, valid):
        if not v:
            continue
        pt = to_base(x, p)
        total += softplus((r_b + delta_safe) - math.hypot(pt[0], pt[1]))
        n += 1
    return total / n if n else 0.0


def energy_terms(x, target, obstacles, valid, shell, p):
    ja = j_align(x, target)
    jt = j_target(x, target, shell)
    js = j_shell(x, obstacles, valid, shell)
    jr = jt + p["lambda_shell"] * js
    jc = j_collision(x, obstacles, valid, p["r_b"], p["delta_safe"])
    w = p["w_align"] + p["w_reach"] + p["w_collision"]
    wa, wr, wc = p["w_align"] / w, p["w_reach"] / w, p["w_collision"] / w
    return dict(align=ja, target=jt, shell=js, reach=jr, collision=jc, total=wa * ja + wr * jr + wc * jc)


# --- Arm forward kinematics from a URDF (origin xyz + rpy, revolute axis) ------------------------

def rpy_matrix(r, p, y):
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def axis_angle_matrix(axis, a):
    x, y, z = np.asarray(axis, float) / np.linalg.norm(axis)
    c, s, C = math.cos(a), math.sin(a), 1 - math.cos(a)
    return np.array([[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
                     [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
                     [z * x * C - y * s, z * y * C + x * s, c + z * z * C]])


def urdf_fk(joints, ee_origin, q):
    """joints: list of (xyz, rpy, axis); ee_origin: (xyz, rpy). Returns the EE 4x4 transform."""
    T = np.eye(4)
    for (xyz, rpy, axis), qi in zip(joints, q):
        o = np.eye(4)
        o[:3, :3], o[:3, 3] = rpy_matrix(*rpy), xyz
        r = np.eye(4)
        r[:3, :3] = axis_angle_matrix(axis, qi)
        T = T @ o @ r
    o = np.eye(4)
    o[:3, :3], o[:3, 3] = rpy_matrix(*ee_origin[1]), ee_origin[0]
    return T @ o


def segment_distance_bruteforce(a0, a1, b0, b1, n=2001):
    """Segment distance by dense sampling of one segment and exact point-segment distance to the other."""
    a0, a1, b0, b1 = (np.asarray(v, float) for v in (a0, a1, b0, b1))
    best = math.inf
    d = b1 - b0
    dd = float(d @ d)
    for s in np.linspace(0.0, 1.0, n):
        p = a0 + s * (a1 - a0)
        t = 0.0 if dd == 0 else min(max(float((p - b0) @ d) / dd, 0.0), 1.0)
        best = min(best, float(np.linalg.norm(p - (b0 + t * d))))
    return best


# --- OK-Robot's endpoint (ok-robot-navigation/a_star: get_end_xy, compute_s1/s2/s3) ---------------

def okrobot_endpoint(occupied, navigable, origin, cell, obj_xy, ideal=0.4, w_close=8.0, w_obs=8.0, avoid=1):
    nx, ny = occupied.shape
    o = (math.floor((obj_xy[0] - origin[0]) / cell), math.floor((obj_xy[1] - origin[1]) / cell))
    k = ideal / cell

    def occ(i, j):
        return True if (i < 0 or j < 0 or i >= nx or j >= ny) else bool(occupied[i, j])

    best, best_cell = math.inf, None
    for i in range(nx):
        for j in range(ny):
            if not navigable[i, j] or occupied[i, j]:
                continue
            d = math.hypot(i - o[0], j - o[1])
            s1 = d
            s2 = w_close * (k - min(d, k))
            s3 = 0.0
            for di in range(-avoid, avoid + 1):
                for dj in range(-avoid, avoid + 1):
                    if occ(i + di, j + dj):
                        s3 = max(s3, w_obs / max(math.hypot(di, dj), 1.0))
            s = s1 + s2 + s3
            if s < best:
                best, best_cell = s, (i, j)
    if best_cell is None:
        return None
    x = origin[0] + (best_cell[0] + 0.5) * cell
    y = origin[1] + (best_cell[1] + 0.5) * cell
    return (x, y, math.atan2(obj_xy[1] - y, obj_xy[0] - x)), best


# --- The recovery machine, as if/else --------------------------------------------------------------

PICK, PLACE, DONE, FAILED = 0, 1, 2, 3
OK, MANIP_FAIL, REACH_FAIL, TASK_FAIL = 0, 1, 2, 3
CONTINUE, RETRY_MANIP, REOPT_BASE, REPLAN_TASK, TERMINATE, IDLE = 0, 1, 2, 3, 4, 5


def recovery_run(events, feasible, candidates, p):
    """Run a sequence of events; returns the list of actions and the final state dict."""
    s = dict(phase=PICK, manip=0, reach=0, task=0, anomalies=0, pending=0, resolved=0)
    actions = []
    for ev, feas, cand in zip(events, feasible, candidates):
        if s["phase"] in (DONE, FAILED):
            actions.append(IDLE)
            continue
        if ev not in (OK, MANIP_FAIL, REACH_FAIL):
            ev = TASK_FAIL
        if ev == OK:
            s["phase"] = min(s["phase"] + 1, DONE)
            s["manip"] = s["reach"] = s["task"] = 0
            s["resolved"] += s["pending"]
            s["pending"] = 0
            actions.append(CONTINUE)
            continue
        s["anomalies"] += 1
        s["pending"] += 1
        level = {MANIP_FAIL: 0, REACH_FAIL: 1, TASK_FAIL: 2}[ev]
        if level == 0:
            if p["recovery"] and s["manip"] < p["manip_retries"]:
                s["manip"] += 1
                actions.append(RETRY_MANIP)
                continue
            level = 1
        if level == 1:
            if p["recovery"] and s["reach"] < p["reach_retries"] and feas:
                s["reach"] += 1
                s["manip"] = 0
                actions.append(REOPT_BASE)
                continue
            level = 2
        if p["recovery"] and s["task"] < p["task_retries"] and cand:
            s["task"] += 1
            s["manip"] = s["reach"] = 0
            actions.append(REPLAN_TASK)
            continue
        s["phase"] = FAILED
        s["pending"] = 0
        actions.append(TERMINATE)
    return actions, s


def dls_ik(model, data, site, qpos_index, dof_index, lower, upper, p_goal, r_goal, q0, iters, damping,
           rot_weight, max_step, symmetric):
    """Damped least squares IK by MuJoCo's own FK and site Jacobian: e = [p* − p; w·½ Σ_k r_k × r*_k]
    (r_k the columns; with `symmetric`, r* is the goal or its half turn about the EE x axis, whichever has
    the larger tr(r* rᵀ)), J = [J_p; w·J_r], Δq = Jᵀ(JJᵀ + λ²I)⁻¹e scaled to max |Δq| ≤ max_step, then
    clipped to the joint limits."""
    import mujoco

    q = np.asarray(q0, float).copy()
    flip = r_goal @ np.diag([1.0, -1.0, -1.0])
    for _ in range(iters):
        data.qpos[:] = 0
        data.qpos[qpos_index] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        p, r = data.site_xpos[site].copy(), data.site_xmat[site].reshape(3, 3).copy()
        jp, jr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        mujoco.mj_jacSite(model, data, jp, jr, site)
        rg = flip if symmetric and np.trace(flip @ r.T) > np.trace(r_goal @ r.T) else r_goal
        e_r = 0.5 * sum(np.cross(r[:, k], rg[:, k]) for k in range(3))
        J = np.concatenate([jp[:, dof_index], rot_weight * jr[:, dof_index]])
        e = np.concatenate([p_goal - p, rot_weight * e_r])
        dq = J.T @ np.linalg.solve(J @ J.T + damping ** 2 * np.eye(6), e)
        dq = dq * min(1.0, max_step / (np.abs(dq).max() + 1e-12))
        q = np.clip(q + dq, lower, upper)
    return q
