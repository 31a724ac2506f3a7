<!--
  Baxter-like two-armed robot built from MuJoCo primitives (tablesim).

  Kinematics follow the published baxter_description URDF: every joint origin below is the URDF
  <origin xyz rpy> of that joint (rpy converted to quaternions, so the file does not depend on
  the compiler's eulerseq); all arm joints are revolute about their local z axis.
  Torso base frame ("base" in the URDF) is 0.93 m above the floor. The robot faces +x.

  Joint limits (rad): s0 +-1.7017, s1 [-2.147, 1.047], e0 +-3.0542, e1 [-0.05, 2.618],
  w0 +-3.059, w1 [-1.5708, 2.094], w2 +-3.059, head_pan +-1.3963.

  Actuators (all <position>, ctrlrange = joint range):
    left_s0 .. left_w2, right_s0 .. right_w2, head_pan   target angle in rad
    left_gripper, right_gripper                          target opening of EACH finger in metres,
                                                         0 = closed (pads 4 mm apart),
                                                         0.045 = open (pads 94 mm apart); the second
                                                         finger follows through a joint equality.
  Geom group 1 holds every robot geom. Collision bits: left arm contype 2 / conaffinity 5,
  right arm 4 / 3, torso, pedestal and head 8 / 7. Anything with contype = conaffinity = 1 (the
  default: table, shelf, floor, objects) collides with every robot part; an arm never collides with
  itself, the two arms collide with each other and with the torso (except the shoulder link that
  sits on it, see <contact>).
  Sites (group 5): left/right_grip_site (centre between the fingertip pads, z = approach
  direction), left/right_hand_site (URDF hand frame).
  Camera head_camera: 640x480 RGB-D, fovy 58.38 deg (fy = 429.6 px), looks along -z, y up.
  Camera baxter_head_camera: Baxter's own head camera (URDF head_camera frame), 10.3 deg below horizontal.
-->
<mujoco model="baxter">
  <compiler angle="radian" autolimits="true"/>

  <asset>
    <material name="baxter_red" rgba="0.65 0.1 0.1 1" specular="0.3" shininess="0.4"/>
    <material name="baxter_dark" rgba="0.2 0.2 0.2 1" specular="0.2" shininess="0.3"/>
    <material name="baxter_black" rgba="0.08 0.08 0.08 1" specular="0.2" shininess="0.3"/>
    <material name="baxter_grey" rgba="0.55 0.55 0.55 1" specular="0.3" shininess="0.4"/>
    <material name="baxter_screen" rgba="0.05 0.05 0.06 1" specular="0.6" shininess="0.8"/>
  </asset>

  <default>
    <default class="baxter">
      <geom group="1" contype="8" conaffinity="7" condim="3" friction="1 0.005 0.0001"/>
      <joint type="hinge" axis="0 0 1" limited="true"/>
      <position ctrllimited="true" forcelimited="true"/>
      <site group="5"/>
      <default class="baxter_left">
        <geom contype="2" conaffinity="5"/>
      </default>
      <default class="baxter_right">
        <geom contype="4" conaffinity="3"/>
      </default>
      <default class="baxter_s0">
        <joint armature="0.3" damping="20.0"/>
        <position kp="300.0" kv="40.0" forcerange="-50.0 50.0"/>
      </default>
      <default class="baxter_s1">
        <joint armature="0.3" damping="20.0"/>
        <position kp="300.0" kv="40.0" forcerange="-50.0 50.0"/>
      </default>
      <default class="baxter_e0">
        <joint armature="0.2" damping="10.0"/>
        <position kp="200.0" kv="20.0" forcerange="-50.0 50.0"/>
      </default>
      <default class="baxter_e1">
        <joint armature="0.2" damping="10.0"/>
        <position kp="200.0" kv="20.0" forcerange="-50.0 50.0"/>
      </default>
      <default class="baxter_w0">
        <joint armature="0.05" damping="1.0"/>
        <position kp="50.0" kv="3.0" forcerange="-15.0 15.0"/>
      </default>
      <default class="baxter_w1">
        <joint armature="0.05" damping="1.0"/>
        <position kp="50.0" kv="3.0" forcerange="-15.0 15.0"/>
      </default>
      <default class="baxter_w2">
        <joint armature="0.05" damping="1.0"/>
        <position kp="50.0" kv="3.0" forcerange="-15.0 15.0"/>
      </default>
      <default class="baxter_head">
        <joint armature="0.05" damping="2"/>
        <position kp="20" kv="1" forcerange="-10 10"/>
      </default>
      <default class="baxter_finger">
        <joint type="slide" range="0 0.045" armature="0.01" damping="10"/>
        <position kp="400" kv="0" forcerange="-40 40"/>
      </default>
      <default class="baxter_pad">
        <geom type="box" material="baxter_black" condim="4" friction="1.5 0.01 0.001" priority="1"
              solref="0.01 1" solimp="0.95 0.99 0.001"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="robot" childclass="baxter">
      <!-- pedestal (static): four-legged base and a column up to the torso -->
      <geom name="robot_pedestal_leg_x" type="box" pos="0 0 0.04" size="0.36 0.06 0.04" material="baxter_dark"/>
      <geom name="robot_pedestal_leg_y" type="box" pos="0 0 0.04" size="0.06 0.36 0.04" material="baxter_dark"/>
      <geom name="robot_pedestal_hub" type="cylinder" pos="0 0 0.1" size="0.14 0.06" material="baxter_dark"/>
      <geom name="robot_pedestal_column" type="cylinder" fromto="0 0 0.16 0 0 0.82" size="0.085" material="baxter_black"/>
      <!-- torso base frame (URDF "base"/"torso"): 0.93 m above the floor -->
      <body name="robot_torso" pos="0 0 0.93">
        <geom name="robot_torso_hip" type="box" pos="-0.04 0 -0.06" size="0.15 0.15 0.06" material="baxter_dark"/>
        <geom name="robot_torso_chest" type="box" pos="-0.05 0 0.12" size="0.13 0.17 0.14" material="baxter_dark"/>
        <geom name="robot_torso_back" type="box" pos="-0.16 0 0.17" size="0.05 0.18 0.15" material="baxter_black"/>
        <geom name="robot_torso_neck" type="cylinder" fromto="0.02 0 0.26 0.02 0 0.67" size="0.035" material="baxter_black"/>
        <!-- URDF head_pan: xyz (0.06, 0, 0.686), axis z -->
        <body name="head" pos="0.06 0 0.686" gravcomp="1">
          <inertial pos="0.06 0 0" mass="1.5" diaginertia="0.01 0.01 0.01"/>
          <joint name="head_pan" class="baxter_head" range="-1.3963 1.3963"/>
          <geom name="head_hub" type="cylinder" fromto="0 0 -0.03 0 0 0.03" size="0.045" material="baxter_dark"/>
          <geom name="head_arm" type="box" pos="0.05 0 0" size="0.05 0.02 0.02" material="baxter_dark"/>
          <!-- display, its face pitched 0.3 rad down (quat = rotation of 0.3 rad about y) -->
          <geom name="head_display_frame" type="box" pos="0.1 0 0" quat="0.988771 0 0.149438 0" size="0.015 0.14 0.1" material="baxter_red"/>
          <geom name="head_display_screen" type="box" pos="0.10999 0 -0.00832" quat="0.988771 0 0.149438 0" size="0.004 0.12 0.08" material="baxter_screen" contype="0" conaffinity="0"/>
          <!-- RGB-D camera above the display, pitched 64.0 deg below horizontal; 640x480, fy = 429.6 px.
               At head_pan = 0 it sits at world (0.23, 0, 1.726). -->
          <camera name="head_camera" pos="0.17 0 0.11" xyaxes="0 -1 0 0.898789 0 0.438381"
                  fovy="58.380623"/>
          <geom name="head_camera_body" type="box" pos="0.145 0 0.115" size="0.014 0.05 0.012" material="baxter_black"/>
          <!-- Baxter's own head camera (in the display's top edge), at the baxter_description URDF's head_camera
               frame: xyz (0.12839, 0, 0.06368), rpy (1.75057, 0, pi/2) in the head frame, i.e. looking along the
               display's normal, 10.3 deg below horizontal. The URDF frame's z is the view direction, its x points
               left and its y up, so this camera (looking along -z, y up, x right) has z = -z_urdf and x = -x_urdf.
               At head_pan = 0 it sits at world (0.18839, 0, 1.67968). Mount it with camera: {mount: baxter_head_camera}. -->
          <camera name="baxter_head_camera" pos="0.12839 0 0.06368" xyaxes="0 -1 0 0.178807 0 0.983884"
                  fovy="58.380623"/>
        </body>

      <!-- ===================== left arm ===================== -->
      <!-- URDF left_torso_arm_mount: xyz (0.024645, +0.219645, 0.118588) rpy (0, 0, +0.7854) -->
      <body name="left_arm_mount" pos="0.024645 0.219645 0.118588" quat="0.923879181092 0 0 0.382684280765">
        <geom name="left_mount_collar" type="cylinder" fromto="0.055695 0 -0.07 0.055695 0 0.0" size="0.078" material="baxter_dark"/>
        <geom name="left_mount_bridge" type="box" pos="-0.01 0 -0.045" size="0.07 0.06 0.04" material="baxter_dark"/>
        <!-- URDF left_s0: xyz (0.055695, 0, 0.011038) -->
        <body name="left_upper_shoulder" pos="0.055695 0 0.011038" childclass="baxter_left" gravcomp="1">
          <inertial pos="0.01783 0.00086 0.19127" mass="5.70044" diaginertia="0.04709 0.03767 0.03596"/>
          <joint name="left_s0" class="baxter_s0" range="-1.70167993878 1.70167993878"/>
          <geom name="left_s0_column" type="cylinder" fromto="0 0 -0.01 0 0 0.2" size="0.07" material="baxter_red"/>
          <geom name="left_s0_neck" type="capsule" fromto="0 0 0.2 0.05 0 0.255" size="0.06" material="baxter_red"/>
          <geom name="left_s1_housing" type="cylinder" fromto="0.069 -0.068 0.27035 0.069 0.068 0.27035" size="0.066" material="baxter_dark"/>
          <!-- URDF left_s1: xyz (0.069, 0, 0.27035) rpy (-pi/2, 0, 0) -->
          <body name="left_lower_shoulder" pos="0.069 0 0.27035" quat="0.70710678 -0.70710678 0 0" gravcomp="1">
            <inertial pos="0.06845 0.00269 -0.00529" mass="3.22698" diaginertia="0.01175 0.02786 0.02800"/>
            <joint name="left_s1" class="baxter_s1" range="-2.147 1.047"/>
            <geom name="left_s1_link" type="cylinder" fromto="0.04 0 0 0.11 0 0" size="0.062" material="baxter_red"/>
            <!-- URDF left_e0: xyz (0.102, 0, 0) rpy (pi/2, 0, pi/2) -->
            <body name="left_upper_elbow" pos="0.102 0 0" quat="0.5 0.5 0.5 0.5" gravcomp="1">
              <inertial pos="-0.00276 0.00132 0.18086" mass="4.31272" diaginertia="0.02662 0.02844 0.01248"/>
              <joint name="left_e0" class="baxter_e0" range="-3.05417993878 3.05417993878"/>
              <geom name="left_e0_ring" type="cylinder" fromto="0 0 0.0 0 0 0.03" size="0.064" material="baxter_dark"/>
              <geom name="left_e0_link" type="cylinder" fromto="0 0 0.03 0 0 0.2" size="0.06" material="baxter_red"/>
              <geom name="left_e0_neck" type="capsule" fromto="0 0 0.2 0.05 0 0.245" size="0.055" material="baxter_red"/>
              <geom name="left_e1_housing" type="cylinder" fromto="0.069 -0.062 0.26242 0.069 0.062 0.26242" size="0.06" material="baxter_dark"/>
              <!-- URDF left_e1: xyz (0.069, 0, 0.26242) rpy (-pi/2, -pi/2, 0) -->
              <body name="left_lower_elbow" pos="0.069 0 0.26242" quat="0.5 -0.5 -0.5 -0.5" gravcomp="1">
                <inertial pos="0.02611 0.00159 -0.01117" mass="2.07206" diaginertia="0.00712 0.01318 0.00927"/>
                <joint name="left_e1" class="baxter_e1" range="-0.05 2.618"/>
                <geom name="left_e1_link" type="cylinder" fromto="0.04 0 0 0.105 0 0" size="0.056" material="baxter_red"/>
                <!-- URDF left_w0: xyz (0.10359, 0, 0) rpy (pi/2, 0, pi/2) -->
                <body name="left_upper_forearm" pos="0.10359 0 0" quat="0.5 0.5 0.5 0.5" gravcomp="1">
                  <inertial pos="-0.00168 0.0046 0.13952" mass="2.24665" diaginertia="0.01668 0.01675 0.00375"/>
                  <joint name="left_w0" class="baxter_w0" range="-3.059 3.059"/>
                  <geom name="left_w0_ring" type="cylinder" fromto="0 0 0.0 0 0 0.025" size="0.058" material="baxter_dark"/>
                  <geom name="left_w0_link" type="cylinder" fromto="0 0 0.025 0 0 0.215" size="0.052" material="baxter_red"/>
                  <geom name="left_w0_neck" type="capsule" fromto="0 0 0.215 0.01 0 0.24" size="0.05" material="baxter_red"/>
                  <geom name="left_w1_housing" type="cylinder" fromto="0.01 -0.054 0.2707 0.01 0.054 0.2707" size="0.05" material="baxter_dark"/>
                  <!-- URDF left_w1: xyz (0.01, 0, 0.2707) rpy (-pi/2, -pi/2, 0) -->
                  <body name="left_lower_forearm" pos="0.01 0 0.2707" quat="0.5 -0.5 -0.5 -0.5" gravcomp="1">
                    <inertial pos="0.06041 0.00697 0.006" mass="1.60979" diaginertia="0.00388 0.00701 0.00553"/>
                    <joint name="left_w1" class="baxter_w1" range="-1.57079632679 2.094"/>
                    <geom name="left_w1_link" type="cylinder" fromto="0.035 0 0 0.118 0 0" size="0.046" material="baxter_red"/>
                    <!-- URDF left_w2: xyz (0.115975, 0, 0) rpy (pi/2, 0, pi/2) -->
                    <body name="left_wrist" pos="0.115975 0 0" quat="0.5 0.5 0.5 0.5" gravcomp="1">
                      <inertial pos="0.00198 0.00125 0.01855" mass="0.35093" diaginertia="0.000253 0.000269 0.000307"/>
                      <joint name="left_w2" class="baxter_w2" range="-3.059 3.059"/>
                      <geom name="left_w2_link" type="cylinder" fromto="0 0 0.0 0 0 0.095" size="0.042" material="baxter_dark"/>
                      <geom name="left_w2_cuff" type="cylinder" fromto="0 0 0.095 0 0 0.11355" size="0.045" material="baxter_black"/>
                      <!-- URDF left_hand: xyz (0, 0, 0.11355); hand z = approach direction -->
                      <body name="left_hand" pos="0 0 0.11355" gravcomp="1">
                        <inertial pos="0 0 0.03" mass="0.6" diaginertia="0.0012 0.0008 0.0008"/>
                        <site name="left_hand_site" pos="0 0 0" size="0.01" rgba="0 0.8 0 0.4" group="5"/>
                        <geom name="left_gripper_base" type="cylinder" fromto="0 0 0 0 0 0.015" size="0.045" material="baxter_black"/>
                        <geom name="left_gripper_palm" type="box" pos="0 0 0.0325" size="0.035 0.07 0.0175" material="baxter_grey"/>
                        <!-- grip site: centre between the fingertip pads, z along the approach direction -->
                        <site name="left_grip_site" pos="0 0 0.125" size="0.008" rgba="1 1 0 0.5" group="5"/>
                        <!-- fingers: slide joints, q = 0 closed (pads 4 mm apart) .. 0.045 open (pads 94 mm apart) -->
                        <body name="left_finger_l_link" pos="0 0.002 0.05" gravcomp="1">
                          <inertial pos="0 0.008 0.05" mass="0.05" diaginertia="2e-5 2e-5 5e-6"/>
                          <joint name="left_finger_l" class="baxter_finger" axis="0 1 0"/>
                          <geom name="left_finger_l_bar" type="box" pos="0 0.009 0.045" size="0.011 0.006 0.045" material="baxter_grey"/>
                          <geom name="left_finger_l_pad" class="baxter_pad" contype="2" conaffinity="5" pos="0 0.0015 0.075" size="0.011 0.0015 0.02"/>
                        </body>
                        <body name="left_finger_r_link" pos="0 -0.002 0.05" gravcomp="1">
                          <inertial pos="0 -0.008 0.05" mass="0.05" diaginertia="2e-5 2e-5 5e-6"/>
                          <joint name="left_finger_r" class="baxter_finger" axis="0 -1 0"/>
                          <geom name="left_finger_r_bar" type="box" pos="0 -0.009 0.045" size="0.011 0.006 0.045" material="baxter_grey"/>
                          <geom name="left_finger_r_pad" class="baxter_pad" contype="2" conaffinity="5" pos="0 -0.0015 0.075" size="0.011 0.0015 0.02"/>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- ===================== right arm ===================== -->
      <!-- URDF right_torso_arm_mount: xyz (0.024645, -0.219645, 0.118588) rpy (0, 0, -0.7854) -->
      <body name="right_arm_mount" pos="0.024645 -0.219645 0.118588" quat="0.923879181092 0 0 -0.382684280765">
        <geom name="right_mount_collar" type="cylinder" fromto="0.055695 0 -0.07 0.055695 0 0.0" size="0.078" material="baxter_dark"/>
        <geom name="right_mount_bridge" type="box" pos="-0.01 0 -0.045" size="0.07 0.06 0.04" material="baxter_dark"/>
        <!-- URDF right_s0: xyz (0.055695, 0, 0.011038) -->
        <body name="right_upper_shoulder" pos="0.055695 0 0.011038" childclass="baxter_right" gravcomp="1">
          <inertial pos="0.01783 0.00086 0.19127" mass="5.70044" diaginertia="0.04709 0.03767 0.03596"/>
          <joint name="right_s0" class="baxter_s0" range="-1.70167993878 1.70167993878"/>
          <geom name="right_s0_column" type="cylinder" fromto="0 0 -0.01 0 0 0.2" size="0.07" material="baxter_red"/>
          <geom name="right_s0_neck" type="capsule" fromto="0 0 0.2 0.05 0 0.255" size="0.06" material="baxter_red"/>
          <geom name="right_s1_housing" type="cylinder" fromto="0.069 -0.068 0.27035 0.069 0.068 0.27035" size="0.066" material="baxter_dark"/>
          <!-- URDF right_s1: xyz (0.069, 0, 0.27035) rpy (-pi/2, 0, 0) -->
          <body name="right_lower_shoulder" pos="0.069 0 0.27035" quat="0.70710678 -0.70710678 0 0" gravcomp="1">
            <inertial pos="0.06845 0.00269 -0.00529" mass="3.22698" diaginertia="0.01175 0.02786 0.02800"/>
            <joint name="right_s1" class="baxter_s1" range="-2.147 1.047"/>
            <geom name="right_s1_link" type="cylinder" fromto="0.04 0 0 0.11 0 0" size="0.062" material="baxter_red"/>
            <!-- URDF right_e0: xyz (0.102, 0, 0) rpy (pi/2, 0, pi/2) -->
            <body name="right_upper_elbow" pos="0.102 0 0" quat="0.5 0.5 0.5 0.5" gravcomp="1">
              <inertial pos="-0.00276 0.00132 0.18086" mass="4.31272" diaginertia="0.02662 0.02844 0.01248"/>
              <joint name="right_e0" class="baxter_e0" range="-3.05417993878 3.05417993878"/>
              <geom name="right_e0_ring" type="cylinder" fromto="0 0 0.0 0 0 0.03" size="0.064" material="baxter_dark"/>
              <geom name="right_e0_link" type="cylinder" fromto="0 0 0.03 0 0 0.2" size="0.06" material="baxter_red"/>
              <geom name="right_e0_neck" type="capsule" fromto="0 0 0.2 0.05 0 0.245" size="0.055" material="baxter_red"/>
              <geom name="right_e1_housing" type="cylinder" fromto="0.069 -0.062 0.26242 0.069 0.062 0.26242" size="0.06" material="baxter_dark"/>
              <!-- URDF right_e1: xyz (0.069, 0, 0.26242) rpy (-pi/2, -pi/2, 0) -->
              <body name="right_lower_elbow" pos="0.069 0 0.26242" quat="0.5 -0.5 -0.5 -0.5" gravcomp="1">
                <inertial pos="0.02611 0.00159 -0.01117" mass="2.07206" diaginertia="0.00712 0.01318 0.00927"/>
                <joint name="right_e1" class="baxter_e1" range="-0.05 2.618"/>
                <geom name="right_e1_link" type="cylinder" fromto="0.04 0 0 0.105 0 0" size="0.056" material="baxter_red"/>
                <!-- URDF right_w0: xyz (0.10359, 0, 0) rpy (pi/2, 0, pi/2) -->
                <body name="right_upper_forearm" pos="0.10359 0 0" quat="0.5 0.5 0.5 0.5" gravcomp="1">
                  <inertial pos="-0.00168 0.0046 0.13952" mass="2.24665" diaginertia="0.01668 0.01675 0.00375"/>
                  <joint name="right_w0" class="baxter_w0" range="-3.059 3.059"/>
                  <geom name="right_w0_ring" type="cylinder" fromto="0 0 0.0 0 0 0.025" size="0.058" material="baxter_dark"/>
                  <geom name="right_w0_link" type="cylinder" fromto="0 0 0.025 0 0 0.215" size="0.052" material="baxter_red"/>
                  <geom name="right_w0_neck" type="capsule" fromto="0 0 0.215 0.01 0 0.24" size="0.05" material="baxter_red"/>
                  <geom name="right_w1_housing" type="cylinder" fromto="0.01 -0.054 0.2707 0.01 0.054 0.2707" size="0.05" material="baxter_dark"/>
                  <!-- URDF right_w1: xyz (0.01, 0, 0.2707) rpy (-pi/2, -pi/2, 0) -->
                  <body name="right_lower_forearm" pos="0.01 0 0.2707" quat="0.5 -0.5 -0.5 -0.5" gravcomp="1">
                    <inertial pos="0.06041 0.00697 0.006" mass="1.60979" diaginertia="0.00388 0.00701 0.00553"/>
                    <joint name="right_w1" class="baxter_w1" range="-1.57079632679 2.094"/>
                    <geom name="right_w1_link" type="cylinder" fromto="0.035 0 0 0.118 0 0" size="0.046" material="baxter_red"/>
                    <!-- URDF right_w2: xyz (0.115975, 0, 0) rpy (pi/2, 0, pi/2) -->
                    <body name="right_wrist" pos="0.115975 0 0" quat="0.5 0.5 0.5 0.5" gravcomp="1">
                      <inertial pos="0.00198 0.00125 0.01855" mass="0.35093" diaginertia="0.000253 0.000269 0.000307"/>
                      <joint name="right_w2" class="baxter_w2" range="-3.059 3.059"/>
                      <geom name="right_w2_link" type="cylinder" fromto="0 0 0.0 0 0 0.095" size="0.042" material="baxter_dark"/>
                      <geom name="right_w2_cuff" type="cylinder" fromto="0 0 0.095 0 0 0.11355" size="0.045" material="baxter_black"/>
                      <!-- URDF right_hand: xyz (0, 0, 0.11355); hand z = approach direction -->
                      <body name="right_hand" pos="0 0 0.11355" gravcomp="1">
                        <inertial pos="0 0 0.03" mass="0.6" diaginertia="0.0012 0.0008 0.0008"/>
                        <site name="right_hand_site" pos="0 0 0" size="0.01" rgba="0 0.8 0 0.4" group="5"/>
                        <geom name="right_gripper_base" type="cylinder" fromto="0 0 0 0 0 0.015" size="0.045" material="baxter_black"/>
                        <geom name="right_gripper_palm" type="box" pos="0 0 0.0325" size="0.035 0.07 0.0175" material="baxter_grey"/>
                        <!-- grip site: centre between the fingertip pads, z along the approach direction -->
                        <site name="right_grip_site" pos="0 0 0.125" size="0.008" rgba="1 1 0 0.5" group="5"/>
                        <!-- fingers: slide joints, q = 0 closed (pads 4 mm apart) .. 0.045 open (pads 94 mm apart) -->
                        <body name="right_finger_l_link" pos="0 0.002 0.05" gravcomp="1">
                          <inertial pos="0 0.008 0.05" mass="0.05" diaginertia="2e-5 2e-5 5e-6"/>
                          <joint name="right_finger_l" class="baxter_finger" axis="0 1 0"/>
                          <geom name="right_finger_l_bar" type="box" pos="0 0.009 0.045" size="0.011 0.006 0.045" material="baxter_grey"/>
                          <geom name="right_finger_l_pad" class="baxter_pad" contype="4" conaffinity="3" pos="0 0.0015 0.075" size="0.011 0.0015 0.02"/>
                        </body>
                        <body name="right_finger_r_link" pos="0 -0.002 0.05" gravcomp="1">
                          <inertial pos="0 -0.008 0.05" mass="0.05" diaginertia="2e-5 2e-5 5e-6"/>
                          <joint name="right_finger_r" class="baxter_finger" axis="0 -1 0"/>
                          <geom name="right_finger_r_bar" type="box" pos="0 -0.009 0.045" size="0.011 0.006 0.045" material="baxter_grey"/>
                          <geom name="right_finger_r_pad" class="baxter_pad" contype="4" conaffinity="3" pos="0 -0.0015 0.075" size="0.011 0.0015 0.02"/>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <exclude body1="robot_torso" body2="left_upper_shoulder"/>
    <exclude body1="left_arm_mount" body2="left_upper_shoulder"/>
    <exclude body1="robot_torso" body2="right_upper_shoulder"/>
    <exclude body1="right_arm_mount" body2="right_upper_shoulder"/>
  </contact>

  <equality>
    <!-- the second finger mirrors the driven one: q_r = q_l -->
    <joint name="left_finger_coupling" joint1="left_finger_r" joint2="left_finger_l" polycoef="0 1 0 0 0" solref="0.005 1"/>
    <joint name="right_finger_coupling" joint1="right_finger_r" joint2="right_finger_l" polycoef="0 1 0 0 0" solref="0.005 1"/>
  </equality>

  <keyframe>
    <!-- qpos order: head_pan, left s0..w2, left fingers (l, r), right s0..w2, right fingers -->
    <key name="home" qpos="0 0 -0.55 0 0.75 0 1.26 0 0.045 0.045 -0 -0.55 -0 0.75 -0 1.26 -0 0.045 0.045" ctrl="0 -0.55 0 0.75 0 1.26 0 0.045 -0 -0.55 -0 0.75 -0 1.26 -0 0.045 0"/>
  </keyframe>

  <actuator>
    <position name="left_s0" joint="left_s0" class="baxter_s0" ctrlrange="-1.70167993878 1.70167993878"/>
    <position name="left_s1" joint="left_s1" class="baxter_s1" ctrlrange="-2.147 1.047"/>
    <position name="left_e0" joint="left_e0" class="baxter_e0" ctrlrange="-3.05417993878 3.05417993878"/>
    <position name="left_e1" joint="left_e1" class="baxter_e1" ctrlrange="-0.05 2.618"/>
    <position name="left_w0" joint="left_w0" class="baxter_w0" ctrlrange="-3.059 3.059"/>
    <position name="left_w1" joint="left_w1" class="baxter_w1" ctrlrange="-1.57079632679 2.094"/>
    <position name="left_w2" joint="left_w2" class="baxter_w2" ctrlrange="-3.059 3.059"/>
    <position name="left_gripper" joint="left_finger_l" class="baxter_finger" ctrlrange="0 0.045"/>
    <position name="right_s0" joint="right_s0" class="baxter_s0" ctrlrange="-1.70167993878 1.70167993878"/>
    <position name="right_s1" joint="right_s1" class="baxter_s1" ctrlrange="-2.147 1.047"/>
    <position name="right_e0" joint="right_e0" class="baxter_e0" ctrlrange="-3.05417993878 3.05417993878"/>
    <position name="right_e1" joint="right_e1" class="baxter_e1" ctrlrange="-0.05 2.618"/>
    <position name="right_w0" joint="right_w0" class="baxter_w0" ctrlrange="-3.059 3.059"/>
    <position name="right_w1" joint="right_w1" class="baxter_w1" ctrlrange="-1.57079632679 2.094"/>
    <position name="right_w2" joint="right_w2" class="baxter_w2" ctrlrange="-3.059 3.059"/>
    <position name="right_gripper" joint="right_finger_l" class="baxter_finger" ctrlrange="0 0.045"/>
    <position name="head_pan" joint="head_pan" class="baxter_head" ctrlrange="-1.3963 1.3963"/>
  </actuator>
</mujoco>
