"""Facts of the Go2 + X5 robot, beside its MJCF (`go2_x5.xml`), read from the model where it has them.

One module that the world (`sim`), the interaction factor (`interact`) and the agent all read, so a
camera, a finger or a control period is stated once. Names of joints, sites and cameras are the MJCF's;
numbers it holds (camera pose, end-effector offset, finger stroke) are read from the compiled model at
import, the others (the bumper, the control period) are our choices, stated here with their reason.
"""
from __future__ import annotations

from pathlib import Path

import mujoco

MODEL_PATH = Path(__file__).resolve().parent / "go2_x5.xml"

BASE_BODY = "base"
BASE_JOINTS = ("base_x", "base_y", "base_yaw")
ARM_JOINTS = ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6")
FINGER_JOINTS = ("finger_left", "finger_right")
EE_SITE = "ee"
HEAD_CAMERA_NAME, WRIST_CAMERA_NAME = "head", "wrist"
# The trunk, head and leg geoms: the world replaces them by the bumper for contacts.
BASE_GEOMS = ("trunk", "head", "fl_thigh", "fl_calf", "fl_foot", "fr_thigh", "fr_calf", "fr_foot",
              "rl_thigh", "rl_calf", "rl_foot", "rr_thigh", "rr_calf", "rr_foot")

# Bumper (the world adds it to the base body; the base's collision shape and the skill's footprint):
# x from the rear feet / calves (-0.385) to the head's front face (0.33), y +-0.162 (the legs' outer
# faces), z 0.02-0.38 (the Go2's home-pose box, 0.715 x 0.324 x 0.377 m).
BUMPER_POS = (-0.0275, 0.0, 0.20)
BUMPER_HALF = (0.3575, 0.162, 0.18)

# The action's grip value in [0, 1] (0 open, 1 closed): above GRIP_CLOSED the gripper is commanded closed
# (the world attaches a graspable object then, and releases it below; the agent counts closed commands).
GRIP_CLOSED = 0.5

# Control: 0.02 s physics steps, 5 a control step: 10 Hz, a navigation policy's rate (the MJCF's own
# 0.005 s timestep is for stand-alone use; the world sets these).
TIMESTEP = 0.02
SUBSTEPS = 5
CONTROL_DT = TIMESTEP * SUBSTEPS


def _read(path: Path):
    m = mujoco.MjModel.from_xml_path(str(path))
    head = m.camera(HEAD_CAMERA_NAME)
    if int(head.bodyid[0]) != m.body(BASE_BODY).id:
        raise ValueError(f"{path}: the head camera must sit in the {BASE_BODY!r} body")
    # the point between the fingers lies on link 6's x axis at the fingers' body origin
    ee_x = float(m.site(EE_SITE).pos[0])
    finger_x = float(m.body(FINGER_JOINTS[0]).pos[0])
    stroke = float(m.joint(FINGER_JOINTS[0]).range[1])
    return tuple(float(v) for v in head.pos), ee_x - finger_x, stroke


# Head camera position in the base frame (m): (forward, left, up).
HEAD_CAMERA_POS, EE_TO_GRASP, GRIP_MAX = _read(MODEL_PATH)
# EE_TO_GRASP (m): the env's grasp point (between the fingers) lies this far behind the "ee" site along
# the approach axis (link 6's x). GRIP_MAX (m): one finger's stroke.
