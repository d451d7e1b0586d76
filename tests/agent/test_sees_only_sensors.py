"""The agent sees only what a robot has (issue 33): its step is traced from an `io.Observation` (head
depth frame, the perception stack's detections, base pose, arm joints, the finger encoder: whether
the gripper holds something is the agent's inference, `agent.gripper`) and an `io.Instruction`, with a
VLM that reads nothing but the candidate mask. No instance or category image, no object slot id, no goal mask or relation of the world reaches it. Tracing only (no
compile): the navigation agent on the tiny runner world, the manipulation agent on a pick-and-place
episode."""
import copy
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from omninav_jax import types
from omninav_jax.agent import io, methods, policy
from omninav_jax.eval import config as cfg_mod
from omninav_jax.eval import run as run_mod
from omninav_jax.eval.rollout import Rollout
from omninav_jax.sim import perception as per
from omninav_jax.text import lexicon
from stand_ins import TINY_CONFIG, fake_encode, tiny_pickplace

# Every field the agent's inputs have, down to the shared pytrees: a new field is a decision to review.
ROBOT_FIELDS = {
    io.Observation: {"frame", "detections", "base", "arm_qpos", "gripper"},
    types.DepthFrame: {"depth", "valid", "pose", "camera"},
    types.Detections: {"mask", "category", "embedding", "attributes", "valid"},
    io.Instruction: {"query", "num_subtasks"},
}


# And what it gives back: the robot command and its account of the task (target: its own estimate).
COMMAND_FIELDS = {"control", "end_subtask", "stop", "end_episode", "target"}


def _names(cls) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)}


def test_the_agents_inputs_hold_sensor_output_only():
    for cls, want in ROBOT_FIELDS.items():
        assert _names(cls) == want, cls.__name__
    assert _names(io.Command) == COMMAND_FIELDS


def _one(tree):
    return jax.tree.map(lambda x: x[0], tree)


def _blind_vlm(max_nodes):
    """A VLM that answers from the candidate mask alone (what a crop shows): no world state closed over."""
    a = lexicon.NUM_ATTRIBUTES

    def vlm(key, mask):
        seen = jnp.any(mask)
        return types.LocalGraph(category=jnp.full(max_nodes, -1, jnp.int32), attributes=jnp.zeros((max_nodes, a)),
                                valid=jnp.zeros(max_nodes, bool).at[0].set(seen),
                                edges=jnp.zeros((max_nodes, max_nodes, 4), bool), n_obs=jnp.float32(0.0),
                                available=seen)
    return vlm


def _trace(ro: Rollout, ep, params, key):
    """The agent's step traced from abstract robot inputs; returns its Command's shapes."""
    slot = jax.eval_shape(ro.start, ep, params, key)
    obs = jax.eval_shape(lambda s, k: ro.sense(k, s.es)[0], slot, key)
    assert isinstance(obs, io.Observation)
    task = io.Instruction(query=ep.query, num_subtasks=ep.num_subtasks)
    vlm = _blind_vlm(ro.config.search.max_subgraph)
    step = lambda ag, o, k: policy.step(ag, o, task, vlm, jnp.bool_(False), k, params, ro.config, ro.ctx)
    _, command, _ = jax.eval_shape(step, slot.ag, obs, key)
    return command


def test_the_navigation_agent_steps_from_robot_inputs(tmp_path, monkeypatch):
    monkeypatch.setattr(run_mod, "caption_table", lambda: per.CaptionTable.build(fake_encode))
    cfg = cfg_mod.validate(dict(copy.deepcopy(TINY_CONFIG), out=str(tmp_path / "x")))
    exp = run_mod.build(cfg)
    ep, params, keys, _, _ = exp.rows(np.arange(1))
    command = _trace(exp.rollout, _one(ep), _one(params), keys[0])
    assert command.control.shape == (10,) and command.end_subtask.dtype == jnp.bool_
    assert command.target.shape == (3,) and command.target.dtype == jnp.float32


def test_the_manipulation_agent_steps_from_robot_inputs():
    ro, ep = tiny_pickplace()
    command = _trace(ro, ep, methods.get("omninav"), jax.random.PRNGKey(0))
    assert command.control.shape == (10,) and command.end_episode.dtype == jnp.bool_
    assert command.target.shape == (3,)


def test_no_agent_code_reads_a_world_slot_id():
    """The done-criterion of issue 37: the agent's package never reads the world's held slot (its hold
    comes from the finger encoder, agent.gripper) nor the world state."""
    import pathlib
    import re

    import omninav_jax.agent as agent_pkg

    root = pathlib.Path(agent_pkg.__file__).parent
    for f in root.glob("*.py"):
        text = f.read_text()
        for pat in (r"\[\s*[\"']held[\"']\s*\]", r"\bws\.held\b", r"info\[\s*[\"']world[\"']\s*\]"):
            assert not re.search(pat, text), (f.name, pat)
