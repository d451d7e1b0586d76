"""Methods as values: every method is OmniNav's params with its switches changed, stackable into one batch;
the switches are the factors' own presets; config overrides reach every method but cannot undo a method."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from omninav_jax.agent import methods
from omninav_jax.agent.params import AgentConfig, AgentParams, NavParams
from omninav_jax.interact.params import InteractParams
from omninav_jax.search.params import SearchParams


def leaves(p):
    return {jax.tree_util.keystr(k): np.asarray(v) for k, v in jax.tree_util.tree_leaves_with_path(p)}


def changed(p, q=AgentParams()):
    a, b = leaves(p), leaves(q)
    return {k for k in a if not np.array_equal(a[k], b[k])}


def test_every_method_stacks_into_one_batch_with_float32_and_bool_leaves():
    p = methods.stack(list(methods.METHODS))
    for k, v in leaves(p).items():
        assert v.shape[0] == len(methods.METHODS), k
        assert v.dtype in (np.float32, np.bool_), (k, v.dtype)


@pytest.mark.parametrize("name,preset", [
    ("without_progress", SearchParams.without_progress), ("without_dpa", SearchParams.without_dpa),
    ("nearest_frontier", SearchParams.nearest_frontier), ("semantic_prior_only", SearchParams.semantic_prior_only),
    ("without_vlm", SearchParams.without_vlm), ("without_ee", SearchParams.without_ee)])
def test_search_methods_are_the_search_presets(name, preset):
    p = methods.get(name)
    jax.tree.map(np.testing.assert_array_equal, p.search, preset())
    assert all(k.startswith(".search") for k in changed(p))


@pytest.mark.parametrize("name,preset", [("okrobot_star", "okrobot"), ("without_base_alignment", "no_base_alignment"),
                                         ("without_recovery", "no_recovery")])
def test_interaction_methods_are_the_interaction_presets(name, preset):
    p = methods.get(name)
    jax.tree.map(np.testing.assert_array_equal, p.interact, InteractParams.method(preset))
    assert all(k.startswith(".interact") for k in changed(p))


def test_omninav_star_switches_off_dynamic_memory_and_trusts_it():
    p = methods.get("omninav_star")
    assert changed(p) == {".memory.dynamic", ".nav.trust_memory"}
    assert not bool(p.memory.dynamic) and bool(p.nav.trust_memory)
    assert changed(methods.get("omninav")) == set()
    q = methods.get("without_dynamic_memory")
    assert changed(q) == {".memory.dynamic"} and not bool(q.memory.dynamic) and not bool(q.nav.trust_memory)


def test_overrides_reach_every_method_without_undoing_it():
    base = AgentParams().replace(search=AgentParams().search.replace(lam=jnp.float32(0.3)),
                                 nav=NavParams(v_max=jnp.float32(0.4)))
    p = methods.get("without_dpa", base)
    assert float(p.search.lam) == pytest.approx(0.3) and float(p.nav.v_max) == pytest.approx(0.4)
    assert not bool(p.search.use_dpa)
    q = methods.get("nearest_frontier", base)
    assert float(q.search.lam) == 0.0            # the method's own value wins


def test_bad_names_and_values_are_clear_errors():
    with pytest.raises(ValueError, match="unknown method 'cow'"):
        methods.get("cow")
    with pytest.raises(ValueError, match="no methods"):
        methods.stack([])
    with pytest.raises(ValueError, match="v_max"):
        NavParams(v_max=jnp.float32(0.0)).check()
    with pytest.raises(ValueError, match="inflate_cells"):
        AgentConfig(inflate_cells=-1)
    AgentParams().check()
