<!--
  tablesim scene 2: the Baxter-like robot (faces +x) in front of a two-level stepped shelf.

  Board tops: lower board z = 0.75 m (x 0.42 .. 0.89 m), upper board z = 1.05 m (x 0.64 .. 0.89 m), both
  spanning y -0.53 .. 0.53 m between the side walls; back wall at x = 0.89 .. 0.91 m.
  The upper board is set back (a stepped shelf) so that the head camera, looking down over its front
  edge, still sees the lower board; the front part of the lower board is open from above.
  Sites "workspace_0" (lower board) and "workspace_1" (upper board), boxes with the convention of the
  table scene's "workspace": pos = centre of the region where objects may be placed, exactly on the board's
  top surface; size = half-extents (x, y, ~0). Both regions project inside the head camera's 640x480 image
  and are not hidden by the shelf, and the arms reach them.
  Lights "key_light" (directional, casts shadows) and "fill_light" may be re-aimed and re-scaled in code.
  Objects are added in code (MjSpec); none are defined here.
-->
<mujoco model="tablesim_shelf">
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
    <material name="scene_shelf" rgba="0.62 0.58 0.53 1" specular="0.1" shininess="0.2"/>
    <material name="scene_shelf_frame" rgba="0.3 0.3 0.3 1" specular="0.2" shininess="0.3"/>
  </asset>

  <worldbody>
    <light name="key_light" directional="true" castshadow="true" pos="0.5 1.5 3" dir="0.1 -0.4 -1"
           diffuse="0.6 0.6 0.6" specular="0.2 0.2 0.2"/>
    <light name="fill_light" directional="false" castshadow="false" pos="1.5 -1.5 2.5" dir="-0.4 0.5 -0.8"
           diffuse="0.3 0.3 0.3" specular="0 0 0" attenuation="1 0 0"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="scene_floor"/>

    <body name="shelf" pos="0 0 0">
      <!-- boards: top surfaces at 0.75 and 1.05 -->
      <geom name="shelf_board_0" type="box" pos="0.655 0 0.735" size="0.235 0.53 0.015" material="scene_shelf"/>
      <geom name="shelf_board_1" type="box" pos="0.765 0 1.035" size="0.125 0.53 0.015" material="scene_shelf"/>
      <!-- back wall and stepped side walls -->
      <geom name="shelf_back" type="box" pos="0.9 0 0.6" size="0.01 0.55 0.6" material="scene_shelf_frame"/>
      <geom name="shelf_side_low_l" type="box" pos="0.655 0.54 0.375" size="0.235 0.01 0.375" material="scene_shelf_frame"/>
      <geom name="shelf_side_low_r" type="box" pos="0.655 -0.54 0.375" size="0.235 0.01 0.375" material="scene_shelf_frame"/>
      <geom name="shelf_side_high_l" type="box" pos="0.765 0.54 0.95" size="0.125 0.01 0.2" material="scene_shelf_frame"/>
      <geom name="shelf_side_high_r" type="box" pos="0.765 -0.54 0.95" size="0.125 0.01 0.2" material="scene_shelf_frame"/>
      <geom name="shelf_kick" type="box" pos="0.43 0 0.36" size="0.01 0.53 0.36" material="scene_shelf_frame"/>
    </body>
    <site name="workspace_0" type="box" pos="0.57 0 0.75" size="0.12 0.42 0.001" rgba="0 0.6 1 0.3" group="5"/>
    <site name="workspace_1" type="box" pos="0.745 0 1.05" size="0.075 0.42 0.001" rgba="0 0.6 1 0.3" group="5"/>
  </worldbody>
</mujoco>
