<?xml version="1.0"?>
<!--
  gbc_mj built-in H1-class humanoid, 19 dof (the project's own description; see NOTICE for the published
  Unitree H1 figures it uses: joint origins, axes, limits, velocity/effort limits, link masses and COMs).
  Collision geometry is primitive only (boxes, capsules, spheres, cylinders) and is laid out so that no two
  non-adjacent links touch in the zero pose or the default standing pose (robot.toml).
  Left and right limbs come from one macro each: reflect = +1 (left) or -1 (right) mirrors y, the roll
  angles of joint origins, and the limits of roll/yaw joints.
  The hip yaw motor link carries a mass but no collision geometry: it sits inside the pelvis envelope.
  The published foot is a 0.03 m wide blade; this sole is 0.06 m wide (same length and sole height) so that
  the standing pose has a usable support polygon. The fixed sensor links (IMU, cameras, lidar) are omitted.
-->
<robot name="h1" xmlns:xacro="http://www.ros.org/wiki/xacro">

  <xacro:include filename="../common/primitives.xacro"/>

  <!-- Revolute joint whose (lower, upper) mirror to (-upper, -lower) on the right side (roll/yaw axes). -->
  <xacro:macro name="h1_mjoint" params="name parent child xyz rpy:='0 0 0' axis lo hi reflect effort velocity">
    <xacro:gbc_joint name="${name}" parent="${parent}" child="${child}" xyz="${xyz}" rpy="${rpy}" axis="${axis}"
        lower="${lo if reflect > 0 else -hi}" upper="${hi if reflect > 0 else -lo}"
        effort="${effort}" velocity="${velocity}"/>
  </xacro:macro>

  <!-- ===================================== pelvis ===================================== -->
  <link name="pelvis">
    <xacro:gbc_inertial m="5.983" com="-0.0004 3.7e-05 -0.046864" ixx="0.049168411" iyy="0.009025844" izz="0.053155891"/>
    <xacro:gbc_box name="pelvis_box" sx="0.14" sy="0.22" sz="0.10" x="0" y="0" z="-0.04"/>
  </link>

  <!-- ======================================= leg ====================================== -->
  <xacro:macro name="h1_leg" params="side reflect">
    <xacro:h1_mjoint name="${side}_hip_yaw_joint" parent="pelvis" child="${side}_hip_yaw_link"
        xyz="0 ${reflect*0.0875} -0.1742" axis="0 0 1" lo="-0.43" hi="0.43" reflect="${reflect}" effort="200" velocity="23"/>
    <link name="${side}_hip_yaw_link">
      <xacro:gbc_inertial m="2.965" com="-0.061433 ${reflect*0.000017} 0.007627" ixx="0.005321009" iyy="0.005017692" izz="0.004100851"/>
      <xacro:gbc_visual name="${side}_hip_yaw_motor" xyz="-0.067 0 0" rpy="0 0 0" material="gbc_dark">
        <cylinder radius="0.055" length="0.07"/>
      </xacro:gbc_visual>
    </link>

    <xacro:h1_mjoint name="${side}_hip_roll_joint" parent="${side}_hip_yaw_link" child="${side}_hip_roll_link"
        xyz="0.039468 0 0" axis="1 0 0" lo="-0.43" hi="0.43" reflect="${reflect}" effort="200" velocity="23"/>
    <link name="${side}_hip_roll_link">
      <xacro:gbc_inertial m="2.715" com="-0.005276 ${-reflect*0.013573} 4e-06" ixx="0.003080049" iyy="0.004367226" izz="0.003475582"/>
      <xacro:gbc_sphere name="${side}_hip_roll_motor" r="0.055" x="0" y="0" z="0" material="gbc_dark"/>
    </link>

    <xacro:gbc_joint name="${side}_hip_pitch_joint" parent="${side}_hip_roll_link" child="${side}_hip_pitch_link"
        xyz="0 ${reflect*0.11536} 0" axis="0 1 0" lower="-3.14" upper="2.53" effort="200" velocity="23"/>
    <link name="${side}_hip_pitch_link">
      <xacro:gbc_inertial m="4.953" com="0.007636 ${-reflect*0.029298} -0.08267" ixx="0.096268791" iyy="0.095311563" izz="0.008309394"/>
      <!-- Thigh: fitted to Unitree's link mesh below the hip motor (z -0.32 .. -0.07: x -0.006 .. 0.060,
           y -0.039 .. 0.026 on the left), validation/reports/collision_primitives.md; the earlier r = 0.055
           capsule on the joint axis reached 2.5 cm past the mesh's outer side and 5 cm past its back. -->
      <xacro:gbc_capsule name="${side}_thigh" r="0.033" x0="0.027" y0="${-reflect*0.0065}" z0="-0.07" x1="0.027" y1="${-reflect*0.0065}" z1="-0.36"/>
    </link>

    <xacro:gbc_joint name="${side}_knee_joint" parent="${side}_hip_pitch_link" child="${side}_knee_link"
        xyz="0 0 -0.4" axis="0 1 0" lower="-0.26" upper="2.05" effort="300" velocity="14"/>
    <link name="${side}_knee_link">
      <xacro:gbc_inertial m="2.824" com="0.003406 ${-reflect*0.005279} -0.143702" ixx="0.023792186" iyy="0.024505066" izz="0.003235744"/>
      <xacro:gbc_capsule name="${side}_shank" r="0.045" x0="0" y0="0" z0="-0.04" x1="0" y1="0" z1="-0.33"/>
    </link>

    <xacro:gbc_joint name="${side}_ankle_joint" parent="${side}_knee_link" child="${side}_ankle_link"
        xyz="0 0 -0.4" axis="0 1 0" lower="-0.87" upper="0.52" effort="40" velocity="9"/>
    <link name="${side}_ankle_link">
      <xacro:gbc_inertial m="0.725" com="0.042537 0 -0.041674" ixx="0.000236702" iyy="0.003296133" izz="0.003145554"/>
      <!-- Sole: bottom face 0.062 m below the ankle axis (as the published foot box), 0.28 x 0.06 m. -->
      <xacro:gbc_box name="${side}_foot_sole" sx="0.28" sy="0.06" sz="0.042" x="0.05" y="0" z="-0.041" material="gbc_sole"/>
    </link>
  </xacro:macro>

  <xacro:h1_leg side="left" reflect="1"/>
  <xacro:h1_leg side="right" reflect="-1"/>

  <!-- ====================================== torso ===================================== -->
  <xacro:gbc_joint name="torso_joint" parent="pelvis" child="torso_link"
      xyz="0 0 0" axis="0 0 1" lower="-2.35" upper="2.35" effort="200" velocity="23"/>
  <link name="torso_link">
    <xacro:gbc_inertial m="17.789" com="0.000489 0.002797 0.20484" ixx="0.4873" iyy="0.40963" izz="0.12785"/>
    <xacro:gbc_box name="torso_box" sx="0.17" sy="0.26" sz="0.36" x="0.015" y="0" z="0.23"/>
    <!-- narrower upper chest between the shoulders, so raised arms clear the torso -->
    <xacro:gbc_box name="chest_top" sx="0.14" sy="0.16" sz="0.08" x="0.015" y="0" z="0.45"/>
    <xacro:gbc_capsule name="neck" r="0.04" x0="0.01" y0="0" z0="0.48" x1="0.02" y1="0" z1="0.55" material="gbc_dark"/>
    <xacro:gbc_sphere name="head" r="0.1" x="0.03" y="0" z="0.64"/>
  </link>

  <!-- ======================================= arm ====================================== -->
  <xacro:macro name="h1_arm" params="side reflect">
    <xacro:gbc_joint name="${side}_shoulder_pitch_joint" parent="torso_link" child="${side}_shoulder_pitch_link"
        xyz="0.0055 ${reflect*0.15535} 0.42999" rpy="${reflect*0.43633} 0 0" axis="0 1 0"
        lower="-2.87" upper="2.87" effort="40" velocity="9"/>
    <link name="${side}_shoulder_pitch_link">
      <xacro:gbc_inertial m="1.142" com="0.005045 ${reflect*0.053657} -0.015715" ixx="0.0012985" iyy="0.00087279" izz="0.00097338"/>
      <xacro:gbc_cylinder_y name="${side}_shoulder_pitch_motor" r="0.04" length="0.05" x="0" y="${reflect*0.045}" z="-0.01"/>
    </link>

    <xacro:h1_mjoint name="${side}_shoulder_roll_joint" parent="${side}_shoulder_pitch_link" child="${side}_shoulder_roll_link"
        xyz="-0.0055 ${reflect*0.0565} -0.0165" rpy="${-reflect*0.43633} 0 0" axis="1 0 0" lo="-0.34" hi="3.11"
        reflect="${reflect}" effort="40" velocity="9"/>
    <link name="${side}_shoulder_roll_link">
      <xacro:gbc_inertial m="0.852" com="0.000679 ${reflect*0.00115} -0.094076" ixx="0.0015742" iyy="0.0016973" izz="0.0010183"/>
      <xacro:gbc_capsule name="${side}_shoulder_roll_motor" r="0.045" x0="0" y0="0" z0="-0.025" x1="0" y1="0" z1="-0.085" material="gbc_dark"/>
    </link>

    <xacro:h1_mjoint name="${side}_shoulder_yaw_joint" parent="${side}_shoulder_roll_link" child="${side}_shoulder_yaw_link"
        xyz="0 0 -0.1343" axis="0 0 1" lo="-1.3" hi="4.45" reflect="${reflect}" effort="18" velocity="20"/>
    <link name="${side}_shoulder_yaw_link">
      <xacro:gbc_inertial m="0.862" com="0.01365 ${reflect*0.002767} -0.16266" ixx="0.003664" iyy="0.0040789" izz="0.00066383"/>
      <!-- r = 0.03: the link mesh is 0.030 either side laterally (0.04 reached 1 cm past it). -->
      <xacro:gbc_capsule name="${side}_upper_arm" r="0.03" x0="0.005" y0="0" z0="-0.03" x1="0.015" y1="0" z1="-0.17"/>
    </link>

    <xacro:gbc_joint name="${side}_elbow_joint" parent="${side}_shoulder_yaw_link" child="${side}_elbow_link"
        xyz="0.0185 0 -0.198" axis="0 1 0" lower="-1.25" upper="2.61" effort="18" velocity="20"/>
    <link name="${side}_elbow_link">
      <xacro:gbc_inertial m="0.745" com="0.164862 ${reflect*0.000118} -0.015734" ixx="0.00042388" iyy="0.0060062" izz="0.0060023"/>
      <!-- forearm r = 0.03 and hand r = 0.031: the link mesh is 0.030-0.031 either side laterally up to its end
           at x = 0.27 (0.035 / 0.042 reached 0.5 / 1.1 cm past it). -->
      <xacro:gbc_capsule name="${side}_forearm" r="0.03" x0="0.02" y0="0" z0="-0.005" x1="0.20" y1="0" z1="-0.015"/>
      <xacro:gbc_sphere name="${side}_hand" r="0.031" x="0.235" y="0" z="-0.015"/>
    </link>
  </xacro:macro>

  <xacro:h1_arm side="left" reflect="1"/>
  <xacro:h1_arm side="right" reflect="-1"/>

</robot>
