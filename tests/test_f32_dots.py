"""Every float dot product of our programs is traced at full float32 precision (`xla.matmul`, `xla.einsum`,
and `xla.f32_dots` around MJX). On recent NVIDIA GPUs a dot product left at JAX's default precision runs
in TF32 (measured on an H100: the base-pose energy 2.8e-4 off its float64 reference); the CPU computes
float32 either way, so what the suite can hold is the traced program: no float `dot_general` in the
jaxpr of the closed loop (navigation and manipulation), of the world alone, or of the kernels a planner
imports may carry the default precision. A precision stated by the code's author stands (MJX's convex
collision states HIGH for its support-point products). Tracing only, no compile."""
import copy

import jax
import jax.numpy as jnp
import numpy as np
from jax.extend import core as jcore

from mujoco import mjx

from omninav_jax.agent import methods
from omninav_jax.eval import config as cfg_mod
from omninav_jax.eval import run as run_mod
from omninav_jax.interact import base_pose, ik, robot, self_collision, shell_store
from omninav_jax.interact.params import InteractConfig, InteractParams
from omninav_jax.sim import camera
from omninav_jax.sim import perception as per
from omninav_jax.xla import einsum, f32_dots, matmul
from stand_ins import TINY_CONFIG, fake_encode, tiny_pickplace

def _default(precision) -> bool:
    return precision is None or jax.lax.Precision.DEFAULT in tuple(precision)


def loose_dots(closed) -> list[str]:
    """Where (file:line of the innermost frame outside JAX) each float dot_general of a jaxpr, nested
    jaxprs included, was traced at the default precision."""
    out = []

    def walk(j):
        for eq in j.eqns:
            if (eq.primitive.name == "dot_general" and jnp.issubdtype(eq.invars[0].aval.dtype, jnp.floating)
                    and _default(eq.params["precision"])):
                frames = [f for f in eq.source_info.traceback.frames if "/jax/" not in f.file_name]
                out.append(f"{frames[0].file_name}:{frames[0].line_num}" if frames else "?")
            for v in eq.params.values():
                for sub in v if isinstance(v, (list, tuple)) else [v]:
                    if isinstance(sub, jcore.ClosedJaxpr):
                        walk(sub.jaxpr)
                    elif isinstance(sub, jcore.Jaxpr):
                        walk(sub)

    walk(closed.jaxpr)
    return out


def _one(tree):
    return jax.tree.map(lambda x: x[0], tree)


def test_the_check_sees_default_precision_dots_and_the_helpers_pass_it():
    a = jnp.ones((3, 3))
    assert len(loose_dots(jax.make_jaxpr(lambda x: (x @ x, jnp.einsum("ij,j->i", x, x[0])))(a))) == 2
    assert loose_dots(jax.make_jaxpr(lambda x: (matmul(x, x), einsum("ij,j->i", x, x[0])))(a)) == []
    assert loose_dots(jax.make_jaxpr(f32_dots(lambda x: x @ x))(a)) == []
    # gradients keep the precision of the dot they transpose
    assert loose_dots(jax.make_jaxpr(jax.grad(lambda x: jnp.sum(matmul(x, x))))(a)) == []
    np.testing.assert_array_equal(np.asarray(matmul(a, 2 * a)), np.asarray(a @ (2 * a)))


def test_the_navigation_closed_loop_step(tmp_path, monkeypatch):
    monkeypatch.setattr(run_mod, "caption_table", lambda: per.CaptionTable.build(fake_encode))
    cfg = cfg_mod.validate(dict(copy.deepcopy(TINY_CONFIG), out=str(tmp_path / "x")))
    exp, _ = run_mod._program(cfg, cfg["chunk_size"])
    ep, params, keys, _, _ = exp.rows(np.arange(1))
    ro = exp.rollout
    slot = jax.eval_shape(ro.start, _one(ep), _one(params), keys[0])
    assert loose_dots(jax.make_jaxpr(ro.start)(_one(ep), _one(params), keys[0])) == []
    assert loose_dots(jax.make_jaxpr(ro.step)(slot, _one(ep), _one(params))) == []


def test_the_manipulation_closed_loop_step():
    """The pick-and-place agent: the skill's endpoint PSO, IK and recovery inside the step."""
    ro, ep = tiny_pickplace()
    p, k = methods.get("omninav"), jax.random.PRNGKey(0)
    slot = jax.eval_shape(ro.start, ep, p, k)
    assert loose_dots(jax.make_jaxpr(ro.step)(slot, ep, p)) == []


def test_the_kernels_a_planner_imports():
    chain, shell = robot.chain_for(), shell_store.get_shell()
    obs = jnp.zeros((8, 3))
    opt = lambda t: base_pose.optimize(jax.random.PRNGKey(0), t, obs, jnp.ones(8, bool), shell, InteractParams(),
                                       InteractConfig(particles=8, iters_coarse=2, iters_fine=2, polish_steps=2))
    assert loose_dots(jax.make_jaxpr(opt)(jnp.ones(3))) == []
    q = jnp.zeros(6)
    assert loose_dots(jax.make_jaxpr(lambda x: self_collision.self_collision_distance(chain, x))(q)) == []
    assert loose_dots(jax.make_jaxpr(lambda x: robot.jacobian(chain, x))(q)) == []
    p, r = robot.ee_pose(chain, q)
    assert loose_dots(jax.make_jaxpr(lambda a, b: ik.solve_ik(chain, a, b, jnp.zeros((1, 6)), iters=2))(
        p[None], r[None])) == []
    m = robot.load_model()
    mx = mjx.put_model(m)
    assert loose_dots(jax.make_jaxpr(lambda x: robot.mjx_site_jacobian(mx, x, 0, 1))(jnp.zeros(m.nq))) == []
    d = mjx.make_data(mx)
    pose = camera.Pose(rot=jnp.eye(3), trans=jnp.zeros(3))
    assert loose_dots(jax.make_jaxpr(lambda dd: camera.cast(mx, dd, pose, camera.head_camera(4, 3)))(d)) == []
