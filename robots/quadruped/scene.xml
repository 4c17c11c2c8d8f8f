<!-- The quadruped on a flat checker floor with a light: the file the tasks load. -->
<mujoco model="quadruped scene">
  <include file="quadruped.xml"/>

  <statistic center="0 0 0.2" extent="0.8"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="135" elevation="-20" offwidth="1280" offheight="720"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.4 0.6 0.8" rgb2="0 0 0" width="512" height="512"/>
    <texture name="checker" type="2d" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3"
             markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="floor" texture="checker" texuniform="true" texrepeat="5 5" reflectance="0.2"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="floor" contype="1" conaffinity="2" condim="3"
          friction="1.0 0.005 0.0001"/>
    <camera name="track" mode="trackcom" pos="1.2 -1.2 0.75" xyaxes="1 1 0 -0.2 0.2 0.9"/>
  </worldbody>
</mujoco>
