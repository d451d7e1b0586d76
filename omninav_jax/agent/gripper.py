"""Whether the gripper holds something, from the robot's own signals (issue 37): the finger encoder
(`io.Observation.gripper`, the finger joint's opening in m) and the agent's own grip command.

Rule: holding = the gripper has been commanded closed for at least SETTLE_STEPS control steps (counting
the command whose result the observation shows) AND the encoder reads an opening > HOLD_MIN_OPENING.

Why: a closed parallel gripper stops on the object it holds (its surface keeps the fingers apart) and
closes to ~0 on nothing, so the opening tells a grasp from a miss, and a slip (the fingers snap shut) from
a carried object. Commanded open the opening says nothing. Right after the close command the fingers are
still on their way (the finger servo closes the 44 mm stroke to under 1 mm in ~0.2 s, sim/env.py), so
the first SETTLE_STEPS - 1 steps read a wide opening whether or not something is between the fingers.
"""
from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ..robot.constants import GRIP_CLOSED

HOLD_MIN_OPENING = 0.003   # m: a closed finger further open than this rests on an object (pads meet at 0;
                           # the generator's narrowest objects, 2 cm half width, leave 1.8 cm)
SETTLE_STEPS = 2           # control steps (0.2 s at 10 Hz) of a closed command before the opening is read


def closed_steps(prev: Int[Array, ""], grip_cmd: Float[Array, ""]) -> Int[Array, ""]:
    """Consecutive steps commanded closed, after issuing grip_cmd in [0, 1]: prev + 1, or 0 if open."""
    return jnp.where(jnp.asarray(grip_cmd) > GRIP_CLOSED, prev + 1, 0).astype(jnp.int32)


def holds(opening: Float[Array, "..."], closed: Int[Array, ""]) -> Bool[Array, ""]:
    """The module's rule. opening: the encoder [1] or [] (m); closed: `closed_steps` of the commands
    so far (the one whose result `opening` shows included)."""
    o = jnp.reshape(jnp.asarray(opening, jnp.float32), (-1,))[0]
    return (jnp.asarray(closed) >= SETTLE_STEPS) & (o > HOLD_MIN_OPENING)
