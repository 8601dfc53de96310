<?xml version="1.0"?>
<!-- The two-axis part positioner of ROS-Industrial industrial_calibration's kinematic calibration
     example, written for dhcal from the facts of that example's createTwoAxisPositioner()
     (see SOURCE.md, "The nominal chain"): DH rows [d, theta, r, alpha] with Tz(d) Rz(theta) Tx(r)
     Rx(alpha): joint 1 [0, 0, 0, -pi/2], joint 2 [-0.475, -pi/2, 0, 0], both revolute; the chain's
     base at (2.2, 0, 1.6) m turned +90 deg about x in the positioner's mount frame. No joint limits
     are stated, so both joints are continuous. The target's nominal place on the last link, the
     example's initial guess (0.17, -0.65, 0.5) m, is the session's measured point. -->
<robot name="two_axis_positioner">
  <link name="positioner_mount"/>
  <link name="link_1"/>
  <link name="link_1_alpha"/>
  <link name="link_2"/>
  <joint name="joint_1" type="continuous">
    <parent link="positioner_mount"/>
    <child link="link_1"/>
    <origin xyz="2.2 0 1.6" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <!-- joint 1's alpha = -pi/2 -->
  <joint name="link_1_alpha" type="fixed">
    <parent link="link_1"/>
    <child link="link_1_alpha"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
  </joint>
  <!-- joint 2's d = -0.475 m and theta = -pi/2 -->
  <joint name="joint_2" type="continuous">
    <parent link="link_1_alpha"/>
    <child link="link_2"/>
    <origin xyz="0 0 -0.475" rpy="0 0 -1.5707963267948966"/>
    <axis xyz="0 0 1"/>
  </joint>
</robot>
