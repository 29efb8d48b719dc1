<!-- Shared scene: the Fetch arm built from primitives, its mocap driver, and the table frame.
     Kinematics, joint ranges and inertias follow the Fetch model of gymnasium-robotics
     (robot.xml / shared.xml); every link mesh is replaced by a light visual capsule, and only
     the palm and finger boxes collide (through the explicit pairs of each task file).
     World frame: x, y origin at the gripper's start position, z up, table top at z = 0.4. -->
<mujoco model="fetch_table">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.0076666667" iterations="3" ls_iterations="4" integrator="Euler"
          cone="pyramidal" solver="Newton">
    <!-- Two flags so that MuJoCo Warp steps the pressed box as native MuJoCo does (BENCHMARKS.md,
         Backend agreement). nativeccd off: Warp collides box pairs with its port of native's
         box-box collider (the table's normal, as native and MJX take it), not with its convex
         CCD (the pressed, tilted box face's normal); native and MJX collide these scenes'
         pairs with their primitive colliders either way. eulerdamp off: Euler integrates the
         solver's acceleration in every backend; with the damping implicit, native and MJX
         integrate the constraint force of the solve and Warp its acceleration, which differ
         while 3 iterations leave the solve unconverged (native then launched some presses
         metres high). No effect on implicitfast (the Fetch tasks). -->
    <flag warmstart="enable" nativeccd="disable" eulerdamp="disable"/>
  </option>

  <default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1" density="0" rgba="0.86 0.86 0.86 1"/>
    </default>
    <default class="collide">
      <geom contype="0" conaffinity="0" group="3"/>
    </default>
    <default class="arm">
      <joint armature="1" damping="50" frictionloss="0" stiffness="0"/>
    </default>
    <default class="finger">
      <joint type="slide" armature="100" damping="1000" range="0 0.05"
             solimplimit="0.99 0.999 0.01" solreflimit="0.01 1"/>
      <geom type="box" size="0.0385 0.007 0.0135" contype="0" conaffinity="0" group="3"
            rgba="0.36 0.36 0.38 1"/>
    </default>
  </default>

  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.44 0.85 0.56" rgb2="0.46 0.87 0.58"
             width="32" height="32"/>
    <material name="table_mat" rgba="0.93 0.93 0.93 1"/>
    <material name="barrier_mat" rgba="0.95 0.8 0.1 1"/>
    <material name="arm_mat" rgba="0.086 0.506 0.767 1"/>
    <material name="box_mat" rgba="0.55 0.35 0.2 1"/>
  </asset>

  <worldbody>
    <light directional="true" ambient="0.3 0.3 0.3" diffuse="0.7 0.7 0.7" pos="0 0 4" dir="0 0 -1"
           castshadow="false"/>
    <geom name="floor" type="plane" size="2 2 0.05" pos="0.2 0 0" class="collide" group="1"
          rgba="0.2 0.2 0.2 1"/>
    <camera name="side" pos="0.25 -1.0 1.256" xyaxes="1 0 0 0 0.643 0.766" fovy="45"/>
    <camera name="top" pos="0.25 0 1.6" xyaxes="1 0 0 0 1 0" fovy="45"/>
    <site name="target" pos="0.4 0 0.425" size="0.025" rgba="1 0 0 0.6" type="sphere"/>

    <!-- Table frame (visual); each task file adds the table block(s), top at z = 0.4. -->
    <body name="table" pos="0 0 0">
      <geom class="visual" type="box" size="0.02 0.02 0.19" pos="0.2625 0 0.19" material="table_mat"/>
    </body>

    <!-- Driver of the gripper: the task moves it each step; a weld pulls the gripper to it. -->
    <body name="mocap" mocap="true" pos="0 0 0.535" quat="0.7071068 0 0.7071068 0">
      <geom class="visual" type="box" size="0.005 0.005 0.005" rgba="0 0.5 0 0.5"/>
    </body>

    <!-- Base placed so that the settled grip site sits at (0, 0, 0.4 + gripper height):
         base z = 0.355 - torso lift, see mjx_envs/scene.py. Base, torso and head are fixed. -->
    <body name="base_link" pos="-0.65 -0.005 0.1414" childclass="arm">
      <inertial pos="-0.0036 0 0.0014" quat="0.7605 -0.0133 -0.0061 0.6491" mass="70.1294"
                diaginertia="1.2869 1.2236 0.9868"/>
      <geom class="visual" type="cylinder" size="0.27 0.17" pos="0 0 0.17" rgba="0.36 0.36 0.38 1"/>
      <body name="torso_lift_link" pos="-0.0869 0 0.4160">
        <inertial pos="-0.0013 -0.0009 0.2935" quat="0.9993 -0.0006 0.0336 0.0185" mass="10.7796"
                  diaginertia="0.3365 0.3354 0.0943"/>
        <geom class="visual" type="box" size="0.09 0.17 0.35" pos="-0.02 0 0.1" rgba="0.9 0.9 0.9 1"/>
        <body name="head_pan_link" pos="0.0531 0 0.603">
          <inertial pos="0.0321 0.0161 0.039" quat="0.5148 0.5451 -0.453 0.4823" mass="2.2556"
                    diaginertia="0.0185 0.0128 0.0095"/>
          <geom class="visual" type="box" size="0.1 0.12 0.06" pos="0.1 0 0.08" rgba="0.36 0.36 0.38 1"/>
        </body>
        <body name="shoulder_pan_link" pos="0.1195 0 0.3486">
          <inertial pos="0.0927 -0.0056 0.0564" quat="-0.1364 0.7624 -0.1562 0.613" mass="2.5587"
                    diaginertia="0.009 0.0086 0.0041"/>
          <joint name="shoulder_pan_joint" axis="0 0 1" range="-1.6056 1.6056"/>
          <geom class="visual" type="capsule" size="0.055" fromto="0 0 0 0.117 0 0.06" material="arm_mat"/>
          <body name="shoulder_lift_link" pos="0.117 0 0.06">
            <inertial pos="0.1432 0.0072 -0.0001" quat="0.4382 0.4382 0.555 0.555" mass="2.6615"
                      diaginertia="0.0116 0.0112 0.0023"/>
            <joint name="shoulder_lift_joint" axis="0 1 0" range="-1.221 1.518"/>
            <geom class="visual" type="capsule" size="0.05" fromto="0 0 0 0.219 0 0"/>
            <body name="upperarm_roll_link" pos="0.219 0 0">
              <inertial pos="0.1165 0.0014 0" quat="-0.0136 0.707 0.0136 0.707" mass="2.3311"
                        diaginertia="0.0047 0.0045 0.0019"/>
              <joint name="upperarm_roll_joint" axis="1 0 0" limited="false"/>
              <geom class="visual" type="capsule" size="0.045" fromto="0 0 0 0.133 0 0" material="arm_mat"/>
              <body name="elbow_flex_link" pos="0.133 0 0">
                <inertial pos="0.1279 0.0073 0" quat="0.4332 0.4332 0.5589 0.5589" mass="2.1299"
                          diaginertia="0.0086 0.0084 0.002"/>
                <joint name="elbow_flex_joint" axis="0 1 0" range="-2.251 2.251"/>
                <geom class="visual" type="capsule" size="0.045" fromto="0 0 0 0.197 0 0"/>
                <body name="forearm_roll_link" pos="0.197 0 0">
                  <inertial pos="0.1097 -0.0266 0" quat="-0.0715 0.7035 0.0715 0.7035" mass="1.6563"
                            diaginertia="0.0035 0.0031 0.0015"/>
                  <joint name="forearm_roll_joint" axis="1 0 0" limited="false" armature="2.7538"
                         damping="3.5247" stiffness="10"/>
                  <geom class="visual" type="capsule" size="0.04" fromto="0 0 0 0.1245 0 0" material="arm_mat"/>
                  <body name="wrist_flex_link" pos="0.1245 0 0">
                    <inertial pos="0.0882 0.0009 -0.0001" quat="0.4895 0.4895 0.5103 0.5103" mass="1.725"
                              diaginertia="0.0042 0.0042 0.0018"/>
                    <joint name="wrist_flex_joint" axis="0 1 0" range="-2.16 2.16"/>
                    <geom class="visual" type="capsule" size="0.04" fromto="0 0 0 0.1385 0 0"/>
                    <body name="wrist_roll_link" pos="0.1385 0 0">
                      <inertial pos="0.0095 0.0004 -0.0002" mass="0.1354" diaginertia="0.0001 0.0001 0.0001"/>
                      <joint name="wrist_roll_joint" axis="1 0 0" limited="false"/>
                      <geom class="visual" type="capsule" size="0.035" fromto="0 0 0 0.08 0 0" material="arm_mat"/>
                      <body name="gripper_link" pos="0.1664 0 0">
                        <inertial pos="-0.09 -0.0001 -0.0017" quat="0 0.7071 0 0.7071" mass="1.5175"
                                  diaginertia="0.0024 0.0019 0.0013"/>
                        <!-- Palm: the part of the gripper body just behind the fingers. -->
                        <geom name="palm" class="collide" type="box" size="0.0265 0.05 0.03"
                              pos="-0.065 0 0" group="1" rgba="0.36 0.36 0.38 1"/>
                        <site name="grip" pos="0.02 0 0" size="0.01" rgba="0 0 0 0"/>
                        <body name="r_gripper_finger_link" pos="0 0.0159 0" childclass="finger">
                          <inertial pos="-0.01 0 0" mass="4" diaginertia="0.1 0.1 0.1"/>
                          <joint name="r_gripper_finger_joint" axis="0 1 0"/>
                          <geom name="r_finger" pos="0 -0.008 0" group="1"/>
                        </body>
                        <body name="l_gripper_finger_link" pos="0 -0.0159 0" childclass="finger">
                          <inertial pos="-0.01 0 0" mass="4" diaginertia="0.1 0.1 0.1"/>
                          <joint name="l_gripper_finger_joint" axis="0 -1 0"/>
                          <geom name="l_finger" pos="0 0.008 0" group="1"/>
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

  <equality>
    <!-- relpose puts the grip site on the mocap body: the gripper link sits 2 cm behind it. -->
    <weld name="grip_weld" body1="mocap" body2="gripper_link" relpose="-0.02 0 0 1 0 0 0"
          solref="0.02 1" solimp="0.9 0.95 0.001"/>
  </equality>

  <actuator>
    <position name="r_finger_act" joint="r_gripper_finger_joint" kp="30000" ctrlrange="0 0.2"/>
    <position name="l_finger_act" joint="l_gripper_finger_joint" kp="30000" ctrlrange="0 0.2"/>
  </actuator>

  <sensor>
    <framepos name="grip_pos" objtype="site" objname="grip"/>
    <framelinvel name="grip_linvel" objtype="site" objname="grip"/>
    <jointpos name="r_finger_pos" joint="r_gripper_finger_joint"/>
    <jointpos name="l_finger_pos" joint="l_gripper_finger_joint"/>
    <jointvel name="r_finger_vel" joint="r_gripper_finger_joint"/>
    <jointvel name="l_finger_vel" joint="l_gripper_finger_joint"/>
  </sensor>
</mujoco>
