<!--
  A table whose top surface is at the table body's origin. The body is a mocap
  body so that an episode can move the table (its height is part of the
  hidden state of the table-top tasks). Collision uses a plane (exact, cheap,
  stable resting contacts); the box top and legs are visual only.
-->
<mujoco>
  <worldbody>
    <body name="table" mocap="true" pos="0 0 0.75">
      <geom name="table_top" type="plane" size="0.45 0.35 0.01" material="wood"
            contype="1" conaffinity="1" friction="1 0.005 0.0001"/>
      <geom name="table_slab" type="box" size="0.45 0.35 0.015" pos="0 0 -0.0151" material="wood"
            contype="0" conaffinity="0" group="1"/>
      <geom name="table_leg1" type="box" size="0.025 0.025 0.36" pos="0.4 0.3 -0.39"
            material="wood" contype="0" conaffinity="0" group="1"/>
      <geom name="table_leg2" type="box" size="0.025 0.025 0.36" pos="-0.4 0.3 -0.39"
            material="wood" contype="0" conaffinity="0" group="1"/>
      <geom name="table_leg3" type="box" size="0.025 0.025 0.36" pos="0.4 -0.3 -0.39"
            material="wood" contype="0" conaffinity="0" group="1"/>
      <geom name="table_leg4" type="box" size="0.025 0.025 0.36" pos="-0.4 -0.3 -0.39"
            material="wood" contype="0" conaffinity="0" group="1"/>
    </body>
  </worldbody>
</mujoco>
