<!-- Fetch Reach: the push table, no object; the gripper only touches the table. -->
<mujoco model="fetch_reach">
  <include file="fetch_table.xml"/>
  <worldbody>
    <geom name="table_top" class="collide" group="1" type="box" size="0.25 0.35 0.2"
          pos="-0.0419 0.0009 0.2" material="table_mat"/>
  </worldbody>
  <contact>
    <pair name="l_finger_table" geom1="l_finger" geom2="table_top"/>
    <pair name="r_finger_table" geom1="r_finger" geom2="table_top"/>
  </contact>
</mujoco>
