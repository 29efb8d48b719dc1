<!-- Wall experiment: the paper's 82.5 x 65 cm table with a 3 cm high, 1 cm wide wall across it
     at x = 28 cm. Also used by the wall_target_* and wall_rstatesp experiments. -->
<mujoco model="wall">
  <include file="fetch_table.xml"/>
  <include file="box.xml"/>
  <worldbody>
    <geom name="table_top" class="collide" group="1" type="box" size="0.4125 0.325 0.2"
          pos="0.2625 0 0.2" material="table_mat"/>
    <geom name="wall" class="collide" group="1" type="box" size="0.005 0.325 0.015"
          pos="0.28 0 0.415" material="barrier_mat"/>
  </worldbody>
  <contact>
    <pair name="box_table" geom1="box" geom2="table_top"/>
    <pair name="box_wall" geom1="box" geom2="wall"/>
    <pair name="box_floor" geom1="box" geom2="floor"/>
    <pair name="box_l_finger" geom1="box" geom2="l_finger" condim="4"/>
    <pair name="box_r_finger" geom1="box" geom2="r_finger" condim="4"/>
    <pair name="box_palm" geom1="box" geom2="palm"/>
    <pair name="l_finger_table" geom1="l_finger" geom2="table_top"/>
    <pair name="r_finger_table" geom1="r_finger" geom2="table_top"/>
  </contact>
  <sensor>
    <contact name="touch_box_table" geom1="box" geom2="table_top" data="found" num="1"/>
    <contact name="touch_box_wall" geom1="box" geom2="wall" data="found" num="1"/>
  </sensor>
</mujoco>
