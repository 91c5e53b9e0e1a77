<!-- Shared look of every nbt-envs scene: materials, textures, lights, simulator options. -->
<mujoco>
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="pyramidal"/>
  <default>
    <!-- The ceramic of the mug and the cup (common/vessel.xml). -->
    <default class="vessel">
      <geom material="ceramic" density="2300" friction="1 0.005 0.0001"/>
    </default>
  </default>
  <visual>
    <headlight diffuse="0.5 0.5 0.5" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="150" elevation="-25" offwidth="640" offheight="480"/>
    <quality shadowsize="2048"/>
  </visual>
  <asset>
    <texture name="skybox" type="skybox" builtin="gradient" rgb1="0.55 0.65 0.75" rgb2="0.1 0.12 0.15"
             width="256" height="256"/>
    <texture name="floor" type="2d" builtin="checker" rgb1="0.3 0.32 0.35" rgb2="0.22 0.24 0.27"
             width="256" height="256"/>
    <texture name="wood" type="2d" builtin="flat" rgb1="0.55 0.4 0.25" width="64" height="64"
             mark="random" random="0.05" markrgb="0.45 0.32 0.2"/>
    <material name="floor" texture="floor" texrepeat="8 8" reflectance="0.05"/>
    <material name="wood" texture="wood" texrepeat="2 2" specular="0.1"/>
    <material name="door" rgba="0.82 0.8 0.74 1" specular="0.1"/>
    <material name="metal" rgba="0.72 0.73 0.76 1" specular="0.8" shininess="0.8" reflectance="0.1"/>
    <material name="ceramic" rgba="0.86 0.3 0.25 1" specular="0.4" shininess="0.6"/>
    <material name="plastic_red" rgba="0.8 0.15 0.1 1" specular="0.3"/>
  </asset>
  <worldbody>
    <light name="key" pos="0.6 -1.2 2.6" dir="-0.3 0.5 -1" diffuse="0.7 0.7 0.7" castshadow="true"/>
    <light name="fill" pos="-1 -0.5 2.2" dir="0.4 0.2 -1" diffuse="0.3 0.3 0.3" castshadow="false"/>
    <geom name="floor" type="plane" size="3 3 0.05" material="floor" contype="1" conaffinity="1"/>
  </worldbody>
</mujoco>
