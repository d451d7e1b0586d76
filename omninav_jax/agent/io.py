"""What the agent takes from the robot and the task, and what it gives back (the agent's seam).

The agent sees only what a robot has: its head camera's depth frame, the detections of its perception
stack (a sensor model in simulation, a detector on a robot), its base pose estimate, its arm joints and
the finger encoder (whether the gripper holds something is the agent's inference, `agent.gripper`), plus the task's instruction (the parsed query of every subtask).
Ground truth (instance maps, slot ids, goal masks, relations) never reaches it: that belongs to the task
layer (`eval.task_env`) and to traces.
"""
from __future__ import annotations

from flax import struct
from jaxtyping import Array, Bool, Float, Int

from ..search.query import QueryGraph
from ..types import DepthFrame, Detections


@struct.dataclass
class Observation:
    """One control step's sensing.

    frame: the head camera's depth image [h, w] with its pose (camera to world) and intrinsics;
    detections: the perception stack's instance masks [D, h, w], categories, caption embeddings and
    attribute counts; base [3]: the base pose estimate (x, y, yaw); arm_qpos [6]: measured arm joints;
    gripper [1]: the finger encoder, the finger joint's opening (m; 0 closed, 0.044 open), which a held
    object keeps apart (`agent.gripper.holds` reads it)."""

    frame: DepthFrame
    detections: Detections
    base: Float[Array, "3"]
    arm_qpos: Float[Array, "6"]
    gripper: Float[Array, "1"]


@struct.dataclass
class Instruction:
    """The task as the robot is told it: the query graph of every subtask (leaves [S, ...], padded) and
    how many subtasks there are."""

    query: QueryGraph
    num_subtasks: Int[Array, ""]


@struct.dataclass
class Command:
    """The agent's output for one step: the robot command and what it says of the task.

    control [10]: vx, vy (m/s, base frame), wz (rad/s), six arm joint targets (rad), grip in [0, 1];
    end_subtask: the current subtask ends now; stop: it ends by the agent's stop (it declares the goal
    reached; otherwise it gave up or ran out of steps); end_episode: the agent abandons every remaining
    subtask (a manipulation failure it cannot recover from); target [3]: where the agent believes the
    subtask's target is: the centroid (world m) of the memory instance it pursues, NaN without one (its
    own estimate, not the truth: the task layer records what true instance lies there at a stop)."""

    control: Float[Array, "10"]
    end_subtask: Bool[Array, ""]
    stop: Bool[Array, ""]
    end_episode: Bool[Array, ""]
    target: Float[Array, "3"]
