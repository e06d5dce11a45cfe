<?xml version="1.0"?>
<!-- Franka Emika Panda for heatfields: kinematics from the published modified DH parameters
     (frames coincide with the DH frames), joint position / velocity / acceleration / jerk limits from
     the public Franka control-parameter documentation, collision shapes = heatfields' own capsule
     approximations (cylinders read as capsules). No manufacturer meshes. -->
<robot name="franka_panda" xmlns:heatfields="https://heatfields.invalid/urdf">
  <link name="panda_link0">
    <collision><origin xyz="-0.025 0 0.095" rpy="0 0.50709850439233684 0"/><geometry><cylinder radius="0.07" length="0.10295630140987001"/></geometry></collision>
  </link>
  <link name="panda_link1">
    <collision><origin xyz="0 0 -0.11" rpy="0 0 0"/><geometry><cylinder radius="0.06" length="0.16"/></geometry></collision>
  </link>
  <link name="panda_link2">
    <collision><origin xyz="0 -0.075 0" rpy="0 1.5707963267948966 -1.5707963267948966"/><geometry><cylinder radius="0.06" length="0.14999999999999999"/></geometry></collision>
  </link>
  <link name="panda_link3">
    <collision><origin xyz="0 0 -0.09" rpy="0 0 0"/><geometry><cylinder radius="0.055" length="0.14000000000000001"/></geometry></collision>
    <collision><origin xyz="0.05125 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.055" length="0.0625"/></geometry></collision>
  </link>
  <link name="panda_link4">
    <collision><origin xyz="-0.04125 0.05 0" rpy="0 1.5707963267948966 2.2605963715285045"/><geometry><cylinder radius="0.055" length="0.12963892162464175"/></geometry></collision>
  </link>
  <link name="panda_link5">
    <collision><origin xyz="0 0 -0.25" rpy="0 0 0"/><geometry><cylinder radius="0.06" length="0.099999999999999978"/></geometry></collision>
    <collision><origin xyz="0 0.0675 -0.095" rpy="0 0.11487660541689845 1.5707963267948966"/><geometry><cylinder radius="0.04" length="0.130862523283024"/></geometry></collision>
  </link>
  <link name="panda_link6">
    <collision><origin xyz="0 0 -0.015" rpy="0 0 0"/><geometry><cylinder radius="0.055" length="0.050000000000000003"/></geometry></collision>
    <collision><origin xyz="0.059 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.045" length="0.057999999999999996"/></geometry></collision>
  </link>
  <link name="panda_link7">
    <collision><origin xyz="0 0 0.0375" rpy="0 0 0"/><geometry><cylinder radius="0.045" length="0.095000000000000001"/></geometry></collision>
  </link>
  <link name="panda_link8"/>
  <joint name="panda_joint1" type="revolute">
    <parent link="panda_link0"/><child link="panda_link1"/>
    <origin xyz="0 0 0.333" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.175" effort="87"><heatfields:limits acceleration="15" jerk="7500"/></limit>
  </joint>
  <joint name="panda_joint2" type="revolute">
    <parent link="panda_link1"/><child link="panda_link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.7628" upper="1.7628" velocity="2.175" effort="87"><heatfields:limits acceleration="7.5" jerk="3750"/></limit>
  </joint>
  <joint name="panda_joint3" type="revolute">
    <parent link="panda_link2"/><child link="panda_link3"/>
    <origin xyz="0 -0.316 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.175" effort="87"><heatfields:limits acceleration="10" jerk="5000"/></limit>
  </joint>
  <joint name="panda_joint4" type="revolute">
    <parent link="panda_link3"/><child link="panda_link4"/>
    <origin xyz="0.0825 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.0718" upper="-0.0698" velocity="2.175" effort="87"><heatfields:limits acceleration="12.5" jerk="6250"/></limit>
  </joint>
  <joint name="panda_joint5" type="revolute">
    <parent link="panda_link4"/><child link="panda_link5"/>
    <origin xyz="-0.0825 0.384 0" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.61" effort="87"><heatfields:limits acceleration="15" jerk="7500"/></limit>
  </joint>
  <joint name="panda_joint6" type="revolute">
    <parent link="panda_link5"/><child link="panda_link6"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-0.0175" upper="3.7525" velocity="2.61" effort="87"><heatfields:limits acceleration="20" jerk="10000"/></limit>
  </joint>
  <joint name="panda_joint7" type="revolute">
    <parent link="panda_link6"/><child link="panda_link7"/>
    <origin xyz="0.088 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.61" effort="87"><heatfields:limits acceleration="20" jerk="10000"/></limit>
  </joint>
  <joint name="panda_joint8" type="fixed">
    <parent link="panda_link7"/><child link="panda_link8"/>
    <origin xyz="0 0 0.107" rpy="0 0 0"/>
  </joint>
</robot>
