<!--
  Door-handle task: a fixed door slab with a lever handle (rose + neck + lever).
  World frame: x along the door, y its normal (the robot stands at -y), z up.
  The body "object" (mocap, moved per episode) has its origin at the centre of
  the rose on the door face; the hidden state is the position of that origin.
-->
<mujoco model="nbt_door_handle">
  <include file="common/materials.xml"/>
  <include file="hand.xml"/>
  <worldbody>
    <camera name="viewer" pos="-0.1 -0.75 1.25" xyaxes="1 0 0 0 0.3 0.95"/>
    <body name="object" mocap="true" pos="0 0 1.0">
      <geom name="door_slab" type="box" size="0.45 0.02 0.94" pos="-0.36 0.02 -0.01" material="door"/>
      <geom name="handle_rose" type="cylinder" fromto="0 0 0 0 -0.01 0" size="0.027" material="metal"/>
      <geom name="handle_neck" type="cylinder" fromto="0 -0.01 0 0 -0.055 0" size="0.009"
            material="metal"/>
      <geom name="handle_lever" type="capsule" fromto="0 -0.055 0 -0.12 -0.055 0" size="0.01"
            material="metal"/>
    </body>
  </worldbody>
</mujoco>
