<?xml version="1.0"?>
<!--
  gbc_mj primitive-geometry helpers shared by the built-in robots (the project's own work).
  Every shape is emitted twice: a collision element named NAME (the compiled MuJoCo geom name) and a visual
  element named NAME_visual with the same primitive, so a model compiled with visuals shows the same body.
  Capsules are given by their two end points in the link frame (MuJoCo reads URDF <capsule>; its axis is z).
-->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro">

  <material name="gbc_body"><color rgba="0.70 0.72 0.76 1"/></material>
  <material name="gbc_dark"><color rgba="0.25 0.27 0.30 1"/></material>
  <material name="gbc_sole"><color rgba="0.15 0.15 0.15 1"/></material>

  <!-- Inertial with a diagonal inertia tensor about the COM [kg, m, kg m^2]. -->
  <xacro:macro name="gbc_inertial" params="m com ixx iyy izz">
    <inertial>
      <origin xyz="${com}" rpy="0 0 0"/>
      <mass value="${m}"/>
      <inertia ixx="${ixx}" ixy="0" ixz="0" iyy="${iyy}" iyz="0" izz="${izz}"/>
    </inertial>
  </xacro:macro>

  <!-- Visual + collision pair around one geometry block. -->
  <xacro:macro name="gbc_shape" params="name xyz rpy material *geometry">
    <visual name="${name}_visual">
      <origin xyz="${xyz}" rpy="${rpy}"/>
      <geometry><xacro:insert_block name="geometry"/></geometry>
      <material name="${material}"/>
    </visual>
    <collision name="${name}">
      <origin xyz="${xyz}" rpy="${rpy}"/>
      <geometry><xacro:insert_block name="geometry"/></geometry>
    </collision>
  </xacro:macro>

  <!-- Visual-only shape (for small motor links that carry no collision geometry). -->
  <xacro:macro name="gbc_visual" params="name xyz rpy material *geometry">
    <visual name="${name}_visual">
      <origin xyz="${xyz}" rpy="${rpy}"/>
      <geometry><xacro:insert_block name="geometry"/></geometry>
      <material name="${material}"/>
    </visual>
  </xacro:macro>

  <!-- Capsule of radius r between points (x0 y0 z0) and (x1 y1 z1) of the link frame [m]. -->
  <xacro:macro name="gbc_capsule" params="name r x0 y0 z0 x1 y1 z1 material:=gbc_body">
    <xacro:property name="_dx" value="${x1 - x0}"/>
    <xacro:property name="_dy" value="${y1 - y0}"/>
    <xacro:property name="_dz" value="${z1 - z0}"/>
    <xacro:property name="_len" value="${sqrt(_dx*_dx + _dy*_dy + _dz*_dz)}"/>
    <!-- R = Ry(pitch) Rx(roll) maps the capsule axis z onto the segment direction. -->
    <xacro:gbc_shape name="${name}" material="${material}"
        xyz="${0.5*(x0 + x1)} ${0.5*(y0 + y1)} ${0.5*(z0 + z1)}"
        rpy="${-asin(_dy/_len)} ${atan2(_dx, _dz)} 0">
      <capsule radius="${r}" length="${_len}"/>
    </xacro:gbc_shape>
  </xacro:macro>

  <!-- Box of full size (sx sy sz) centred at (x y z) [m]. -->
  <xacro:macro name="gbc_box" params="name sx sy sz x y z material:=gbc_body">
    <xacro:gbc_shape name="${name}" material="${material}" xyz="${x} ${y} ${z}" rpy="0 0 0">
      <box size="${sx} ${sy} ${sz}"/>
    </xacro:gbc_shape>
  </xacro:macro>

  <xacro:macro name="gbc_sphere" params="name r x y z material:=gbc_body">
    <xacro:gbc_shape name="${name}" material="${material}" xyz="${x} ${y} ${z}" rpy="0 0 0">
      <sphere radius="${r}"/>
    </xacro:gbc_shape>
  </xacro:macro>

  <!-- Cylinder whose axis is the link-frame y axis (a motor housing), centred at (x y z) [m]. -->
  <xacro:macro name="gbc_cylinder_y" params="name r length x y z material:=gbc_dark">
    <xacro:gbc_shape name="${name}" material="${material}" xyz="${x} ${y} ${z}" rpy="${pi/2} 0 0">
      <cylinder radius="${r}" length="${length}"/>
    </xacro:gbc_shape>
  </xacro:macro>

  <!-- Revolute joint; limits [rad], effort [N m], velocity [rad/s]. -->
  <xacro:macro name="gbc_joint" params="name parent child xyz rpy:='0 0 0' axis lower upper effort velocity">
    <joint name="${name}" type="revolute">
      <origin xyz="${xyz}" rpy="${rpy}"/>
      <parent link="${parent}"/>
      <child link="${child}"/>
      <axis xyz="${axis}"/>
      <limit lower="${lower}" upper="${upper}" effort="${effort}" velocity="${velocity}"/>
    </joint>
  </xacro:macro>

</robot>
