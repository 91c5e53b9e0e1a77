<!--
  The nbt-envs hand: a palm with two fingers on slide joints (so it can pinch),
  on a free-floating translational carriage.

  Hand frame (body "palm"): the palm face looks along -z, the fingers extend
  from the palm face along -z and slide along x. Opening = distance between
  the two inner faces = q(finger_left) + q(finger_right).

  Drive. The carriage "hand" has three slide joints (world x, y, z); q is the
  displacement of the palm origin from its home position (the body's pos). The
  palm's orientation relative to the carriage is the action's hand orientation,
  written into model.body_quat of "palm" before each touch (nbt_envs.touch):
  every touching action keeps its hand orientation, so rotation needs no
  dynamics. Every joint is driven compliantly by an integrated-velocity servo
  (the position target moves continuously inside MuJoCo, no Python per step)
  plus a velocity feed-forward actuator (zero tracking lag at constant speed).
  Both are force-limited, so a blocked hand pushes with at most 0.5 N per axis
  and a blocked finger with at most 0.3 N, however late the guarded move stops
  (plus the brief impact of the moving mass at touching speed).
  The moving mass is small (50 g: the effective mass of a compliant wrist), so
  that impacts at touching speed do not displace light objects. Gravity is
  compensated (gravcomp): the wrist force/torque sensor reads interaction only.

  Sensing surfaces (MuJoCo touch sensors on disjoint site volumes, in this
  order at the start of sensordata): palm, finger_left, finger_right (inner
  faces), tip_left, tip_right. Taxel images: touch_grid pads (4 x 4, normal
  force) on the palm and on both finger inner faces. Wrist force and torque
  at the palm/carriage interface.
-->
<mujoco model="nbt_hand">
  <extension>
    <plugin plugin="mujoco.sensor.touch_grid"/>
  </extension>

  <default>
    <default class="hand">
      <!-- Stiff contacts on the hand (solref 4 ms) keep penetration well below a
           millimetre. The hand touches through explicit contact pairs whose
           parameters nbt_envs.scenes.explicit_hand_contacts spells out from these
           and the touched geom's (the hand's solref/solimp weighted 100 : 1), so
           no version's mixing rule decides them. -->
      <geom type="box" contype="2" conaffinity="1" condim="3" friction="0.8 0.02 0.0001"
            solref="0.004 1" material="hand"/>
      <site type="box" group="4" rgba="0.2 0.8 0.2 0.3"/>
      <default class="hand_visual">
        <geom contype="0" conaffinity="0" group="1" mass="0"/>
      </default>
      <default class="hand_slide">
        <joint type="slide" range="-2 2" armature="0.001"/>
      </default>
      <default class="finger">
        <joint type="slide" range="0 0.06" armature="0.0005"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="hand" rgba="0.25 0.27 0.32 1" specular="0.3" shininess="0.4"/>
    <material name="hand_pad" rgba="0.75 0.45 0.2 1"/>
  </asset>

  <worldbody>
    <body name="hand" childclass="hand" pos="0 -0.5 1.6" gravcomp="1">
      <joint name="hand_x" class="hand_slide" axis="1 0 0"/>
      <joint name="hand_y" class="hand_slide" axis="0 1 0"/>
      <joint name="hand_z" class="hand_slide" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
      <body name="palm" gravcomp="1">
        <geom name="wrist" class="hand_visual" type="cylinder" size="0.028 0.03" pos="0 0 0.04"/>
        <geom name="palm" size="0.075 0.03 0.01" mass="0.03"/>
        <geom name="palm_pad" class="hand_visual" size="0.072 0.027 0.0005" pos="0 0 -0.0101"
              material="hand_pad"/>
        <site name="palm_touch" size="0.0755 0.0305 0.003" pos="0 0 -0.01"/>
        <site name="wrist_ft" type="sphere" size="0.005" pos="0 0 0.01"/>
        <site name="palm_grid" type="sphere" size="0.004" pos="0 0 0.05"/>
        <body name="finger_left" pos="0 0 -0.01" gravcomp="1">
          <joint name="finger_left" class="finger" axis="-1 0 0"/>
          <geom name="finger_left" size="0.006 0.01 0.035" pos="-0.006 0 -0.035" mass="0.005"/>
          <geom name="finger_left_pad" class="hand_visual" size="0.0005 0.009 0.032"
                pos="0.0001 0 -0.034" material="hand_pad"/>
          <site name="finger_left_touch" size="0.003 0.0105 0.0335" pos="0 0 -0.0335"/>
          <site name="tip_left_touch" size="0.0065 0.0105 0.003" pos="-0.006 0 -0.07"/>
          <site name="finger_left_grid" type="sphere" size="0.004" pos="-0.04 0 -0.035"
                zaxis="-1 0 0"/>
        </body>
        <body name="finger_right" pos="0 0 -0.01" gravcomp="1">
          <joint name="finger_right" class="finger" axis="1 0 0"/>
          <geom name="finger_right" size="0.006 0.01 0.035" pos="0.006 0 -0.035" mass="0.005"/>
          <geom name="finger_right_pad" class="hand_visual" size="0.0005 0.009 0.032"
                pos="-0.0001 0 -0.034" material="hand_pad"/>
          <site name="finger_right_touch" size="0.003 0.0105 0.0335" pos="0 0 -0.0335"/>
          <site name="tip_right_touch" size="0.0065 0.0105 0.003" pos="0.006 0 -0.07"/>
          <site name="finger_right_grid" type="sphere" size="0.004" pos="0.04 0 -0.035"
                zaxis="1 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <exclude body1="finger_left" body2="finger_right"/>
  </contact>

  <actuator>
    <!-- Order matters (nbt_envs.hand): the five position servos, then the five
         velocity feed-forwards, each in joint order x, y, z, left, right. -->
    <intvelocity name="hand_x" joint="hand_x" kp="20" actrange="-2 2" forcerange="-0.25 0.25"/>
    <intvelocity name="hand_y" joint="hand_y" kp="20" actrange="-2 2" forcerange="-0.25 0.25"/>
    <intvelocity name="hand_z" joint="hand_z" kp="20" actrange="-2 2" forcerange="-0.25 0.25"/>
    <intvelocity name="finger_left" joint="finger_left" kp="50" actrange="0 0.06"
                 forcerange="-0.15 0.15"/>
    <intvelocity name="finger_right" joint="finger_right" kp="50" actrange="0 0.06"
                 forcerange="-0.15 0.15"/>
    <velocity name="hand_vx" joint="hand_x" kv="2" forcerange="-0.25 0.25"/>
    <velocity name="hand_vy" joint="hand_y" kv="2" forcerange="-0.25 0.25"/>
    <velocity name="hand_vz" joint="hand_z" kv="2" forcerange="-0.25 0.25"/>
    <velocity name="finger_vleft" joint="finger_left" kv="1" forcerange="-0.15 0.15"/>
    <velocity name="finger_vright" joint="finger_right" kv="1" forcerange="-0.15 0.15"/>
  </actuator>

  <sensor>
    <touch name="palm" site="palm_touch"/>
    <touch name="finger_left" site="finger_left_touch"/>
    <touch name="finger_right" site="finger_right_touch"/>
    <touch name="tip_left" site="tip_left_touch"/>
    <touch name="tip_right" site="tip_right_touch"/>
    <force name="wrist_force" site="wrist_ft"/>
    <torque name="wrist_torque" site="wrist_ft"/>
    <plugin name="palm_taxels" plugin="mujoco.sensor.touch_grid" objtype="site" objname="palm_grid">
      <config key="nchannel" value="1"/>
      <config key="size" value="4 4"/>
      <config key="fov" value="104 54"/>
      <config key="gamma" value="0"/>
    </plugin>
    <plugin name="finger_left_taxels" plugin="mujoco.sensor.touch_grid" objtype="site"
            objname="finger_left_grid">
      <config key="nchannel" value="1"/>
      <config key="size" value="4 4"/>
      <config key="fov" value="30 84"/>
      <config key="gamma" value="0"/>
    </plugin>
    <plugin name="finger_right_taxels" plugin="mujoco.sensor.touch_grid" objtype="site"
            objname="finger_right_grid">
      <config key="nchannel" value="1"/>
      <config key="size" value="4 4"/>
      <config key="fov" value="30 84"/>
      <config key="gamma" value="0"/>
    </plugin>
  </sensor>
</mujoco>
