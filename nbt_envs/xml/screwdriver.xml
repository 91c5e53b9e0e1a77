<!--
  Screwdriver task: a screwdriver lying on the table along x (handle, shaft,
  blade tip). The handle radius r is a parameter: this file holds the nominal
  r = 14 mm; nbt_envs.scenes builds the variant for any r in [8, 20] mm by
  setting the handle's radius and the body's height (the handle rests on the
  table, its axis at height r). The object is a free body; its origin lies on
  the handle axis, at the centre of the handle. Hidden state: the position of
  the table-contact point below that origin, with the table (its height is
  uncertain too), and r.
  The handle's contacts have rolling friction (condim 6, 6 mm): a real grip is
  fluted or hexagonal and does not roll away like a smooth cylinder. Without it a
  sideways touch set the handle rolling by centimetres over an episode.
-->
<mujoco model="nbt_screwdriver">
  <include file="common/materials.xml"/>
  <include file="common/table.xml"/>
  <include file="hand.xml"/>
  <worldbody>
    <camera name="viewer" pos="0.05 -0.55 1.05" xyaxes="1 0 0 0 0.45 0.89"/>
    <body name="object" pos="0 0 0.764">
      <freejoint name="object_free"/>
      <geom name="handle" type="cylinder" fromto="-0.05 0 0 0.05 0 0" size="0.014"
            material="plastic_red" density="1200" friction="1 0.005 0.006" condim="6"/>
      <geom name="shaft" type="cylinder" fromto="0.05 0 0 0.16 0 0" size="0.003"
            material="metal" density="7800" friction="0.6 0.005 0.0001"/>
      <geom name="tip" type="box" size="0.006 0.0035 0.0009" pos="0.166 0 0"
            material="metal" density="7800" friction="0.6 0.005 0.0001"/>
    </body>
  </worldbody>
</mujoco>
