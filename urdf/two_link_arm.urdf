<?xml version="1.0"?>
<!--
  2-link revolute arm of Jung, Lee, Kim & Han (2015), moving in the vertical x-z plane
  under gravity (g = 9.81 m/s² along −z). Both joints turn about −y, so q > 0 raises the
  link; q = 0 is the arm straight out along +x (the paper's references swing about 0).
  Units SI. Sources and reasons:
  * Lengths l1 = 0.30 m, l2 = 0.25 m: a bench manipulator driven by DC servo motors with
    rotary encoders (paper, Figure 6) of this size.
  * Link 1: 1.5 kg (aluminium arm 1.0 kg + the link-2 DC motor and gear head 0.5 kg near its
    tip) with its centre of mass at c1 = 0.16 m; link 2: 0.8 kg, uniform, c2 = 0.125 m.
  * Inertias about the centre of mass (about y): link 1 uses a uniform-bar value
    m l²/12 = 0.01125 kg·m² plus the motor's offset share, 0.0125 kg·m²; link 2 is a uniform
    bar, 0.8 × 0.25² / 12 = 0.004167 kg·m².
  * Effort limits 10 N·m and 5 N·m (geared DC motors, about twice the worst gravity torque
    (1.5·0.16 + 0.8·0.30)·9.81 = 4.7 N·m at link 1); velocity limits 3 rad/s.
  * Position limits ±π/2 (link 1) and ±2.5 rad (link 2): mechanical stops.
  * The geared motors' reflected rotor inertia (armature) lives in robots/two_link_arm.toml.
-->
<robot name="two_link_arm">
  <material name="base_grey"><color rgba="0.35 0.35 0.38 1"/></material>
  <material name="link1_blue"><color rgba="0.20 0.40 0.80 1"/></material>
  <material name="link2_orange"><color rgba="0.95 0.55 0.15 1"/></material>

  <link name="base">
    <visual>
      <origin xyz="0 0 -0.25" rpy="0 0 0"/>
      <geometry><box size="0.08 0.08 0.5"/></geometry>
      <material name="base_grey"/>
    </visual>
  </link>

  <joint name="shoulder" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.5708" upper="1.5708" effort="10" velocity="3"/>
  </joint>

  <link name="link1">
    <inertial>
      <origin xyz="0.16 0 0" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.0003" ixy="0" ixz="0" iyy="0.0125" iyz="0" izz="0.0125"/>
    </inertial>
    <visual>
      <origin xyz="0.15 0 0" rpy="0 1.5708 0"/>
      <geometry><cylinder radius="0.02" length="0.30"/></geometry>
      <material name="link1_blue"/>
    </visual>
  </link>

  <joint name="elbow" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.30 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.5" upper="2.5" effort="5" velocity="3"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="0.125 0 0" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.004167" iyz="0" izz="0.004167"/>
    </inertial>
    <visual>
      <origin xyz="0.125 0 0" rpy="0 1.5708 0"/>
      <geometry><cylinder radius="0.015" length="0.25"/></geometry>
      <material name="link2_orange"/>
    </visual>
  </link>
</robot>
