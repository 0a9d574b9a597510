<?xml version="1.0"?>
<!--
  Three-link planar point-foot biped of Lu et al. (2021), Table 1.

  Paper plane -> URDF frame: paper x (forward) = URDF +x, paper y (up) =
  URDF +z.  Every revolute axis is URDF -y, so a positive joint angle is a
  counter-clockwise rotation in the paper's x-y plane (see docs/conventions.md).

  Floating base (as the paper's Simscape model): two massless prismatic joints
  (forward, up) and one revolute joint (torso pitch theta) from the world; the
  base point is the hip.  Then hip (q1) and knee (q2).

  Centres of mass: the paper gives none; each link's CoM is at its midpoint on
  the link axis (torso: 0.20 m above the hip; thigh: 0.165 m below the hip;
  calf: 0.165 m below the knee).  Link inertias are Table 1's, about the
  sagittal axis, taken isotropic.

  Point foot: a sphere of radius 0.02 m centred at the calf tip (0.33 m below
  the knee), carried by the massless link "foot" (fixed joint).  The contact
  point is the sphere's lowest point.
-->
<robot name="point_foot_biped">
  <link name="world"/>

  <link name="base_x_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="base_x" type="prismatic">
    <parent link="world"/>
    <child link="base_x_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1000" upper="1000" effort="0" velocity="1000"/>
  </joint>

  <link name="base_z_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="base_z" type="prismatic">
    <parent link="base_x_link"/>
    <child link="base_z_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1000" upper="1000" effort="0" velocity="1000"/>
  </joint>

  <link name="torso">
    <inertial>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <mass value="15.6"/>
      <inertia ixx="0.49" ixy="0" ixz="0" iyy="0.49" iyz="0" izz="0.49"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <geometry><box size="0.08 0.16 0.40"/></geometry>
    </visual>
  </link>
  <joint name="theta" type="revolute">
    <parent link="base_z_link"/>
    <child link="torso"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-100" upper="100" effort="0" velocity="1000"/>
  </joint>

  <link name="thigh">
    <inertial>
      <origin xyz="0 0 -0.165" rpy="0 0 0"/>
      <mass value="6.8"/>
      <inertia ixx="0.11" ixy="0" ixz="0" iyy="0.11" iyz="0" izz="0.11"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.165" rpy="0 0 0"/>
      <geometry><box size="0.05 0.06 0.33"/></geometry>
    </visual>
  </link>
  <joint name="hip" type="revolute">
    <parent link="torso"/>
    <child link="thigh"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-100" upper="100" effort="1000" velocity="1000"/>
  </joint>

  <link name="calf">
    <inertial>
      <origin xyz="0 0 -0.165" rpy="0 0 0"/>
      <mass value="4.5"/>
      <inertia ixx="0.09" ixy="0" ixz="0" iyy="0.09" iyz="0" izz="0.09"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.165" rpy="0 0 0"/>
      <geometry><box size="0.04 0.05 0.33"/></geometry>
    </visual>
  </link>
  <joint name="knee" type="revolute">
    <parent link="thigh"/>
    <child link="calf"/>
    <origin xyz="0 0 -0.33" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-100" upper="100" effort="1000" velocity="1000"/>
  </joint>

  <link name="foot">
    <!-- massless; written out because PyBullet gives a link without <inertial> 1 kg -->
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.02"/></geometry>
    </visual>
    <collision>
      <geometry><sphere radius="0.02"/></geometry>
    </collision>
  </link>
  <joint name="foot_joint" type="fixed">
    <parent link="calf"/>
    <child link="foot"/>
    <origin xyz="0 0 -0.33" rpy="0 0 0"/>
  </joint>
</robot>
