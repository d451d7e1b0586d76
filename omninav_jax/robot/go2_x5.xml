<!--
  omninav-jax robot: a Go2-sized quadruped base on planar joints with an ARX X5-like 6-DoF arm on its back.
  Our own model, written from public figures (no meshes, no third-party files):

  Base (Unitree Go2, MuJoCo Menagerie `unitree_go2/go2.xml`): 15.2 kg; home-pose bounding box about
  0.715 x 0.324 x 0.377 m with the trunk centre at z = 0.27 m; trunk collision box half-sizes
  0.1881 x 0.04675 x 0.057 m; hips at x = +-0.1934, y = +-0.0465 (+ 0.0955 hip offset); foot radius 0.022 m.
  The legs are fixed: the base is a navigation abstraction of the legged robot (slide x, slide y,
  hinge yaw, each driven by a velocity actuator), as DESIGN.md states.

  Arm (ARX X5, arx5-sdk `models/X5.urdf`): 3.52 kg in total; joint origins, axes, link-frame flips
  (rpy = -pi about x at joints 3 and 6), limits and link masses copied from that URDF; end effector
  0.145 m along link 6's x. Joint 1 is +-10 rad in the URDF (no stop); we use +-pi. The gripper stroke
  (0-0.044 m per finger) is our choice.

  Geoms are primitives only (box / capsule / sphere / plane): mjx.ray skips cylinders, so none are used.
  At least one <material> is present: mjx.ray in mujoco-mjx 3.17.0 crashes without one.

  Collision filtering (contype / conaffinity; a pair collides if (ct1 & ca2) || (ct2 & ca1)):
    bit 1 = robot body (base + arm links)  contype 1 conaffinity 2   -> collides with the house only
    bit 2 = house (walls, furniture)       contype 2 conaffinity 1   -> the world issue uses these bits
    bit 4 = gripper fingers                contype 4 conaffinity 8   -> collide with objects only
    bit 8 = small objects                  contype 8 conaffinity 4
  So the robot never collides with itself (self-collision of the arm is checked kinematically in
  interact/reachability.py), the house never with itself, objects never with the house (they are mocap).
  The floor is visual only (contype = conaffinity = 0): the base has no vertical degree of freedom.
  Geom groups: 0 = world, 1 = robot body, 2 = gripper; cameras can exclude groups 1-2 from rays.

  Frames: the base body frame is on the floor under the trunk centre, x forward, z up; it is the
  "robot base frame" of the reachability shell. Cameras look along their body's +x.
-->
<mujoco model="omninav_go2_x5">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" iterations="4" ls_iterations="8" integrator="implicitfast"/>

  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>

  <asset>
    <material name="robot_grey" rgba="0.55 0.57 0.6 1"/>
    <material name="arm_silver" rgba="0.75 0.75 0.75 1"/>
    <material name="dark" rgba="0.15 0.15 0.17 1"/>
    <material name="floor" rgba="0.8 0.8 0.75 1"/>
  </asset>

  <default>
    <geom contype="1" conaffinity="2" group="1" material="robot_grey" condim="3" friction="0.8 0.02 0.01"/>
    <joint damping="1.0" armature="0.02"/>
    <default class="arm">
      <geom material="arm_silver"/>
      <joint damping="2.0" armature="0.05"/>
      <position kp="100" kv="5"/>
    </default>
    <default class="finger">
      <geom contype="4" conaffinity="8" group="2" material="dark" friction="1.5 0.02 0.01"/>
      <joint type="slide" damping="5.0" armature="0.01"/>
    </default>
  </default>

  <worldbody>
    <light name="top" pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="floor" contype="0" conaffinity="0" group="0"/>

    <body name="base" pos="0 0 0">
      <joint name="base_x" type="slide" axis="1 0 0" damping="0"/>
      <joint name="base_y" type="slide" axis="0 1 0" damping="0"/>
      <joint name="base_yaw" type="hinge" axis="0 0 1" damping="0"/>
      <!-- Trunk: Menagerie go2 collision box, centre at the standing height z = 0.27 m. -->
      <geom name="trunk" type="box" pos="0 0 0.27" size="0.1881 0.04675 0.057" mass="6.9"/>
      <!-- Head with the depth camera (front face at x = 0.33 m, top at 0.38 m). -->
      <geom name="head" type="box" pos="0.28 0 0.31" size="0.05 0.045 0.07" mass="0.3"/>
      <camera name="head" pos="0.335 0 0.35" xyaxes="0 -1 0 0 0 1" fovy="63.42"/>
      <!-- 79 deg horizontal field of view at a 4:3 image: fovy = 2 atan(tan(39.5 deg) * 3/4) = 63.42 deg. -->
      <!-- Legs (fixed) at the Menagerie home pose (thigh 0.9 rad, calf -1.8 rad; thigh and calf 0.213 m):
           knees 0.167 m behind the hips, feet under the hips; hips at y = +-0.138 so the legs' outer
           faces give the 0.324 m width. Thigh + calf capsules and a foot sphere, 2.0 kg per leg. -->
      <geom name="fl_thigh" type="capsule" fromto="0.1934 0.138 0.27 0.0264 0.138 0.138" size="0.024" mass="1.2"/>
      <geom name="fl_calf" type="capsule" fromto="0.0264 0.138 0.138 0.1934 0.138 0.035" size="0.016" mass="0.6"/>
      <geom name="fl_foot" type="sphere" pos="0.1934 0.138 0.022" size="0.022" mass="0.2"/>
      <geom name="fr_thigh" type="capsule" fromto="0.1934 -0.138 0.27 0.0264 -0.138 0.138" size="0.024" mass="1.2"/>
      <geom name="fr_calf" type="capsule" fromto="0.0264 -0.138 0.138 0.1934 -0.138 0.035" size="0.016" mass="0.6"/>
      <geom name="fr_foot" type="sphere" pos="0.1934 -0.138 0.022" size="0.022" mass="0.2"/>
      <geom name="rl_thigh" type="capsule" fromto="-0.1934 0.138 0.27 -0.3604 0.138 0.138" size="0.024" mass="1.2"/>
      <geom name="rl_calf" type="capsule" fromto="-0.3604 0.138 0.138 -0.1934 0.138 0.035" size="0.016" mass="0.6"/>
      <geom name="rl_foot" type="sphere" pos="-0.1934 0.138 0.022" size="0.022" mass="0.2"/>
      <geom name="rr_thigh" type="capsule" fromto="-0.1934 -0.138 0.27 -0.3604 -0.138 0.138" size="0.024" mass="1.2"/>
      <geom name="rr_calf" type="capsule" fromto="-0.3604 -0.138 0.138 -0.1934 -0.138 0.035" size="0.016" mass="0.6"/>
      <geom name="rr_foot" type="sphere" pos="-0.1934 -0.138 0.022" size="0.022" mass="0.2"/>

      <!-- Arm, mounted on the trunk's top face (z = 0.27 + 0.057). Bodies follow X5.urdf joint origins. -->
      <body name="arm_base" pos="0.05 0 0.327" childclass="arm">
        <geom name="arm_base" type="capsule" fromto="0 0 0.005 0 0 0.03" size="0.03" mass="0.428"/>
        <body name="link1" pos="0 0 0.0603">
          <joint name="joint1" axis="0 0 1" range="-3.14159 3.14159"/>
          <geom name="link1" type="capsule" fromto="0 0 0 0.02 0 0.03" size="0.025" mass="0.064"/>
          <body name="link2" pos="0.02 0 0.0402">
            <joint name="joint2" axis="0 1 0" range="0 3.14"/>
            <geom name="link2" type="capsule" fromto="-0.03 0 0 -0.234 0 0" size="0.025" mass="1.165"/>
            <!-- URDF rpy = (-pi, 0, 0): quaternion (cos(-pi/2), sin(-pi/2), 0, 0). -->
            <body name="link3" pos="-0.264 0 0" quat="0 -1 0 0">
              <joint name="joint3" axis="0 1 0" range="0 3.14"/>
              <geom name="link3" type="capsule" fromto="0.04 0 -0.05 0.215 0 -0.056" size="0.02" mass="0.546"/>
              <body name="link4" pos="0.245 0 -0.056">
                <joint name="joint4" axis="0 1 0" range="-1.5708 1.5708"/>
                <geom name="link4" type="capsule" fromto="0.02 0 0 0.06575 -0.001 -0.05" size="0.025" mass="0.081"/>
                <body name="link5" pos="0.06575 -0.001 -0.0825">
                  <joint name="joint5" axis="0 0 1" range="-1.67 1.67"/>
                  <geom name="link5" type="capsule" fromto="0 0 0.02 0.03 0 0.0825" size="0.025" mass="0.655"/>
                  <body name="link6" pos="0.02845 0 0.0825" quat="0 -1 0 0">
                    <joint name="joint6" axis="1 0 0" range="-1.57 1.57"/>
                    <geom name="link6" type="capsule" fromto="0.0 0 0 0.08 0 0" size="0.03" mass="0.481"/>
                    <camera name="wrist" pos="0.06 0 0.04" xyaxes="0 -1 0 0 0 1" fovy="60"/>
                    <site name="ee" pos="0.145 0 0" size="0.01" rgba="1 0 0 1" group="3"/>
                    <body name="finger_left" pos="0.115 0 0">
                      <joint name="finger_left" class="finger" axis="0 1 0" range="0 0.044"/>
                      <geom name="finger_left" class="finger" type="box" pos="0.0 0.008 0" size="0.03 0.006 0.012" mass="0.05"/>
                    </body>
                    <body name="finger_right" pos="0.115 0 0">
                      <joint name="finger_right" class="finger" axis="0 -1 0" range="0 0.044"/>
                      <geom name="finger_right" class="finger" type="box" pos="0.0 -0.008 0" size="0.03 0.006 0.012" mass="0.05"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <equality>
    <!-- Parallel gripper: the right finger mirrors the left. -->
    <joint joint1="finger_right" joint2="finger_left" polycoef="0 1 0 0 0"/>
  </equality>

  <actuator>
    <!-- Base: velocity commands in the world frame (m/s, rad/s); kv sized for a 0.1 s time constant at 18.7 kg. -->
    <velocity name="base_x" joint="base_x" kv="190" ctrlrange="-1 1"/>
    <velocity name="base_y" joint="base_y" kv="190" ctrlrange="-1 1"/>
    <velocity name="base_yaw" joint="base_yaw" kv="20" ctrlrange="-2 2"/>
    <!-- Arm: joint position targets within the URDF limits. -->
    <position name="joint1" joint="joint1" class="arm" ctrlrange="-3.14159 3.14159"/>
    <position name="joint2" joint="joint2" class="arm" ctrlrange="0 3.14"/>
    <position name="joint3" joint="joint3" class="arm" ctrlrange="0 3.14"/>
    <position name="joint4" joint="joint4" class="arm" ctrlrange="-1.5708 1.5708"/>
    <position name="joint5" joint="joint5" class="arm" ctrlrange="-1.67 1.67"/>
    <position name="joint6" joint="joint6" class="arm" ctrlrange="-1.57 1.57"/>
    <!-- Gripper: finger opening in metres (0 = closed). -->
    <position name="gripper" joint="finger_left" kp="200" kv="10" ctrlrange="0 0.044"/>
  </actuator>
</mujoco>
