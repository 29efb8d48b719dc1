<!-- Ditch experiment: the paper's table with a 2 cm deep, 2.5 cm wide gap across it centred at
     x = 26.25 cm (x in [0.25, 0.275]). The gap is real: two top slabs and a floor 2 cm down. -->
<mujoco model="ditch">
  <include file="fetch_table.xml"/>
  <include file="box.xml"/>
  <worldbody>
    <geom name="table_near" class="collide" group="1" type="box" size="0.2 0.325 0.2"
          pos="0.05 0 0.2" material="table_mat"/>
    <geom name="table_far" class="collide" group="1" type="box" size="0.2 0.325 0.2"
          pos="0.475 0 0.2" material="table_mat"/>
    <geom name="ditch_floor" class="collide" group="1" type="box" size="0.0125 0.325 0.19"
          pos="0.2625 0 0.19" material="barrier_mat"/>
  </worldbody>
  <contact>
    <pair name="box_table_near" geom1="box" geom2="table_near"/>
    <pair name="box_table_far" geom1="box" geom2="table_far"/>
    <pair name="box_ditch" geom1="box" geom2="ditch_floor"/>
    <pair name="box_floor" geom1="box" geom2="floor"/>
    <pair name="box_l_finger" geom1="box" geom2="l_finger" condim="4"/>
    <pair name="box_r_finger" geom1="box" geom2="r_finger" condim="4"/>
    <pair name="box_palm" geom1="box" geom2="palm"/>
    <pair name="l_finger_table" geom1="l_finger" geom2="table_near"/>
    <pair name="r_finger_table" geom1="r_finger" geom2="table_near"/>
  </contact>
  <sensor>
    <contact name="touch_box_table_near" geom1="box" geom2="table_near" data="found" num="1"/>
    <contact name="touch_box_table_far" geom1="box" geom2="table_far" data="found" num="1"/>
    <contact name="touch_box_ditch" geom1="box" geom2="ditch_floor" data="found" num="1"/>
  </sensor>
</mujoco>
