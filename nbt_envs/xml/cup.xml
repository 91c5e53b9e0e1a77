<!--
  Mug/cup task, the cup: the same vessel as the mug (common/vessel.xml), with
  no handle. Everything else is identical to mug.xml.
-->
<mujoco model="nbt_cup">
  <include file="common/materials.xml"/>
  <include file="common/table.xml"/>
  <include file="hand.xml"/>
  <worldbody>
    <camera name="viewer" pos="0 -0.6 1.05" xyaxes="1 0 0 0 0.45 0.89"/>
    <body name="object" pos="0 0 0.75">
      <freejoint name="object_free"/>
      <include file="common/vessel.xml"/>
    </body>
  </worldbody>
</mujoco>
