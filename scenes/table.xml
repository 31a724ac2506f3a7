<!--
  tablesim scene 1: the Baxter-like robot (faces +x) in front of a table.

  Table top surface at z = 0.75 m; top 0.80 m (x) by 1.20 m (y), x from 0.45 to 1.25 m (its near edge
  0.45 m in front of the torso), y from -0.60 to 0.60 m.
  Site "workspace" (box): pos = centre of the region where objects may be placed, exactly on the top
  surface (z = 0.75); size = half-extents (x, y, ~0) of that region. It lies inside the head camera's
  640x480 image with a margin and within reach of the arms with the gripper pointing down.
  Lights "key_light" (directional, casts shadows) and "fill_light" may be re-aimed and re-scaled in code.
  Objects are added in code (MjSpec); none are defined here.
-->
<mujoco model="tablesim_table">
  <compiler angle="radian" autolimits="true"/>
  <!-- elliptic friction cones with impratio 10: grasped objects do not creep out of the gripper -->
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <statistic extent="2" center="0.6 0 0.8"/>
  <visual>
    <global offwidth="1920" offheight="1440"/>
    <quality shadowsize="4096"/>
    <map znear="0.01" zfar="20"/>
    <headlight ambient="0.25 0.25 0.25" diffuse="0.35 0.35 0.35" specular="0.05 0.05 0.05"/>
  </visual>

  <include file="../assets/robot/baxter.xml"/>

  <asset>
    <texture name="scene_sky" type="skybox" builtin="gradient" rgb1="0.62 0.62 0.62" rgb2="0.35 0.35 0.35"
             width="64" height="64"/>
    <material name="scene_floor" rgba="0.45 0.45 0.45 1" specular="0.05" shininess="0.1"/>
    <material name="scene_table" rgba="0.62 0.58 0.53 1" specular="0.1" shininess="0.2"/>
    <material name="scene_table_legs" rgba="0.3 0.3 0.3 1" specular="0.2" shininess="0.3"/>
  </asset>

  <worldbody>
    <light name="key_light" directional="true" castshadow="true" pos="0.5 1.5 3" dir="0.1 -0.4 -1"
           diffuse="0.6 0.6 0.6" specular="0.2 0.2 0.2"/>
    <light name="fill_light" directional="false" castshadow="false" pos="1.5 -1.5 2.5" dir="-0.4 0.5 -0.8"
           diffuse="0.3 0.3 0.3" specular="0 0 0" attenuation="1 0 0"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="scene_floor"/>

    <body name="table" pos="0.85 0 0">
      <geom name="table_top" type="box" pos="0 0 0.73" size="0.4 0.6 0.02" material="scene_table"/>
      <geom name="table_leg_fl" type="box" pos="-0.36 0.56 0.355" size="0.025 0.025 0.355" material="scene_table_legs"/>
      <geom name="table_leg_fr" type="box" pos="-0.36 -0.56 0.355" size="0.025 0.025 0.355" material="scene_table_legs"/>
      <geom name="table_leg_bl" type="box" pos="0.36 0.56 0.355" size="0.025 0.025 0.355" material="scene_table_legs"/>
      <geom name="table_leg_br" type="box" pos="0.36 -0.56 0.355" size="0.025 0.025 0.355" material="scene_table_legs"/>
    </body>
    <site name="workspace" type="box" pos="0.64 0 0.75" size="0.16 0.45 0.001" rgba="0 0.6 1 0.3" group="5"/>
  </worldbody>
</mujoco>
