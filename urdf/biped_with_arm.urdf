<?xml version="1.0"?>
<!--
  The Table 1 biped of Lu et al. (2021) with a one-degree-of-freedom arm on the torso: six
  coordinates, three actuators (hip, knee, shoulder).  Everything else is point_foot_biped.urdf:
  the same links, inertias, conventions (every revolute axis URDF -y, a positive angle
  counter-clockwise in the paper's plane) and the same sphere foot.

  The arm: a 2.0 kg, 0.50 m link on the shoulder joint at the top of the torso (0.40 m above the
  hip), its CoM at its midpoint, inertia m L^2 / 12 about the pitch axis, isotropic.  At shoulder
  angle 0 it hangs down along the torso.
-->
<robot name="biped_with_arm">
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

  <link name="arm">
    <inertial>
      <origin xyz="0 0 -0.25" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.0416667" ixy="0" ixz="0" iyy="0.0416667" iyz="0" izz="0.0416667"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.25" rpy="0 0 0"/>
      <geometry><box size="0.04 0.04 0.50"/></geometry>
    </visual>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="torso"/>
    <child link="arm"/>
    <origin xyz="0 0 0.40" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-100" upper="100" effort="1000" velocity="1000"/>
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
