"""IK, self-collision, ψ, the dual-ellipsoid fit, the shell file and its CLI, against references and invariants."""
import dataclasses
import json

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from hypothesis import example, given, strategies as st

from omninav_jax.interact import ik, reachability as R, robot, self_collision, shell_cli, shell_fit, shell_store
from omninav_jax.interact.shell import Shell, d_in, d_out, in_shell
from reference import interact as ref

M = robot.load_model()
CHAIN = robot.ArmChain.from_model(M)
TINY = R.ShellConfig(grid_lo=(-0.6, -0.6, 0.0), grid_hi=(0.8, 0.6, 1.2), grid_step=0.2, n_ik=4, seeds=2,
                     ik_iters=20, chunk=1024, fit_steps=100)
_seg = jax.jit(self_collision.segment_distance)
_clear = jax.jit(jax.vmap(lambda q: self_collision.self_collision_distance(CHAIN, q)))


def test_orientation_set_is_a_set_of_rotations():
    rots = R.orientation_set(20)
    assert rots.shape == (20, 3, 3)
    np.testing.assert_allclose(np.einsum("nji,njk->nik", rots, rots), np.broadcast_to(np.eye(3), (20, 3, 3)), atol=1e-5)
    np.testing.assert_allclose(np.linalg.det(rots), 1.0, atol=1e-5)
    np.testing.assert_allclose(rots[:, 2, 1], 0.0, atol=1e-6)        # finger axis horizontal
    a = rots[:, :, 0]
    # Near-uniform on the sphere: the mean approach direction is near 0, and no two coincide.
    assert np.linalg.norm(a.mean(0)) < 0.1
    dots = a @ a.T - 2 * np.eye(20)
    assert dots.max() < 0.95


pt = st.tuples(*[st.floats(-1, 1, width=32)] * 3)


@given(pt, pt, pt, pt)
@example((0.0, 0.2715745270252228, 0.0), (0.7152, 0.0, 0.0078125),          # touching, 0.6 deg apart:
         (0.0, 0.2715745270252228, 0.0078125), (0.7152, 0.0, 0.0078125))    # 18 um off in the a e - b^2 form
def test_segment_distance_matches_bruteforce(a0, a1, b0, b1):
    got = float(_seg(*(jnp.asarray(v, jnp.float32) for v in (a0, a1, b0, b1))))
    want = ref.segment_distance_bruteforce(a0, a1, b0, b1)
    # The reference samples one segment: it may overshoot the true minimum by ≤ half a sample step.
    step = np.linalg.norm(np.subtract(a1, a0)) / 2000
    assert want - step - 1e-5 <= got <= want + 1e-5


def test_self_collision_detects_folding_into_the_base():
    d = mujoco.MjData(M)
    # Arm stretched straight up (joint 2 at π/2 lifts link 2; joint 3 extends link 3): clear.
    up = jnp.asarray([[0.0, 1.5708, 1.5708 * 2 * 0.999, 0.0, 0.0, 0.0]], jnp.float32)
    # Shoulder pitched fully forward with the elbow folded (joint 3 = 0): the wrist folds back onto the
    # arm's own mount and turntable (capsule overlap about 5 cm).
    down = jnp.asarray([[0.0, 3.14, 0.0, 0.0, 0.0, 0.0]], jnp.float32)
    c_up, c_down = np.asarray(_clear(jnp.concatenate([up, down])))
    assert c_up > 0.0
    assert c_down < -0.03
    # The check is consistent with MuJoCo's geometry: the stretched arm's EE is high above the trunk.
    d.qpos[:] = 0
    d.qpos[robot.arm_qpos_index(M)] = np.asarray(up[0])
    mujoco.mj_forward(M, d)
    assert d.site_xpos[M.site("ee").id][2] > 0.6


def test_ik_reaches_random_reachable_poses():
    """Random collision-free configurations give reachable poses; IK (12 restarts) must reach ≥ 90%
    of them, and every pose it calls solved is within 1 mm / 0.01 rad by MuJoCo's own FK."""
    rng = np.random.default_rng(0)
    q = rng.uniform(np.asarray(CHAIN.lower), np.asarray(CHAIN.upper), (400, 6)).astype(np.float32)
    q = q[np.asarray(_clear(jnp.asarray(q))) > 0][:128]
    assert len(q) == 128
    p, r = jax.vmap(lambda x: robot.ee_pose(CHAIN, x))(jnp.asarray(q))
    go = jax.jit(lambda p, r, q0: ik.solve_ik(CHAIN, p, r, q0, 40, 0.005, 0.3, 1.0))
    solved = np.zeros(len(q), bool)
    sol = np.zeros_like(q)
    for k in range(12):
        q0 = ik.seed_configs(CHAIN, jax.random.PRNGKey(k), p, jnp.int32(k))
        qs, pe, re_ = go(p, r, q0)
        ok = (np.asarray(pe) <= 1e-3) & (np.asarray(re_) <= 0.01) & ~solved
        sol[ok] = np.asarray(qs)[ok]
        solved |= ok
    assert solved.mean() >= 0.9, solved.mean()
    d = mujoco.MjData(M)
    site = M.site("ee").id
    for k in np.nonzero(solved)[0]:
        assert np.all(sol[k] >= np.asarray(CHAIN.lower) - 1e-6) and np.all(sol[k] <= np.asarray(CHAIN.upper) + 1e-6)
        d.qpos[:] = 0
        d.qpos[robot.arm_qpos_index(M)] = sol[k]
        mujoco.mj_kinematics(M, d)
        assert np.linalg.norm(d.site_xpos[site] - np.asarray(p[k])) <= 1e-3 + 1e-6
        rr = d.site_xmat[site].reshape(3, 3) @ np.asarray(r[k]).T
        assert np.arccos(np.clip((np.trace(rr) - 1) / 2, -1, 1)) <= 0.01 + 1e-4


def test_unreachable_hypotheses_are_never_valid():
    far = jnp.asarray([[3.0, 0.0, 0.5]] * 4, jnp.float32)
    rots = jnp.asarray(R.orientation_set(4))
    q0 = ik.seed_configs(CHAIN, jax.random.PRNGKey(0), far, jnp.int32(0))
    _, valid, pe, _, _ = R.check_hypotheses(CHAIN, far, rots, q0, TINY)
    assert not np.any(np.asarray(valid)) and np.all(np.asarray(pe) > 1.0)


@pytest.fixture(scope="module")
def tiny_shell(tmp_path_factory):
    out = tmp_path_factory.mktemp("shells")
    shell, info, path = shell_store.build_shell(TINY, out)
    return shell, info, path


def test_psi_and_w_match_the_reference(tiny_shell):
    """ψ from the build equals N_valid / N_IK recomputed hypothesis by hypothesis, and W = {ψ ≥ ψ_th}."""
    shell, info, path = tiny_shell
    s2, extra = shell_store.load_shell(path, expect_key=shell_store.shell_key(TINY))
    sc = R.reachability_scores(TINY, CHAIN)
    np.testing.assert_array_equal(sc["psi"], extra["psi"])     # deterministic (fixed seeds)
    table = [[i < n for i in range(TINY.n_ik)] for n in sc["n_valid"]]
    np.testing.assert_allclose(ref.psi(table, TINY.n_ik), sc["psi"], atol=1e-7)
    assert 0 < sc["psi"].max() <= 1 and sc["psi"].min() == 0
    w_ref = ref.high_reachability(list(map(tuple, sc["points"])), sc["psi"], TINY.psi_th)
    assert len(w_ref) == info["n_w"] == int((sc["psi"] >= TINY.psi_th).sum())
    # Points with no hypothesis that may_reach keeps were never given to IK and have ψ = 0.
    assert np.all(sc["psi"][~sc["candidate"]] == 0)


def test_may_reach_keeps_every_attainable_pose():
    """The pruning bound is necessary, never sufficient: the EE pose of any joint configuration passes,
    and so does its half-turn twin when the gripper is symmetric; poses far outside the arm fail."""
    rng = np.random.default_rng(3)
    q = rng.uniform(np.asarray(CHAIN.lower), np.asarray(CHAIN.upper), (500, 6)).astype(np.float32)
    p, r = jax.vmap(lambda x: robot.ee_pose(CHAIN, x))(jnp.asarray(q))
    p, r = np.asarray(p), np.asarray(r)
    assert np.all(np.diagonal(R.may_reach(CHAIN, p, r)))
    assert np.all(np.diagonal(R.may_reach(CHAIN, p, r @ ik.HALF_TURN, symmetric=True)))
    far = p + np.array([0.0, 0.0, 3.0])
    assert not np.any(R.may_reach(CHAIN, far, r, symmetric=True))


def test_shell_file_round_trip_and_metrics(tiny_shell):
    shell, info, path = tiny_shell
    assert path.name == f"shell-{shell_store.shell_key(TINY)[:16]}.npz"
    s2, extra = shell_store.load_shell(path, expect_key=shell_store.shell_key(TINY))
    for f in ("c_out", "E_out", "c_in", "E_in"):
        np.testing.assert_array_equal(np.asarray(getattr(shell, f)), np.asarray(getattr(s2, f)))
    assert extra["meta"]["model_sha256"] == robot.model_hash()
    m = shell_fit.shell_metrics(s2, extra["points"], extra["psi"] >= TINY.psi_th)
    assert m["precision"] == pytest.approx(info["precision"]) and m["recall"] == pytest.approx(info["recall"])
    # The reference membership test agrees with the kernel on every sample.
    sd = {k: np.asarray(getattr(s2, k), np.float64).tolist() for k in ("c_out", "E_out", "c_in", "E_in")}
    h = np.asarray(in_shell(s2, jnp.asarray(extra["points"])))
    d_o = np.asarray(d_out(s2, jnp.asarray(extra["points"])))
    d_i = np.asarray(d_in(s2, jnp.asarray(extra["points"])))
    near = (np.abs(d_o - 1) < 1e-4) | (np.abs(d_i - 1) < 1e-4)
    want = np.array([ref.in_shell(p, sd) for p in extra["points"].astype(np.float64)])
    assert np.array_equal(h[~near], want[~near])
    # A different model or setting is a different key; a stale file is refused by name.
    assert shell_store.shell_key(dataclasses.replace(TINY, n_ik=5)) != shell_store.shell_key(TINY)
    with pytest.raises(shell_store.ShellFileError, match=path.name):
        shell_store.load_shell(path, expect_key="0" * 64)
    # get_shell reads the cached file instead of rebuilding.
    s3 = shell_store.get_shell(TINY, path.parent)
    np.testing.assert_array_equal(np.asarray(s3.E_out), np.asarray(shell.E_out))


def test_bad_shell_files_are_clear_errors(tiny_shell, tmp_path):
    _, _, path = tiny_shell
    raw = path.read_bytes()
    trunc = tmp_path / "trunc.npz"
    trunc.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(shell_store.ShellFileError, match="trunc.npz"):
        shell_store.load_shell(trunc)
    with pytest.raises(shell_store.ShellFileError, match="no such shell file"):
        shell_store.load_shell(tmp_path / "missing.npz")
    with np.load(path, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files}
    bad = dict(data, E_out=-np.eye(3, dtype=np.float32))
    np.savez(tmp_path / "neg.npz", **bad)
    with pytest.raises(shell_store.ShellFileError, match="'E_out' is not symmetric positive definite"):
        shell_store.load_shell(tmp_path / "neg.npz")
    nof = {k: v for k, v in data.items() if k != "c_in"}
    np.savez(tmp_path / "nofield.npz", **nof)
    with pytest.raises(shell_store.ShellFileError, match="'c_in' missing"):
        shell_store.load_shell(tmp_path / "nofield.npz")
    meta = json.loads(str(data["meta"]))
    meta["format_version"] = 99
    np.savez(tmp_path / "ver.npz", **dict(data, meta=np.array(json.dumps(meta))))
    with pytest.raises(shell_store.ShellFileError, match="format_version"):
        shell_store.load_shell(tmp_path / "ver.npz")
    np.savez(tmp_path / "nan.npz", **dict(data, c_out=np.array([np.nan, 0, 0], np.float32)))
    with pytest.raises(shell_store.ShellFileError, match="'c_out' has non-finite"):
        shell_store.load_shell(tmp_path / "nan.npz")


def test_fit_recovers_a_known_shell():
    """Samples labelled by a known dual-ellipsoid shell: the fit reproduces it (high precision and recall)."""
    g = np.stack(np.meshgrid(*[np.linspace(-1, 1, 21)] * 3, indexing="ij"), -1).reshape(-1, 3)
    true = Shell(c_out=jnp.array([0.1, 0.0, 0.1]), E_out=jnp.diag(jnp.array([1 / 0.8**2, 1 / 0.7**2, 1 / 0.6**2])),
                   c_in=jnp.array([0.0, 0.0, -0.1]), E_in=jnp.diag(jnp.array([1 / 0.35**2, 1 / 0.3**2, 1 / 0.4**2])))
    y = np.asarray(in_shell(true, jnp.asarray(g, jnp.float32)))
    shell, met = shell_fit.fit_shell(g, y)
    assert met["precision"] > 0.95 and met["recall"] > 0.95, met
    with pytest.raises(ValueError, match="W has 0 samples"):
        shell_fit.fit_shell(g, np.zeros(len(g), bool))


def test_config_validation():
    with pytest.raises(ValueError, match="psi_th"):
        R.ShellConfig(psi_th=0.0)
    with pytest.raises(ValueError, match="grid_hi"):
        R.ShellConfig(grid_lo=(0, 0, 0), grid_hi=(0, 1, 1))


def test_cli_builds_a_shell(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(shell_cli, "DEFAULT_CONFIG", TINY)
    assert shell_cli.main(["build", "--out", str(tmp_path), "--grid-step", "0.2"]) == 0
    out = capsys.readouterr()
    assert "precision" in out.out and "IK restart" in out.err
    assert list(tmp_path.glob("shell-*.npz")) and list(tmp_path.glob("shell-*.png"))


def test_the_default_shell_is_shipped_and_every_machine_loads_it(tmp_path):
    """get_shell() of the default model and settings reads the file shipped beside the MJCF (a shell built per
    machine differs per machine: shell_store's docstring), builds nothing and writes nothing to the cache;
    the file is this MJCF's (key and model hash), a good fit, and in the package data."""
    import fnmatch
    import tomllib

    cfg = R.ShellConfig()
    shipped = shell_store.shell_path(cfg, shell_store.PACKAGED_DIR)
    assert shipped.is_file(), ("rebuild it: XLA_FLAGS=--xla_backend_optimization_level=0 omninav shell build "
                               f"--out {shell_store.PACKAGED_DIR} --no-plot")
    s1, extra = shell_store.load_shell(shipped, expect_key=shell_store.shell_key(cfg))
    assert extra["meta"]["model_sha256"] == robot.model_hash()
    assert extra["meta"]["info"]["precision"] > 0.85 and extra["meta"]["info"]["recall"] > 0.95
    s2 = shell_store.get_shell(cfg, tmp_path / "cache")
    for f in ("c_out", "E_out", "c_in", "E_in"):
        np.testing.assert_array_equal(np.asarray(getattr(s2, f)), np.asarray(getattr(s1, f)))
    assert not (tmp_path / "cache").exists()
    data = tomllib.loads((shell_store.PACKAGED_DIR.parents[1] / "pyproject.toml").read_text())
    patterns = data["tool"]["setuptools"]["package-data"]["omninav_jax.robot"]
    assert any(fnmatch.fnmatch(shipped.name, p) for p in patterns), patterns


def test_the_shipped_shell_is_what_the_code_builds(tmp_path):
    """The key does not hash the build code: a fresh build of the default settings (the suite's XLA flags)
    must still give the shipped file's W and, to the spread between XLA settings (third digit), its
    ellipsoids, else a change to IK, ψ or the fit left the shipped file stale."""
    cfg = R.ShellConfig()
    s1, extra = shell_store.load_shell(shell_store.shell_path(cfg, shell_store.PACKAGED_DIR))
    s2, info, path = shell_store.build_shell(cfg, tmp_path)
    _, fresh = shell_store.load_shell(path)
    w1, w2 = extra["psi"] >= cfg.psi_th, fresh["psi"] >= cfg.psi_th
    assert np.mean(w1 != w2) <= 0.005, int((w1 != w2).sum())
    for f in ("c_out", "E_out", "c_in", "E_in"):
        a, b = np.asarray(getattr(s1, f)), np.asarray(getattr(s2, f))
        assert np.linalg.norm(a - b) <= 2e-2 * np.linalg.norm(a), (f, a, b)
    assert info["recall"] == pytest.approx(extra["meta"]["info"]["recall"], abs=0.02)
