<?xml version="1.0"?>
<!-- gazefg's simulated robot: a differential-drive base (two driven wheels, two frictionless casters)
     carrying three cameras on pan joints. The base link's origin is the midpoint of the wheel axle at
     axle height: it is the robot-frame origin (x forward, y left, z up) and the centre of rotation.
     Distances in metres. The pan joints' y offsets are rewritten by gazefg.sim.bullet for the configured
     baseline; the values here are the default (0.15 m between neighbours). -->
<robot name="gazefg_diffbot">
  <material name="body"><color rgba="0.25 0.3 0.4 1"/></material>
  <material name="tyre"><color rgba="0.1 0.1 0.1 1"/></material>
  <material name="camera"><color rgba="0.15 0.15 0.15 1"/></material>

  <link name="base_link">
    <inertial>
      <!-- the centre of mass sits ahead of the axle, so the robot rests on its wheels and the front
           caster (the rear caster, 3 mm higher, only stops it tipping back); pybullet reports the
           base pose at this inertial frame, gazefg converts it back to the link frame -->
      <origin xyz="0.03 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.03" ixy="0" ixz="0" iyy="0.04" iyz="0" izz="0.05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.03"/>
      <geometry><box size="0.30 0.20 0.08"/></geometry>
      <material name="body"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.03"/>
      <geometry><box size="0.30 0.20 0.08"/></geometry>
    </collision>
  </link>

  <link name="left_wheel">
    <contact><lateral_friction value="1.0"/></contact>
    <inertial><mass value="0.3"/><inertia ixx="2e-4" ixy="0" ixz="0" iyy="4e-4" iyz="0" izz="2e-4"/></inertial>
    <visual>
      <origin rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.05" length="0.03"/></geometry>
      <material name="tyre"/>
    </visual>
    <!-- a sphere touches the ground in one point on the wheel's mid-plane: the rolling radius and
         the track are exactly the nominal ones (a cylinder touches at its rims, with a margin) -->
    <collision>
      <geometry><sphere radius="0.05"/></geometry>
    </collision>
  </link>
  <joint name="left_wheel_joint" type="continuous">
    <parent link="base_link"/><child link="left_wheel"/>
    <origin xyz="0 0.13 0"/>
    <axis xyz="0 1 0"/>
  </joint>

  <link name="right_wheel">
    <contact><lateral_friction value="1.0"/></contact>
    <inertial><mass value="0.3"/><inertia ixx="2e-4" ixy="0" ixz="0" iyy="4e-4" iyz="0" izz="2e-4"/></inertial>
    <visual>
      <origin rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.05" length="0.03"/></geometry>
      <material name="tyre"/>
    </visual>
    <!-- a sphere touches the ground in one point on the wheel's mid-plane: the rolling radius and
         the track are exactly the nominal ones (a cylinder touches at its rims, with a margin) -->
    <collision>
      <geometry><sphere radius="0.05"/></geometry>
    </collision>
  </link>
  <joint name="right_wheel_joint" type="continuous">
    <parent link="base_link"/><child link="right_wheel"/>
    <origin xyz="0 -0.13 0"/>
    <axis xyz="0 1 0"/>
  </joint>

  <!-- casters: spheres without friction, so only the driven wheels decide the motion -->
  <link name="front_caster">
    <contact><lateral_friction value="0"/><rolling_friction value="0"/><spinning_friction value="0"/></contact>
    <inertial><mass value="0.05"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <visual><geometry><sphere radius="0.025"/></geometry><material name="tyre"/></visual>
    <collision><geometry><sphere radius="0.025"/></geometry></collision>
  </link>
  <joint name="front_caster_joint" type="fixed">
    <parent link="base_link"/><child link="front_caster"/>
    <origin xyz="0.12 0 -0.025"/>
  </joint>
  <link name="rear_caster">
    <contact><lateral_friction value="0"/><rolling_friction value="0"/><spinning_friction value="0"/></contact>
    <inertial><mass value="0.05"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <visual><geometry><sphere radius="0.025"/></geometry><material name="tyre"/></visual>
    <collision><geometry><sphere radius="0.025"/></geometry></collision>
  </link>
  <joint name="rear_caster_joint" type="fixed">
    <parent link="base_link"/><child link="rear_caster"/>
    <origin xyz="-0.12 0 -0.022"/>
  </joint>

  <!-- camera mast: cameras 0.40 m above the ground (0.35 m above the axle) -->
  <link name="mast">
    <inertial><mass value="0.2"/><inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-4"/></inertial>
    <visual>
      <origin xyz="-0.04 0 0.195"/>
      <geometry><box size="0.02 0.36 0.31"/></geometry>
      <material name="body"/>
    </visual>
  </link>
  <joint name="mast_joint" type="fixed">
    <parent link="base_link"/><child link="mast"/>
    <origin xyz="0 0 0"/>
  </joint>

  <!-- pan joints (z axis, CCW positive); a camera's optical centre is its link origin, on the axis,
       looking along the link's x axis -->
  <link name="left_camera">
    <inertial><mass value="0.05"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <visual>
      <origin xyz="-0.03 0 0"/>
      <geometry><box size="0.04 0.04 0.04"/></geometry>
      <material name="camera"/>
    </visual>
  </link>
  <joint name="left_pan" type="revolute">
    <parent link="mast"/><child link="left_camera"/>
    <origin xyz="0 0.15 0.35"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.75" upper="1.75" effort="2.0" velocity="3.0"/>
  </joint>

  <link name="middle_camera">
    <inertial><mass value="0.05"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <visual>
      <origin xyz="-0.03 0 0"/>
      <geometry><box size="0.04 0.04 0.04"/></geometry>
      <material name="camera"/>
    </visual>
  </link>
  <joint name="middle_pan" type="revolute">
    <parent link="mast"/><child link="middle_camera"/>
    <origin xyz="0 0 0.35"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.75" upper="1.75" effort="2.0" velocity="3.0"/>
  </joint>

  <link name="right_camera">
    <inertial><mass value="0.05"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <visual>
      <origin xyz="-0.03 0 0"/>
      <geometry><box size="0.04 0.04 0.04"/></geometry>
      <material name="camera"/>
    </visual>
  </link>
  <joint name="right_pan" type="revolute">
    <parent link="mast"/><child link="right_camera"/>
    <origin xyz="0 -0.15 0.35"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.75" upper="1.75" effort="2.0" velocity="3.0"/>
  </joint>
</robot>
