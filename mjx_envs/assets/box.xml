<!-- The box: a 5 cm cube of 2 kg on a free joint. Its softness lives in the contact pairs that
     the task files declare (named pairs box_*), set from the task config in mjx_envs/scene.py. -->
<mujoco model="box">
  <worldbody>
    <body name="box" pos="0 0.15 0.425">
      <freejoint name="box_joint"/>
      <geom name="box" type="box" size="0.025 0.025 0.025" mass="2" class="collide" group="1"
            material="box_mat"/>
      <site name="box" size="0.01" rgba="1 0 0 0"/>
    </body>
  </worldbody>
  <sensor>
    <framepos name="box_pos" objtype="site" objname="box"/>
    <framequat name="box_quat" objtype="site" objname="box"/>
    <framelinvel name="box_linvel" objtype="site" objname="box"/>
    <frameangvel name="box_angvel" objtype="site" objname="box"/>
    <contact name="touch_l_finger_box" geom1="l_finger" geom2="box" data="found" num="1"/>
    <contact name="touch_r_finger_box" geom1="r_finger" geom2="box" data="found" num="1"/>
    <contact name="touch_palm_box" geom1="palm" geom2="box" data="found" num="1"/>
  </sensor>
</mujoco>
