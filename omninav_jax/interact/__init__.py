"""P(F_t | M_t, T_t, Y_1:t): the robot, the reachability shell, base-pose refinement, recovery (Section MR).

Entry points (submodules and the names below load on first access; only `robot` and the modules that take
its `ArmChain` (analytic_ik, ik, self_collision, reachability, shell_store, shell_cli) import MuJoCo):
  base_pose.optimize(key, target, obs, obs_valid, shell, params, config)   x* = argmin J(x), two-stage PSO (Eq. base_pose_distribution); also `optimize`
  base_pose.optimize_batch(keys, targets, obs, obs_valid, shell, ...)     the same, vmapped over targets; also `optimize_batch`
  base_pose.energy(x, target, obs, obs_valid, shell, params)              J(x) (Eq. base_objective), differentiable in x
  shell.Shell, shell.in_shell                  the dual-ellipsoid shell pytree and its test (Eq. reachability_shell); also `Shell`
  shell_store.get_shell()                      this robot's shell, loaded from the cache or built (~16 s); also `get_shell`
  reachability.reachability_scores(cfg)        ψ(p) on a grid (Eq. point_reachability); shell_fit.fit_shell fits W
  ik.solve_ik / ik.closed_form_ik              DLS and closed-form IK; self_collision.self_collision_distance
  recovery.step / recovery.step_batch          the hierarchical recovery state machine
  robot.ArmChain, robot.fk, robot.chain_for    the Go2 + arm model, its forward kinematics, the cached chain
  InteractConfig, InteractParams, BasePoseResult, RecoveryState   static sizes, numbers (methods as values), results
"""
from .. import _lazy_getattr

_API = {"InteractConfig": "params", "InteractParams": "params", "Shell": "shell", "BasePoseResult": "base_pose",
        "optimize": "base_pose", "optimize_batch": "base_pose", "get_shell": "shell_store",
        "RecoveryState": "recovery"}

__all__ = ["base_pose", "shell", "shell_fit", "shell_store", "shell_cli", "reachability", "ik", "self_collision",
           "recovery", "robot", "params", *_API]

__getattr__ = _lazy_getattr(__name__, _API)
