<?xml version="1.0"?>
<!-- A UR5-like 6-DoF arm for heatfields: kinematics from the public UR5 standard DH parameters
     (link i is the child frame of joint i = DH frame i-1 turned by q_i; tool0 = DH frame 6), position limits
     +-2 pi, velocity limits pi rad/s, collision shapes = heatfields' own capsule approximations. -->
<robot name="ur5">
  <link name="base_link">
    <collision><origin xyz="0 0 0.0275" rpy="0 0 0"/><geometry><cylinder radius="0.075" length="0.045000000000000005"/></geometry></collision>
  </link>
  <link name="shoulder_link">
    <collision><origin xyz="0 0 0.092" rpy="0 0 0"/><geometry><cylinder radius="0.06" length="0.054"/></geometry></collision>
  </link>
  <link name="upper_arm_link">
    <collision><origin xyz="-0.2125 0 0" rpy="0 1.5707963267948966 3.1415926535897931"/><geometry><cylinder radius="0.055" length="0.34500000000000003"/></geometry></collision>
  </link>
  <link name="forearm_link">
    <collision><origin xyz="-0.195 0 0" rpy="0 1.5707963267948966 3.1415926535897931"/><geometry><cylinder radius="0.045" length="0.32999999999999996"/></geometry></collision>
  </link>
  <link name="wrist_1_link">
    <collision><origin xyz="0 0 0.054575" rpy="0 0 0"/><geometry><cylinder radius="0.045" length="0.10915"/></geometry></collision>
  </link>
  <link name="wrist_2_link">
    <collision><origin xyz="0 0 0.047325" rpy="0 0 0"/><geometry><cylinder radius="0.042" length="0.094649999999999998"/></geometry></collision>
  </link>
  <link name="wrist_3_link">
    <collision><origin xyz="0 0 0.04115" rpy="0 0 0"/><geometry><cylinder radius="0.04" length="0.082299999999999998"/></geometry></collision>
  </link>
  <link name="tool0"/>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/><child link="shoulder_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.2831853071795862" upper="6.2831853071795862" velocity="3.1415926535897931" effort="150"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="shoulder_link"/><child link="upper_arm_link"/>
    <origin xyz="0 0 0.089159" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.2831853071795862" upper="6.2831853071795862" velocity="3.1415926535897931" effort="150"/>
  </joint>
  <joint name="joint3" type="revolute">
    <parent link="upper_arm_link"/><child link="forearm_link"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.2831853071795862" upper="6.2831853071795862" velocity="3.1415926535897931" effort="150"/>
  </joint>
  <joint name="joint4" type="revolute">
    <parent link="forearm_link"/><child link="wrist_1_link"/>
    <origin xyz="-0.39225 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.2831853071795862" upper="6.2831853071795862" velocity="3.1415926535897931" effort="150"/>
  </joint>
  <joint name="joint5" type="revolute">
    <parent link="wrist_1_link"/><child link="wrist_2_link"/>
    <origin xyz="0 0 0.10915" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.2831853071795862" upper="6.2831853071795862" velocity="3.1415926535897931" effort="150"/>
  </joint>
  <joint name="joint6" type="revolute">
    <parent link="wrist_2_link"/><child link="wrist_3_link"/>
    <origin xyz="0 0 0.09465" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.2831853071795862" upper="6.2831853071795862" velocity="3.1415926535897931" effort="150"/>
  </joint>
  <joint name="tool0_joint" type="fixed">
    <parent link="wrist_3_link"/><child link="tool0"/>
    <origin xyz="0 0 0.0823" rpy="0 0 0"/>
  </joint>
</robot>
