<!-- Fetch Slide table: 125 x 90 cm, low friction (0.1, set from the task config). -->
<mujoco model="fetch_slide">
  <include file="fetch_table.xml"/>
  <include file="box.xml"/>
  <worldbody>
    <geom name="table_top" class="collide" group="1" type="box" size="0.625 0.45 0.2"
          pos="-0.0175 0.0011 0.2" material="table_mat"/>
  </worldbody>
  <contact>
    <pair name="box_table" geom1="box" geom2="table_top"/>
    <pair name="box_floor" geom1="box" geom2="floor"/>
    <pair name="box_l_finger" geom1="box" geom2="l_finger" condim="4"/>
    <pair name="box_r_finger" geom1="box" geom2="r_finger" condim="4"/>
    <pair name="box_palm" geom1="box" geom2="palm"/>
    <pair name="l_finger_table" geom1="l_finger" geom2="table_top"/>
    <pair name="r_finger_table" geom1="r_finger" geom2="table_top"/>
  </contact>
  <sensor>
    <contact name="touch_box_table" geom1="box" geom2="table_top" data="found" num="1"/>
  </sensor>
</mujoco>
