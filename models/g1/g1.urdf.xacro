<?xml version="1.0"?>
<!--
  gbc_mj built-in G1-class humanoid, 29 dof (the project's own description; see NOTICE for the published
  Unitree G1 figures it uses: joint origins, axes, limits, velocity/effort limits, link masses and COMs).
  Collision geometry is primitive only (boxes, capsules, spheres, cylinders) and is laid out so that no two
  non-adjacent links touch in the zero pose or the default standing pose (robot.toml).
  Left and right limbs come from one macro each: reflect = +1 (left) or -1 (right) mirrors y, the roll/yaw
  angles of joint origins, and the limits of roll/yaw joints.
  Tiny motor links (ankle pitch, waist yaw/roll, wrist roll) carry a mass but no collision geometry: they sit
  inside the envelope of their neighbours.
  The fixed head, logo and rubber-hand links of the published robot are lumped into torso_link and
  <side>_wrist_yaw_link (mass, COM and parallel-axis inertia combined) so that no fixed joints remain.
-->
<robot name="g1" xmlns:xacro="http://www.ros.org/wiki/xacro">

  <xacro:include filename="../common/primitives.xacro"/>

  <!-- Mirror a (lower, upper) pair of a roll/yaw joint: the right side is (-upper, -lower). -->
  <xacro:macro name="g1_mjoint" params="name parent child xyz rpy:='0 0 0' axis lo hi reflect effort velocity">
    <xacro:gbc_joint name="${name}" parent="${parent}" child="${child}" xyz="${xyz}" rpy="${rpy}" axis="${axis}"
        lower="${lo if reflect > 0 else -hi}" upper="${hi if reflect > 0 else -lo}"
        effort="${effort}" velocity="${velocity}"/>
  </xacro:macro>

  <!-- ===================================== pelvis ===================================== -->
  <link name="pelvis">
    <!-- pelvis 3.813 kg + pelvis contour 0.001 kg (lumped) -->
    <xacro:gbc_inertial m="3.814" com="0 0 -0.07603" ixx="0.010555" iyy="0.0093148" izz="0.0079185"/>
    <xacro:gbc_box name="pelvis_box" sx="0.12" sy="0.11" sz="0.125" x="0.0" y="0.0" z="-0.0825"/>
  </link>

  <!-- ======================================= leg ====================================== -->
  <xacro:macro name="g1_leg" params="side reflect">
    <xacro:gbc_joint name="${side}_hip_pitch_joint" parent="pelvis" child="${side}_hip_pitch_link"
        xyz="0 ${reflect*0.064452} -0.1027" axis="0 1 0" lower="-2.5307" upper="2.8798" effort="88" velocity="32"/>
    <link name="${side}_hip_pitch_link">
      <xacro:gbc_inertial m="1.35" com="0.002741 ${reflect*0.047791} -0.02606" ixx="0.001811" iyy="0.0014193" izz="0.0012812"/>
      <xacro:gbc_cylinder_y name="${side}_hip_pitch_motor" r="0.03" length="0.04" x="0" y="${reflect*0.03}" z="-0.02"/>
    </link>

    <xacro:g1_mjoint name="${side}_hip_roll_joint" parent="${side}_hip_pitch_link" child="${side}_hip_roll_link"
        xyz="0 ${reflect*0.052} -0.030465" rpy="0 -0.1749 0" axis="1 0 0" lo="-0.5236" hi="2.9671" reflect="${reflect}"
        effort="139" velocity="20"/>
    <link name="${side}_hip_roll_link">
      <xacro:gbc_inertial m="1.52" com="0.029812 ${-reflect*0.001045} -0.087934" ixx="0.0023773" iyy="0.0024123" izz="0.0016595"/>
      <xacro:gbc_capsule name="${side}_hip_roll_motor" r="0.042" x0="0.02" y0="0" z0="-0.02" x1="0.025" y1="0" z1="-0.075" material="gbc_dark"/>
    </link>

    <xacro:g1_mjoint name="${side}_hip_yaw_joint" parent="${side}_hip_roll_link" child="${side}_hip_yaw_link"
        xyz="0.025001 0 -0.12412" axis="0 0 1" lo="-2.7576" hi="2.7576" reflect="${reflect}" effort="88" velocity="32"/>
    <link name="${side}_hip_yaw_link">
      <xacro:gbc_inertial m="1.702" com="-0.057709 ${-reflect*0.010981} -0.15078" ixx="0.0057774" iyy="0.0076124" izz="0.003149"/>
      <!-- Thigh: r = 0.044 puts the sides at the link mesh's lateral extent (y -0.045 .. 0.043); the earlier
           r = 0.05 reached 0.5-0.8 cm past it (validation/reports/collision_primitives.md). -->
      <xacro:gbc_capsule name="${side}_thigh" r="0.044" x0="-0.01" y0="0" z0="-0.045" x1="-0.068" y1="${reflect*0.002}" z1="-0.155"/>
    </link>

    <xacro:gbc_joint name="${side}_knee_joint" parent="${side}_hip_yaw_link" child="${side}_knee_link"
        xyz="-0.078273 ${reflect*0.0021489} -0.17734" rpy="0 0.1749 0" axis="0 1 0" lower="-0.087267" upper="2.8798"
        effort="139" velocity="20"/>
    <link name="${side}_knee_link">
      <xacro:gbc_inertial m="1.932" com="0.005457 ${reflect*0.003964} -0.12074" ixx="0.011329" iyy="0.011277" izz="0.0015168"/>
      <xacro:gbc_capsule name="${side}_shank" r="0.04" x0="0.01" y0="0" z0="-0.03" x1="0.0" y1="0" z1="-0.22"/>
    </link>

    <xacro:gbc_joint name="${side}_ankle_pitch_joint" parent="${side}_knee_link" child="${side}_ankle_pitch_link"
        xyz="0 ${-reflect*9.4445e-05} -0.30001" axis="0 1 0" lower="-0.87267" upper="0.5236" effort="35" velocity="30"/>
    <link name="${side}_ankle_pitch_link">
      <xacro:gbc_inertial m="0.074" com="-0.007269 0 0.011137" ixx="8.4e-06" iyy="1.89e-05" izz="1.26e-05"/>
      <xacro:gbc_visual name="${side}_ankle_pitch_motor" xyz="-0.005 0 0" rpy="${pi/2} 0 0" material="gbc_dark">
        <cylinder radius="0.018" length="0.014"/>
      </xacro:gbc_visual>
    </link>

    <xacro:g1_mjoint name="${side}_ankle_roll_joint" parent="${side}_ankle_pitch_link" child="${side}_ankle_roll_link"
        xyz="0 0 -0.017558" axis="1 0 0" lo="-0.2618" hi="0.2618" reflect="${reflect}" effort="35" velocity="30"/>
    <link name="${side}_ankle_roll_link">
      <xacro:gbc_inertial m="0.608" com="0.026505 0 -0.016425" ixx="0.0002231" iyy="0.0016161" izz="0.0016667"/>
      <!-- Sole: bottom face 0.035 m below the ankle roll axis (as the published contact points), 0.2 x 0.07 m. -->
      <xacro:gbc_box name="${side}_foot_sole" sx="0.2" sy="0.07" sz="0.035" x="0.035" y="0" z="-0.0175" material="gbc_sole"/>
    </link>
  </xacro:macro>

  <xacro:g1_leg side="left" reflect="1"/>
  <xacro:g1_leg side="right" reflect="-1"/>

  <!-- ====================================== waist ===================================== -->
  <xacro:gbc_joint name="waist_yaw_joint" parent="pelvis" child="waist_yaw_link"
      xyz="0 0 0" axis="0 0 1" lower="-2.618" upper="2.618" effort="88" velocity="32"/>
  <link name="waist_yaw_link">
    <xacro:gbc_inertial m="0.214" com="0.003494 0.000233 0.018034" ixx="0.00010673" iyy="0.00010422" izz="0.0001625"/>
    <xacro:gbc_visual name="waist_yaw_motor" xyz="0 0 0.027" rpy="0 0 0" material="gbc_dark">
      <cylinder radius="0.04" length="0.05"/>
    </xacro:gbc_visual>
  </link>

  <xacro:gbc_joint name="waist_roll_joint" parent="waist_yaw_link" child="waist_roll_link"
      xyz="-0.0039635 0 0.044" axis="1 0 0" lower="-0.52" upper="0.52" effort="35" velocity="30"/>
  <link name="waist_roll_link">
    <xacro:gbc_inertial m="0.086" com="0 2.3e-05 0" ixx="7.079e-06" iyy="6.339e-06" izz="8.245e-06"/>
  </link>

  <xacro:gbc_joint name="waist_pitch_joint" parent="waist_roll_link" child="torso_link"
      xyz="0 0 0" axis="0 1 0" lower="-0.52" upper="0.52" effort="35" velocity="30"/>
  <link name="torso_link">
    <!-- torso 6.78 kg + head 1.036 kg + logo 0.001 kg (fixed links of the published robot, lumped) -->
    <xacro:gbc_inertial m="7.817" com="0.0020313 0.0003397 0.18460" ixx="0.12165" iyy="0.10977" izz="0.027522"/>
    <xacro:gbc_box name="torso_box" sx="0.15" sy="0.18" sz="0.30" x="0.0085" y="0" z="0.15"/>
    <xacro:gbc_sphere name="head" r="0.075" x="0.01" y="0" z="0.40"/>
  </link>

  <!-- ======================================= arm ====================================== -->
  <xacro:macro name="g1_arm" params="side reflect shoulder_y">
    <xacro:gbc_joint name="${side}_shoulder_pitch_joint" parent="torso_link" child="${side}_shoulder_pitch_link"
        xyz="0.0039563 ${shoulder_y} 0.24778" rpy="${reflect*0.27931} 5.4949e-05 ${-reflect*0.00019159}" axis="0 1 0"
        lower="-3.0892" upper="2.6704" effort="25" velocity="37"/>
    <link name="${side}_shoulder_pitch_link">
      <xacro:gbc_inertial m="0.718" com="0 ${reflect*0.035892} -0.011628" ixx="0.0004291" iyy="0.000453" izz="0.000423"/>
      <xacro:gbc_cylinder_y name="${side}_shoulder_pitch_motor" r="0.03" length="0.04" x="0" y="${reflect*0.035}" z="-0.005"/>
    </link>

    <xacro:g1_mjoint name="${side}_shoulder_roll_joint" parent="${side}_shoulder_pitch_link" child="${side}_shoulder_roll_link"
        xyz="0 ${reflect*0.038} -0.013831" rpy="${-reflect*0.27925} 0 0" axis="1 0 0" lo="-1.5882" hi="2.2515"
        reflect="${reflect}" effort="25" velocity="37"/>
    <link name="${side}_shoulder_roll_link">
      <xacro:gbc_inertial m="0.643" com="-0.000227 ${reflect*0.00727} -0.063243" ixx="0.0006177" iyy="0.0006912" izz="0.0003894"/>
      <xacro:gbc_capsule name="${side}_shoulder_roll_motor" r="0.032" x0="0" y0="${reflect*0.006}" z0="-0.035" x1="0" y1="${reflect*0.006}" z1="-0.06" material="gbc_dark"/>
    </link>

    <xacro:g1_mjoint name="${side}_shoulder_yaw_joint" parent="${side}_shoulder_roll_link" child="${side}_shoulder_yaw_link"
        xyz="0 ${reflect*0.00624} -0.1032" axis="0 0 1" lo="-2.618" hi="2.618" reflect="${reflect}" effort="25" velocity="37"/>
    <link name="${side}_shoulder_yaw_link">
      <xacro:gbc_inertial m="0.734" com="0.010773 ${-reflect*0.002949} -0.072009" ixx="0.0009988" iyy="0.0010605" izz="0.0004354"/>
      <xacro:gbc_capsule name="${side}_upper_arm" r="0.032" x0="0.0" y0="0" z0="-0.01" x1="0.012" y1="0" z1="-0.075"/>
    </link>

    <xacro:gbc_joint name="${side}_elbow_joint" parent="${side}_shoulder_yaw_link" child="${side}_elbow_link"
        xyz="0.015783 0 -0.080518" axis="0 1 0" lower="-1.0472" upper="2.0944" effort="25" velocity="37"/>
    <link name="${side}_elbow_link">
      <xacro:gbc_inertial m="0.6" com="0.064956 ${reflect*0.004454} -0.010062" ixx="0.0002891" iyy="0.0004152" izz="0.0004197"/>
      <xacro:gbc_capsule name="${side}_forearm" r="0.03" x0="0.0" y0="0" z0="0.0" x1="0.07" y1="${reflect*0.0015}" z1="-0.008"/>
    </link>

    <xacro:g1_mjoint name="${side}_wrist_roll_joint" parent="${side}_elbow_link" child="${side}_wrist_roll_link"
        xyz="0.100 ${reflect*0.00188791} -0.010" axis="1 0 0" lo="-1.972222054" hi="1.972222054" reflect="${reflect}"
        effort="25" velocity="37"/>
    <link name="${side}_wrist_roll_link">
      <xacro:gbc_inertial m="0.08544498" com="0.01713944778 ${reflect*0.00053759094} 0.00000048864"
          ixx="4.821544023e-05" iyy="3.722899093e-05" izz="5.482106541e-05"/>
      <xacro:gbc_visual name="${side}_wrist_roll_motor" xyz="0.02 0 0" rpy="0 ${pi/2} 0" material="gbc_dark">
        <cylinder radius="0.027" length="0.03"/>
      </xacro:gbc_visual>
    </link>

    <xacro:gbc_joint name="${side}_wrist_pitch_joint" parent="${side}_wrist_roll_link" child="${side}_wrist_pitch_link"
        xyz="0.038 0 0" axis="0 1 0" lower="-1.614429558" upper="1.614429558" effort="5" velocity="22"/>
    <link name="${side}_wrist_pitch_link">
      <xacro:gbc_inertial m="0.48404956" com="0.02299989837 ${-reflect*0.00111685314} -0.00111658096"
          ixx="0.00016579646273" iyy="0.00042954057410" izz="0.00042953697654"/>
      <xacro:gbc_capsule name="${side}_wrist" r="0.027" x0="0.006" y0="0" z0="0" x1="0.03" y1="0" z1="0" material="gbc_dark"/>
    </link>

    <xacro:g1_mjoint name="${side}_wrist_yaw_joint" parent="${side}_wrist_pitch_link" child="${side}_wrist_yaw_link"
        xyz="0.046 0 0" axis="0 0 1" lo="-1.614429558" hi="1.614429558" reflect="${reflect}" effort="5" velocity="22"/>
    <link name="${side}_wrist_yaw_link">
      <!-- wrist yaw 0.08457647 kg + rubber hand 0.17 kg (fixed link of the published robot, lumped) -->
      <xacro:gbc_inertial m="0.25457647" com="0.07082443 ${reflect*0.00019175} 0.00161742"
          ixx="0.00015045" iyy="0.00064311" izz="0.00056011"/>
      <xacro:gbc_box name="${side}_hand" sx="0.13" sy="0.045" sz="0.085" x="0.095" y="${-reflect*0.008}" z="0.008"/>
    </link>
  </xacro:macro>

  <xacro:g1_arm side="left" reflect="1" shoulder_y="0.10022"/>
  <xacro:g1_arm side="right" reflect="-1" shoulder_y="-0.10021"/>

</robot>
