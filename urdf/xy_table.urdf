<?xml version="1.0"?>
<!--
  XY table of Jung, Lee, Kim & Han (2015): two ball-screw axes, X carrying Y.
  Units SI. Sources and reasons for every number:
  * Drives: Mitsubishi HF-KP23 (200 W, X) and HF-KP13 (100 W, Y) with MR-J3 amplifiers,
    10 mm lead ball screws (paper, Table 1). Peak torques 1.91 N·m (KP23) and
    0.95 N·m (KP13) from the HF-KP catalogue (3 × rated 0.64 / 0.32 N·m);
    through a 10 mm lead, F = 2π T / L gives 1200 N (X) and 597 N (Y): the effort limits.
  * Speed: rated 3000 rpm × 10 mm = 0.5 m/s: the velocity limits.
  * Travel ±0.1 m: a bench XY stage of this class has 200 mm strokes; the paper moves ±2 mm.
  * Moving masses: X carriage 6.0 kg (aluminium saddle, ball nut, rails' blocks, plus the
    Y motor and Y screw it carries); Y carriage 3.0 kg (table top, ball nut, blocks).
  * The reflected rotor + screw inertia (armature) lives in robots/xy_table.toml.
  * Link rotational inertias do not enter the dynamics of prismatic axes; they are the
    solid-box values of the visual blocks so the file stays physically consistent.
-->
<robot name="xy_table">
  <material name="base_grey"><color rgba="0.35 0.35 0.38 1"/></material>
  <material name="x_blue"><color rgba="0.20 0.40 0.80 1"/></material>
  <material name="y_orange"><color rgba="0.95 0.55 0.15 1"/></material>

  <link name="base">
    <visual>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <geometry><box size="0.40 0.40 0.02"/></geometry>
      <material name="base_grey"/>
    </visual>
  </link>

  <joint name="x" type="prismatic">
    <parent link="base"/>
    <child link="x_carriage"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.1" upper="0.1" effort="1200" velocity="0.5"/>
  </joint>

  <link name="x_carriage">
    <inertial>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <mass value="6.0"/>
      <!-- solid box 0.12 x 0.36 x 0.03 m -->
      <inertia ixx="0.0652" ixy="0" ixz="0" iyy="0.00765" iyz="0" izz="0.0720"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <geometry><box size="0.12 0.36 0.03"/></geometry>
      <material name="x_blue"/>
    </visual>
  </link>

  <joint name="y" type="prismatic">
    <parent link="x_carriage"/>
    <child link="y_carriage"/>
    <origin xyz="0 0 0.03" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.1" upper="0.1" effort="597" velocity="0.5"/>
  </joint>

  <link name="y_carriage">
    <inertial>
      <origin xyz="0 0 0.0125" rpy="0 0 0"/>
      <mass value="3.0"/>
      <!-- solid box 0.16 x 0.12 x 0.025 m -->
      <inertia ixx="0.00376" ixy="0" ixz="0" iyy="0.00656" iyz="0" izz="0.0100"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0125" rpy="0 0 0"/>
      <geometry><box size="0.16 0.12 0.025"/></geometry>
      <material name="y_orange"/>
    </visual>
  </link>
</robot>
