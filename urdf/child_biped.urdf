<?xml version="1.0"?>
<!--
  The Table 1 biped of Lu et al. (2021) at child size: every length 0.7 times, every mass 0.5
  times, every inertia 0.5 * 0.7^2 = 0.245 times Table 1's (13.45 kg in all; torso 0.28 m, thigh
  and calf 0.231 m), the foot sphere 0.014 m.  Same joints, conventions and link-midpoint CoMs as
  point_foot_biped.urdf (every revolute axis URDF -y, a positive angle counter-clockwise in the
  paper's plane).
-->
<robot name="child_biped">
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
      <origin xyz="0 0 0.14" rpy="0 0 0"/>
      <mass value="7.8"/>
      <inertia ixx="0.12005" ixy="0" ixz="0" iyy="0.12005" iyz="0" izz="0.12005"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.14" rpy="0 0 0"/>
      <geometry><box size="0.056 0.112 0.28"/></geometry>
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
      <origin xyz="0 0 -0.1155" rpy="0 0 0"/>
      <mass value="3.4"/>
      <inertia ixx="0.02695" ixy="0" ixz="0" iyy="0.02695" iyz="0" izz="0.02695"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.1155" rpy="0 0 0"/>
      <geometry><box size="0.035 0.042 0.231"/></geometry>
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
      <origin xyz="0 0 -0.1155" rpy="0 0 0"/>
      <mass value="2.25"/>
      <inertia ixx="0.02205" ixy="0" ixz="0" iyy="0.02205" iyz="0" izz="0.02205"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.1155" rpy="0 0 0"/>
      <geometry><box size="0.028 0.035 0.231"/></geometry>
    </visual>
  </link>
  <joint name="knee" type="revolute">
    <parent link="thigh"/>
    <child link="calf"/>
    <origin xyz="0 0 -0.231" rpy="0 0 0"/>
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
      <geometry><sphere radius="0.014"/></geometry>
    </visual>
    <collision>
      <geometry><sphere radius="0.014"/></geometry>
    </collision>
  </link>
  <joint name="foot_joint" type="fixed">
    <parent link="calf"/>
    <child link="foot"/>
    <origin xyz="0 0 -0.231" rpy="0 0 0"/>
  </joint>
</robot>
