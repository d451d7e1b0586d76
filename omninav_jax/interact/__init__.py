"""P(F_t | M_t, T_t, Y_1:t): the robot, the reachability shell, base-pose refinement, recovery (Section MR)."""
