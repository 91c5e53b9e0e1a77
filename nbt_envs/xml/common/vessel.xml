<!--
  The vessel shared by the mug and the cup (identical by construction: both
  scenes include this file into their "object" body). Origin at the centre of
  the base, on the table surface; axis z. A hollow cylinder: outer radius
  40 mm, wall 4 mm, height 95 mm, base 6 mm thick. The wall is 24 boxes whose
  outer faces are tangent to the outer radius (the polygon deviates from the
  circle by at most R (1 / cos(pi / 24) - 1) = 0.35 mm); their top faces are the rim.
  The wall geoms were written out by a short script from R, w, H and N above.
  Include this file inside the object body: it holds geoms only.
-->
<mujoco>
  <geom name="base" class="vessel" type="cylinder" size="0.0400 0.0030" pos="0 0 0.0030"/>
  <geom name="wall_00" class="vessel" type="box" size="0.0020 0.005266 0.0445" pos="0.038000 0.000000 0.0505" quat="1.00000000 0 0 0.00000000"/>
  <geom name="wall_01" class="vessel" type="box" size="0.0020 0.005266 0.0445" pos="0.036705 0.009835 0.0505" quat="0.99144486 0 0 0.13052619"/>
  <geom name="wall_02" class="vessel" type="box" size="0.0020 0.005266 0.0445" pos="0.032909 0.019000 0.0505" quat="0.96592583 0 0 0.25881905"/>
  <geom name="wall_03" class="vessel" type="box" size="0.0020 0.005266 0.0445" pos="0.026870 0.026870 0.0505" quat="0.92387953 0 0 0.38268343"/>
  <geom name="wall_04" class="vessel" type="box" size="0.0020 0.005266 0.0445" pos="0.019000 0.032909 0.0505" quat="0.86602540 0 0 0.50000000"/>
  <geom name="wall_05" class="vessel" type="box" size="0.0020 0.005266 0.0445" pos="0.009835 0.036705 0.0505" quat="0.79335334 0 0 0.60876143"/>
  <geom name="wall_06" class="vessel" type="box" size="0.0020 0.005266 0.0445" pos="0.000000 0.038000 0.0505" quat="0.70710678 0 0 0.70710678"/>
  <geom name="wall_07" class="vessel" type="box" size="0.0020 0.005266 0.0445" pos="-0.009835 0.036705 0.0505" quat="0.60876143 0 0 0.79335334"/>
  <geom name="wall_08" class="vessel" type="box" size="0.0020 0.005266 0.0445" pos="-0.019000 0.032909 0.0505" quat="0.50000000 0 0 0.86602540"/>
  <geom name="wall_09" class="vessel" type="box" size="0.0020 0.005266 0.0445" pos="-0.026870 0.026870 0.0505" quat="0.38268343 0 0 0.92387953"/>
  <geom name="wall_10" class="vessel" type="box" size="0.0020 0.005266 0.0445" pos="-0.032909 0.019000 0.0505" quat="0.25881905 0 0 0.96592583"/>
  <geom name="wall_11" class="vessel" type="box" size="0.0020 0.005266 0.0445" pos="-0.036705 0.009835 0.0505" quat="0.13052619 0 0 0.99144486"/>
  <geom name="wall_12" class="vessel" type="box" size="0.0020 0.005266 0.0445" pos="-0.038000 0.000000 0.0505" quat="0.00000000 0 0 1.00000000"/>
  <geom name="wall_13" class="vessel" type="box" size="0.0020 0.005266 0.0445" pos="-0.036705 -0.009835 0.0505" quat="-0.13052619 0 0 0.99144486"/>
  <geom name="wall_14" class="vessel" type="box" size="0.0020 0.005266 0.0445" pos="-0.032909 -0.019000 0.0505" quat="-0.25881905 0 0 0.96592583"/>
  <geom name="wall_15" class="vessel" type="box" size="0.0020 0.005266 0.0445" pos="-0.026870 -0.026870 0.0505" quat="-0.38268343 0 0 0.92387953"/>
  <geom name="wall_16" class="vessel" type="box" size="0.0020 0.005266 0.0445" pos="-0.019000 -0.032909 0.0505" quat="-0.50000000 0 0 0.86602540"/>
  <geom name="wall_17" class="vessel" type="box" size="0.0020 0.005266 0.0445" pos="-0.009835 -0.036705 0.0505" quat="-0.60876143 0 0 0.79335334"/>
  <geom name="wall_18" class="vessel" type="box" size="0.0020 0.005266 0.0445" pos="-0.000000 -0.038000 0.0505" quat="-0.70710678 0 0 0.70710678"/>
  <geom name="wall_19" class="vessel" type="box" size="0.0020 0.005266 0.0445" pos="0.009835 -0.036705 0.0505" quat="-0.79335334 0 0 0.60876143"/>
  <geom name="wall_20" class="vessel" type="box" size="0.0020 0.005266 0.0445" pos="0.019000 -0.032909 0.0505" quat="-0.86602540 0 0 0.50000000"/>
  <geom name="wall_21" class="vessel" type="box" size="0.0020 0.005266 0.0445" pos="0.026870 -0.026870 0.0505" quat="-0.92387953 0 0 0.38268343"/>
  <geom name="wall_22" class="vessel" type="box" size="0.0020 0.005266 0.0445" pos="0.032909 -0.019000 0.0505" quat="-0.96592583 0 0 0.25881905"/>
  <geom name="wall_23" class="vessel" type="box" size="0.0020 0.005266 0.0445" pos="0.036705 -0.009835 0.0505" quat="-0.99144486 0 0 0.13052619"/>
</mujoco>
