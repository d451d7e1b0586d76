"""P(F_t | M_t, T_t, Y_1:t): the robot, the reachability shell, base-pose refinement, recovery (Section MR).

Entry points (submodules and the names below load on first access; only `robot` and `reachability`
import MuJoCo):
  base_pose.optimize(key, target, obs, obs_valid, shell, params, config)   x* = argmin J(x), two-stage PSO (Eq. base_pose_distribution); also `optimize`
  base_pose.optimize_batch(keys, targets, obs, obs_valid, shell, ...)     the same, vmapped over targets; also `optimize_batch`
  base_pose.energy(x, target, obs, obs_valid, shell, params)              J(x) (Eq. base_objective), differentiable in x
  shell.Shell, shell.in_shell                  the dual-ellipsoid shell pytree and its test (Eq. reachability_shell); also `Shell`
  reachability.get_shell()                     this robot's shell, loaded from the cache or built (~16 s); also `get_shell`
  recovery.step / recovery.step_batch          the hierarchical recovery state machine
  robot.ArmChain, robot.fk                     the Go2 + arm model and its forward kinematics
  InteractConfig, InteractParams, BasePoseResult, RecoveryState   static sizes, numbers (methods as values), results
"""
from .. import _lazy_getattr

_API = {"InteractConfig": "params", "InteractParams": "params", "Shell": "shell", "BasePoseResult": "base_pose",
        "optimize": "base_pose", "optimize_batch": "base_pose", "get_shell": "reachability",
        "RecoveryState": "recovery"}

__all__ = ["base_pose", "shell", "reachability", "recovery", "robot", "params", *_API]

__getattr__ = _lazy_getattr(__name__, _API)
