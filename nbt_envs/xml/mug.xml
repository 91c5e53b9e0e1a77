<!--
  Mug/cup task, the mug: the vessel of common/vessel.xml plus a handle on the
  +y side, away from the viewer (camera "viewer" looks along +y), so it is out
  of view. The cup (cup.xml) is the same file without the handle.
  The object is a free body resting on the table; its origin is the centre of
  the base on the table surface. Hidden state: the position of that origin
  (the table moves with it: its height is uncertain too).
-->
<mujoco model="nbt_mug">
  <include file="common/materials.xml"/>
  <include file="common/table.xml"/>
  <include file="hand.xml"/>
  <worldbody>
    <camera name="viewer" pos="0 -0.6 1.05" xyaxes="1 0 0 0 0.45 0.89"/>
    <body name="object" pos="0 0 0.75">
      <freejoint name="object_free"/>
      <include file="common/vessel.xml"/>
      <geom name="handle_upper" class="vessel" type="capsule" size="0.005"
            fromto="0 0.038 0.075 0 0.066 0.075"/>
      <geom name="handle_lower" class="vessel" type="capsule" size="0.005"
            fromto="0 0.038 0.025 0 0.066 0.025"/>
      <geom name="handle_grip" class="vessel" type="capsule" size="0.005"
            fromto="0 0.066 0.025 0 0.066 0.075"/>
    </body>
  </worldbody>
</mujoco>
