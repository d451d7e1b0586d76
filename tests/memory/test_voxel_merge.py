"""The sparse voxel map's insertion merge, removal compaction and per-detection unique voxels, against
NumPy (np.unique, a sorted dict merge) on random maps (hypothesis), for both ways of keeping the map
sorted (MemoryConfig.voxel_merge: a sort, or searchsorted merges and cumsum compaction)."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from omninav_jax.memory import instances
from omninav_jax.memory.instances import EMPTY_KEY, VoxelMap
from omninav_jax.memory.params import MemoryConfig
from reference.instances import add_slot_weight

CFG = MemoryConfig(max_instances=6, max_voxels=64, voxel_slots=3, world_origin=(-1.0, -1.0, 0.0),
                   world_extent=(2.0, 2.0, 1.0), voxel_size=0.25)
V, L, M = 64, 3, 24


def _map(rng, n_occ):
    keys = np.sort(rng.choice(500, n_occ, replace=False)).astype(np.int32)
    ids = np.full((V, L), -1, np.int32)
    w = np.zeros((V, L), np.float32)
    ids[:n_occ, 0] = rng.integers(0, 6, n_occ)
    w[:n_occ, 0] = rng.integers(1, 5, n_occ)
    k = np.full(V, np.iinfo(np.int32).max, np.int32)
    k[:n_occ] = keys
    return VoxelMap(keys=jnp.asarray(k), ids=jnp.asarray(ids), weight=jnp.asarray(w))


MODES = ("sort", "scatter")
CFGS = {m: dataclasses.replace(CFG, voxel_merge=m) for m in MODES}


def _add_one(vox, ukeys, gamma, scatter):
    """A frame whose points fall in the distinct voxels `ukeys` (EMPTY_KEY padding), all in one detection."""
    fv = instances.frame_voxels(vox, ukeys)
    cu, _ = instances.detection_voxels(fv, ukeys != EMPTY_KEY)
    fv, newly, overflow = instances._add_to_frame(fv, cu, cu < ukeys.shape[0], gamma, V - vox.occupied.sum())
    return instances.write_back(vox, fv, scatter), overflow


def _unique(pts, mask):
    keys, inside = instances.voxel_keys(pts, CFG)
    fv = instances.frame_voxels(instances.init(CFG).voxels, jnp.where(inside, keys, EMPTY_KEY))
    cu, first = instances.detection_voxels(fv, mask)
    return jnp.where(cu < M, fv.keys[jnp.clip(cu, 0, M - 1)], EMPTY_KEY), cu < M, pts[first]


_add = {m: jax.jit(lambda v, k, g, m=m: _add_one(v, k, g, m == "scatter")) for m in MODES}
_uniq = jax.jit(_unique)
_rm = {m: jax.jit(lambda om, died, c=CFGS[m]: instances.remove(om, died, c)) for m in MODES}


def test_auto_merge_is_sort_on_the_cpu():
    assert jax.default_backend() == "cpu" and not CFG.merge_by_scatter and CFGS["scatter"].merge_by_scatter
    with pytest.raises(ValueError, match="voxel_merge"):
        dataclasses.replace(CFG, voxel_merge="bubble")


@pytest.mark.parametrize("mode", MODES)
@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(0, V), st.integers(0, M))
def test_add_merges_like_a_sorted_dict(mode, seed, n_occ, n_new):
    rng = np.random.default_rng(seed)
    vox = _map(rng, n_occ)
    new = np.unique(rng.choice(600, n_new, replace=False)).astype(np.int32) if n_new else np.zeros(0, np.int32)
    ukeys = np.full(M, np.iinfo(np.int32).max, np.int32)
    ukeys[:len(new)] = new
    out, overflow = _add[mode](vox, jnp.asarray(ukeys), jnp.int32(2))
    # reference: a dict key -> {id: weight}; new keys inserted in ascending order while rows are free
    ref = {int(k): {int(i): float(x) for i, x in zip(ids, w) if i >= 0}
           for k, ids, w in zip(np.asarray(vox.keys)[:n_occ], np.asarray(vox.ids), np.asarray(vox.weight))}
    free, dropped = V - n_occ, False
    for k in new:
        k = int(k)
        if k in ref:
            ref[k][2] = ref[k].get(2, 0.0) + 1.0
        elif free > 0:
            ref[k], free = {2: 1.0}, free - 1
        else:
            dropped = True
    keys = np.asarray(out.keys)
    n = len(ref)
    np.testing.assert_array_equal(keys[:n], sorted(ref))
    assert np.all(keys[n:] == EMPTY_KEY)
    for row, k in enumerate(keys[:n]):
        got = {int(i): float(x) for i, x in zip(np.asarray(out.ids)[row], np.asarray(out.weight)[row]) if i >= 0}
        assert got == ref[int(k)]
    assert np.all(np.asarray(out.ids)[n:] == -1) and np.all(np.asarray(out.weight)[n:] == 0)
    assert bool(overflow) == dropped


D = 4                                                    # detections in one frame


def _add_frame(vox, det_keys, gammas, scatter):
    """One frame of D detections; detection d's points have the keys det_keys[d] (EMPTY_KEY: none)."""
    fv = instances.frame_voxels(vox, det_keys.reshape(-1))
    n_free = V - vox.occupied.sum()
    overflow = []
    for d in range(D):
        pmask = jnp.zeros((D, M), bool).at[d].set(det_keys[d] != EMPTY_KEY).reshape(-1)
        cu, _ = instances.detection_voxels(fv, pmask)
        fv, _, over = instances._add_to_frame(fv, cu, cu < D * M, gammas[d], n_free)
        overflow.append(over)
    return instances.write_back(vox, fv, scatter), jnp.stack(overflow)


_add_d = {m: jax.jit(lambda v, k, g, m=m: _add_frame(v, k, g, m == "scatter")) for m in MODES}


@pytest.mark.parametrize("mode", MODES)
@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(0, V))
def test_detections_of_a_frame_add_in_turn(mode, seed, n_occ):
    """Several detections in one frame, with repeated and shared keys, L-slot replacement and the map
    filling up mid-frame: the map is that of adding them one after another, slot by slot."""
    rng = np.random.default_rng(seed)
    vox = _map(rng, n_occ)
    det_keys = rng.choice(np.concatenate([np.asarray(vox.keys)[:n_occ], np.arange(520, 560)]), (D, M)).astype(np.int32)
    det_keys[rng.random((D, M)) < 0.3] = EMPTY_KEY
    gammas = rng.integers(0, 6, D).astype(np.int32)
    out, overflow = _add_d[mode](vox, jnp.asarray(det_keys), jnp.asarray(gammas))
    # reference: key -> L [id, weight] slots, updated detection by detection, each detection's distinct
    # keys in ascending order, by the reference's slot rule
    ref = {int(k): [[int(i), float(x)] for i, x in zip(ids, w)]
           for k, ids, w in zip(np.asarray(vox.keys)[:n_occ], np.asarray(vox.ids), np.asarray(vox.weight))}
    free = V - n_occ
    for d in range(D):
        g, dropped = int(gammas[d]), False
        for k in sorted(set(det_keys[d][det_keys[d] != EMPTY_KEY].tolist())):
            if k not in ref:
                if free == 0:
                    dropped = True
                    continue
                ref[k], free = [[-1, 0.0] for _ in range(L)], free - 1
            add_slot_weight(ref[k], g)
        assert bool(overflow[d]) == dropped
    keys = np.asarray(out.keys)
    n = len(ref)
    np.testing.assert_array_equal(keys[:n], sorted(ref))
    assert np.all(keys[n:] == EMPTY_KEY)
    for row, k in enumerate(keys[:n]):
        assert [[int(i), float(x)] for i, x in zip(np.asarray(out.ids)[row], np.asarray(out.weight)[row])] == ref[int(k)]
    assert np.all(np.asarray(out.ids)[n:] == -1) and np.all(np.asarray(out.weight)[n:] == 0)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.0, 1.0))
def test_unique_voxels_as_np_unique(seed, p_mask):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-1.2, 1.2, (M, 3)).astype(np.float32)
    pts[:, 2] = rng.uniform(-0.1, 1.1, M)
    pts[rng.random(M) < 0.1] = np.nan
    mask = rng.random(M) < p_mask
    keys, inside = instances.voxel_keys(jnp.asarray(pts), CFG)
    keys = np.where(mask & np.asarray(inside), np.asarray(keys), np.iinfo(np.int32).max)
    ref_keys, first = np.unique(keys, return_index=True)
    keep = ref_keys != EMPTY_KEY
    uk, uv, up = _uniq(jnp.asarray(pts), jnp.asarray(mask))
    n = int(keep.sum())
    np.testing.assert_array_equal(np.asarray(uk)[:n], ref_keys[keep])
    assert np.all(np.asarray(uk)[n:] == EMPTY_KEY) and int(np.sum(uv)) == n
    np.testing.assert_array_equal(np.asarray(up)[:n], pts[first[keep]])


@pytest.mark.parametrize("mode", MODES)
@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(0, V))
def test_remove_compacts_in_order(mode, seed, n_occ):
    rng = np.random.default_rng(seed)
    om = instances.init(CFG)
    om = om.replace(voxels=_map(rng, n_occ))
    died = rng.random(6) < 0.4
    out = _rm[mode](om, jnp.asarray(died)).voxels
    k, ids = np.asarray(om.voxels.keys)[:n_occ], np.asarray(om.voxels.ids)[:n_occ, 0]
    survive = ~died[ids]
    n = int(survive.sum())
    np.testing.assert_array_equal(np.asarray(out.keys)[:n], k[survive])
    np.testing.assert_array_equal(np.asarray(out.ids)[:n, 0], ids[survive])
    assert np.all(np.asarray(out.keys)[n:] == EMPTY_KEY) and np.all(np.asarray(out.ids)[n:] == -1)
    assert np.all(np.asarray(out.weight)[n:] == 0)


@pytest.mark.parametrize("mode", MODES)
def test_batched_remove_equals_the_full_pass_row_by_row(mode):
    """`remove` does its pass only where something died (xla.sparse_cond, batched): a batch mixing rows
    with and without deaths gets, row by row, what the unconditional pass gives, and a row where nothing
    died keeps its map as it was (every stored voxel holds an entry, so there is nothing to free)."""
    rng = np.random.default_rng(3)
    maps = [instances.init(CFG).replace(voxels=_map(rng, n)) for n in (10, 40, 0, 64)]
    died = np.array([[1, 0, 0, 1, 0, 0], [0] * 6, [0, 1, 0, 0, 0, 0], [0] * 6], bool)
    stack = jax.tree.map(lambda *x: jnp.stack(x), *maps)
    got = jax.jit(jax.vmap(lambda om, d: instances.remove(om, d, CFGS[mode])))(stack, jnp.asarray(died))
    full = jax.jit(lambda om, d: instances._remove(om, d, CFGS[mode]))
    for i, om in enumerate(maps):
        want = full(om, jnp.asarray(died[i]))
        for g, w in zip(jax.tree.leaves(jax.tree.map(lambda x: x[i], got)), jax.tree.leaves(want)):
            np.testing.assert_array_equal(np.asarray(g), np.asarray(w))
        if not died[i].any():
            for g, w in zip(jax.tree.leaves(want), jax.tree.leaves(om)):
                np.testing.assert_array_equal(np.asarray(g), np.asarray(w))
    assert not np.array_equal(np.asarray(got.voxels.keys[0]), np.asarray(maps[0].voxels.keys))   # row 0 changed
