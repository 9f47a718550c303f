<?xml version="1.0"?>
<!--
  Kinova Gen3 7-DoF (vision bracelet) with a two-finger parallel gripper.

  Kinematics, inertias and limits are Kinova's published numbers (ros_kortex,
  GEN3-7DOF-VISION_ARM_URDF_V12, BSD-3-Clause). Geometry is primitive shapes only:
  the arm tubes are cylinders of roughly the real link diameter, the gripper is a box palm
  with two box fingers. Units: metres, kilograms, radians.

  Gripper (in end_effector_link): palm z in [0, 0.075]; fingers z in [0.075, 0.125], their
  inner faces at x = +q (left) and x = -q (right), q in [0, 0.0425]; tool_frame at z = 0.120.
-->
<robot name="gen3_gripper">
  <material name="arm_grey">
    <color rgba="0.753 0.753 0.753 1"/>
  </material>
  <material name="gripper_dark">
    <color rgba="0.2 0.2 0.2 1"/>
  </material>
  <material name="pad_black">
    <color rgba="0.05 0.05 0.05 1"/>
  </material>

  <!-- ============================== arm ============================== -->
  <link name="base_link">
    <inertial>
      <origin xyz="-0.000648 -0.000166 0.084487" rpy="0 0 0"/>
      <mass value="1.697"/>
      <inertia ixx="0.004622" ixy="9E-06" ixz="6E-05" iyy="0.004495" iyz="9E-06" izz="0.002079"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.05" length="0.15"/>
      </geometry>
      <material name="arm_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.05" length="0.15"/>
      </geometry>
    </collision>
  </link>

  <link name="shoulder_link">
    <inertial>
      <origin xyz="-2.3E-05 -0.010364 -0.07336" rpy="0 0 0"/>
      <mass value="1.3773"/>
      <inertia ixx="0.00457" ixy="1E-06" ixz="2E-06" iyy="0.004831" iyz="0.000448" izz="0.001409"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.07" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.046" length="0.12"/>
      </geometry>
      <material name="arm_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.07" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.046" length="0.12"/>
      </geometry>
    </collision>
  </link>

  <joint name="joint_1" type="continuous">
    <origin xyz="0 0 0.15643" rpy="3.1416 2.7629E-18 -4.9305E-36"/>
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <axis xyz="0 0 1"/>
    <limit effort="39" velocity="1.3963"/>
  </joint>

  <link name="half_arm_1_link">
    <inertial>
      <origin xyz="-4.4E-05 -0.09958 -0.013278" rpy="0 0 0"/>
      <mass value="1.1636"/>
      <inertia ixx="0.011088" ixy="5E-06" ixz="0" iyy="0.001072" iyz="-0.000691" izz="0.011255"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.105 -0.006" rpy="1.5708 0 0"/>
      <geometry>
        <cylinder radius="0.045" length="0.2"/>
      </geometry>
      <material name="arm_grey"/>
    </visual>
    <collision>
      <origin xyz="0 -0.105 -0.006" rpy="1.5708 0 0"/>
      <geometry>
        <cylinder radius="0.045" length="0.2"/>
      </geometry>
    </collision>
  </link>

  <joint name="joint_2" type="revolute">
    <origin xyz="0 0.005375 -0.12838" rpy="1.5708 2.1343E-17 -1.1102E-16"/>
    <parent link="shoulder_link"/>
    <child link="half_arm_1_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.24" upper="2.24" effort="39" velocity="1.3963"/>
  </joint>

  <link name="half_arm_2_link">
    <inertial>
      <origin xyz="-4.4E-05 -0.006641 -0.117892" rpy="0 0 0"/>
      <mass value="1.1636"/>
      <inertia ixx="0.010932" ixy="0" ixz="-7E-06" iyy="0.011127" iyz="0.000606" izz="0.001043"/>
    </inertial>
    <visual>
      <origin xyz="0 0.006 -0.105" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.045" length="0.2"/>
      </geometry>
      <material name="arm_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0.006 -0.105" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.045" length="0.2"/>
      </geometry>
    </collision>
  </link>

  <joint name="joint_3" type="continuous">
    <origin xyz="0 -0.21038 -0.006375" rpy="-1.5708 1.2326E-32 -2.9122E-16"/>
    <parent link="half_arm_1_link"/>
    <child link="half_arm_2_link"/>
    <axis xyz="0 0 1"/>
    <limit effort="39" velocity="1.3963"/>
  </joint>

  <link name="forearm_link">
    <inertial>
      <origin xyz="-1.8E-05 -0.075478 -0.015006" rpy="0 0 0"/>
      <mass value="0.9302"/>
      <inertia ixx="0.008147" ixy="-1E-06" ixz="0" iyy="0.000631" iyz="-0.0005" izz="0.008316"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.104 -0.006" rpy="1.5708 0 0"/>
      <geometry>
        <cylinder radius="0.04" length="0.19"/>
      </geometry>
      <material name="arm_grey"/>
    </visual>
    <collision>
      <origin xyz="0 -0.104 -0.006" rpy="1.5708 0 0"/>
      <geometry>
        <cylinder radius="0.04" length="0.19"/>
      </geometry>
    </collision>
  </link>

  <joint name="joint_4" type="revolute">
    <origin xyz="0 0.006375 -0.21038" rpy="1.5708 -6.6954E-17 -1.6653E-16"/>
    <parent link="half_arm_2_link"/>
    <child link="forearm_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.57" upper="2.57" effort="39" velocity="1.3963"/>
  </joint>

  <link name="spherical_wrist_1_link">
    <inertial>
      <origin xyz="1E-06 -0.009432 -0.063883" rpy="0 0 0"/>
      <mass value="0.6781"/>
      <inertia ixx="0.001596" ixy="0" ixz="0" iyy="0.001607" iyz="0.000256" izz="0.000399"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.053" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.04" length="0.1"/>
      </geometry>
      <material name="arm_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.053" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.04" length="0.1"/>
      </geometry>
    </collision>
  </link>

  <joint name="joint_5" type="continuous">
    <origin xyz="0 -0.20843 -0.006375" rpy="-1.5708 2.2204E-16 -6.373E-17"/>
    <parent link="forearm_link"/>
    <child link="spherical_wrist_1_link"/>
    <axis xyz="0 0 1"/>
    <limit effort="9" velocity="1.2218"/>
  </joint>

  <link name="spherical_wrist_2_link">
    <inertial>
      <origin xyz="1E-06 -0.045483 -0.00965" rpy="0 0 0"/>
      <mass value="0.6781"/>
      <inertia ixx="0.001641" ixy="0" ixz="0" iyy="0.00041" iyz="-0.000278" izz="0.001641"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.053 0" rpy="1.5708 0 0"/>
      <geometry>
        <cylinder radius="0.04" length="0.1"/>
      </geometry>
      <material name="arm_grey"/>
    </visual>
    <collision>
      <origin xyz="0 -0.053 0" rpy="1.5708 0 0"/>
      <geometry>
        <cylinder radius="0.04" length="0.1"/>
      </geometry>
    </collision>
  </link>

  <joint name="joint_6" type="revolute">
    <origin xyz="0 0.00017505 -0.10593" rpy="1.5708 9.2076E-28 -8.2157E-15"/>
    <parent link="spherical_wrist_1_link"/>
    <child link="spherical_wrist_2_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.09" upper="2.09" effort="9" velocity="1.2218"/>
  </joint>

  <link name="bracelet_link">
    <inertial>
      <origin xyz="-0.000281 -0.011402 -0.029798" rpy="0 0 0"/>
      <mass value="0.5006"/>
      <inertia ixx="0.000587" ixy="3E-06" ixz="3E-06" iyy="0.000369" iyz="0.000118" izz="0.000609"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.03" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.045" length="0.06"/>
      </geometry>
      <material name="arm_grey"/>
    </visual>
    <!-- vision module housing, around the colour camera -->
    <visual>
      <origin xyz="0 -0.05 -0.045" rpy="0 0 0"/>
      <geometry>
        <box size="0.06 0.03 0.03"/>
      </geometry>
      <material name="gripper_dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.03" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.045" length="0.06"/>
      </geometry>
    </collision>
    <collision>
      <origin xyz="0 -0.05 -0.045" rpy="0 0 0"/>
      <geometry>
        <box size="0.06 0.03 0.03"/>
      </geometry>
    </collision>
  </link>

  <joint name="joint_7" type="continuous">
    <origin xyz="0 -0.10593 -0.00017505" rpy="-1.5708 -5.5511E-17 9.6396E-17"/>
    <parent link="spherical_wrist_2_link"/>
    <child link="bracelet_link"/>
    <axis xyz="0 0 1"/>
    <limit effort="9" velocity="1.2218"/>
  </joint>

  <!-- Frame links carry a tiny mass: pybullet would otherwise give them 1 kg. -->
  <link name="end_effector_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1e-4"/>
      <inertia ixx="1e-8" ixy="0" ixz="0" iyy="1e-8" iyz="0" izz="1e-8"/>
    </inertial>
  </link>

  <joint name="end_effector" type="fixed">
    <origin xyz="0 0 -0.0615250000000001" rpy="3.14159265358979 1.09937075168372E-32 0"/>
    <parent link="bracelet_link"/>
    <child link="end_effector_link"/>
    <axis xyz="0 0 0"/>
  </joint>

  <!-- Treated as the optical frame: z along the view, which is the approach direction. -->
  <link name="camera_color_frame">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1e-4"/>
      <inertia ixx="1e-8" ixy="0" ixz="0" iyy="1e-8" iyz="0" izz="1e-8"/>
    </inertial>
  </link>

  <joint name="color_module" type="fixed">
    <origin xyz="0 0.05639 -0.00305" rpy="3.14159265358979 3.14159265358979 0"/>
    <parent link="end_effector_link"/>
    <child link="camera_color_frame"/>
  </joint>

  <!-- ============================ gripper ============================ -->
  <!-- Palm 0.8 kg + two 0.05 kg fingers = 0.9 kg. -->
  <link name="gripper_base_link">
    <inertial>
      <origin xyz="0 0 0.0375" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="4.8167e-4" ixy="0" ixz="0" iyy="1.18167e-3" iyz="0" izz="9.1333e-4"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0375" rpy="0 0 0"/>
      <geometry>
        <box size="0.110 0.040 0.075"/>
      </geometry>
      <material name="gripper_dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0375" rpy="0 0 0"/>
      <geometry>
        <box size="0.110 0.040 0.075"/>
      </geometry>
    </collision>
  </link>

  <!-- A force/torque sensor is enabled on this joint in simulation. -->
  <joint name="gripper_mount" type="fixed">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="end_effector_link"/>
    <child link="gripper_base_link"/>
  </joint>

  <link name="finger_left_link">
    <inertial>
      <origin xyz="0.005 0 0.025" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="1.2083e-5" ixy="0" ixz="0" iyy="1.0833e-5" iyz="0" izz="2.0833e-6"/>
    </inertial>
    <visual>
      <origin xyz="0.005 0 0.025" rpy="0 0 0"/>
      <geometry>
        <box size="0.010 0.020 0.050"/>
      </geometry>
      <material name="pad_black"/>
    </visual>
    <collision>
      <origin xyz="0.005 0 0.025" rpy="0 0 0"/>
      <geometry>
        <box size="0.010 0.020 0.050"/>
      </geometry>
    </collision>
  </link>

  <!-- Joint frame on the palm face; q = 0 puts the inner pad face at x = 0. -->
  <joint name="finger_left_joint" type="prismatic">
    <origin xyz="0 0 0.075" rpy="0 0 0"/>
    <parent link="gripper_base_link"/>
    <child link="finger_left_link"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="0.0425" effort="235" velocity="0.1"/>
  </joint>

  <link name="finger_right_link">
    <inertial>
      <origin xyz="-0.005 0 0.025" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="1.2083e-5" ixy="0" ixz="0" iyy="1.0833e-5" iyz="0" izz="2.0833e-6"/>
    </inertial>
    <visual>
      <origin xyz="-0.005 0 0.025" rpy="0 0 0"/>
      <geometry>
        <box size="0.010 0.020 0.050"/>
      </geometry>
      <material name="pad_black"/>
    </visual>
    <collision>
      <origin xyz="-0.005 0 0.025" rpy="0 0 0"/>
      <geometry>
        <box size="0.010 0.020 0.050"/>
      </geometry>
    </collision>
  </link>

  <joint name="finger_right_joint" type="prismatic">
    <origin xyz="0 0 0.075" rpy="0 0 0"/>
    <parent link="gripper_base_link"/>
    <child link="finger_right_link"/>
    <axis xyz="-1 0 0"/>
    <limit lower="0" upper="0.0425" effort="235" velocity="0.1"/>
  </joint>

  <!-- Tool point between the finger pads: z = approach, x = closing axis. -->
  <link name="tool_frame">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1e-4"/>
      <inertia ixx="1e-8" ixy="0" ixz="0" iyy="1e-8" iyz="0" izz="1e-8"/>
    </inertial>
  </link>

  <joint name="tool_frame_joint" type="fixed">
    <origin xyz="0 0 0.120" rpy="0 0 0"/>
    <parent link="end_effector_link"/>
    <child link="tool_frame"/>
  </joint>
</robot>
