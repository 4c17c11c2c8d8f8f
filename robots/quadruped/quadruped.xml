<!--
  A Go2-class 12-joint quadruped, authored for legged-cmorl from public dimensions (hip offsets, link lengths,
  masses, joint ranges); primitive geoms only so that mj_step stays fast on a CPU.

  Collision scheme: every collision geom has contype=2 conaffinity=1 and the floor contype=1 conaffinity=2, so a robot
  geom touches the floor but never another robot geom (self-collision off). Only the feet (sphere, friction 1.0)
  are meant to touch the floor; trunk, thigh and calf capsules collide too so that falls are detected.
  Geoms of class "visual" are drawn but never collide.
-->
<mujoco model="quadruped">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast"/>

  <default>
    <default class="quadruped">
      <joint damping="0.1" armature="0.01" frictionloss="0.0"/>
      <geom contype="2" conaffinity="1" condim="3" friction="0.6 0.005 0.0001" density="0" rgba="0.2 0.2 0.22 1"/>
      <position kp="40" kv="1" forcerange="-25 25" inheritrange="1"/>
      <default class="hip">
        <joint axis="1 0 0" range="-1.0472 1.0472"/>
      </default>
      <default class="thigh">
        <joint axis="0 1 0" range="-1.5708 3.4907"/>
      </default>
      <default class="calf">
        <joint axis="0 1 0" range="-2.7227 -0.83776"/>
      </default>
      <default class="foot">
        <geom type="sphere" size="0.022" pos="0 0 -0.213" friction="1.0 0.005 0.0001" priority="1"
              rgba="0.1 0.1 0.1 1"/>
      </default>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" pos="0 0 0.29" childclass="quadruped">
      <freejoint name="root"/>
      <inertial pos="0.021 0 -0.005" mass="6.92" diaginertia="0.0245 0.098 0.107"/>
      <geom name="trunk" type="box" size="0.188 0.047 0.057" rgba="0.85 0.85 0.88 1"/>
      <geom name="head" class="visual" type="box" size="0.03 0.04 0.035" pos="0.21 0 0.01" rgba="0.15 0.15 0.17 1"/>
      <site name="imu" pos="0 0 0" size="0.01"/>

      <!-- front left -->
      <body name="FL_hip" pos="0.1934 0.0465 0">
        <inertial pos="-0.005 0.002 0" mass="0.68" diaginertia="0.00048 0.00088 0.0006"/>
        <joint name="FL_hip_joint" class="hip"/>
        <geom class="visual" type="cylinder" size="0.046 0.02" pos="0 0.055 0" euler="1.5708 0 0"/>
        <body name="FL_thigh" pos="0 0.0955 0">
          <inertial pos="-0.004 -0.022 -0.033" mass="1.15" diaginertia="0.0058 0.0058 0.001"/>
          <joint name="FL_thigh_joint" class="thigh"/>
          <geom name="FL_thigh" type="capsule" size="0.02" fromto="0 0 0 0 0 -0.2"/>
          <body name="FL_calf" pos="0 0 -0.213">
            <inertial pos="0.005 0 -0.12" mass="0.19" diaginertia="0.0013 0.0013 0.00004"/>
            <joint name="FL_calf_joint" class="calf"/>
            <geom name="FL_calf" type="capsule" size="0.013" fromto="0 0 0 0 0 -0.19"/>
            <geom name="FL_foot" class="foot"/>
          </body>
        </body>
      </body>

      <!-- front right -->
      <body name="FR_hip" pos="0.1934 -0.0465 0">
        <inertial pos="-0.005 -0.002 0" mass="0.68" diaginertia="0.00048 0.00088 0.0006"/>
        <joint name="FR_hip_joint" class="hip"/>
        <geom class="visual" type="cylinder" size="0.046 0.02" pos="0 -0.055 0" euler="1.5708 0 0"/>
        <body name="FR_thigh" pos="0 -0.0955 0">
          <inertial pos="-0.004 0.022 -0.033" mass="1.15" diaginertia="0.0058 0.0058 0.001"/>
          <joint name="FR_thigh_joint" class="thigh"/>
          <geom name="FR_thigh" type="capsule" size="0.02" fromto="0 0 0 0 0 -0.2"/>
          <body name="FR_calf" pos="0 0 -0.213">
            <inertial pos="0.005 0 -0.12" mass="0.19" diaginertia="0.0013 0.0013 0.00004"/>
            <joint name="FR_calf_joint" class="calf"/>
            <geom name="FR_calf" type="capsule" size="0.013" fromto="0 0 0 0 0 -0.19"/>
            <geom name="FR_foot" class="foot"/>
          </body>
        </body>
      </body>

      <!-- rear left -->
      <body name="RL_hip" pos="-0.1934 0.0465 0">
        <inertial pos="0.005 0.002 0" mass="0.68" diaginertia="0.00048 0.00088 0.0006"/>
        <joint name="RL_hip_joint" class="hip"/>
        <geom class="visual" type="cylinder" size="0.046 0.02" pos="0 0.055 0" euler="1.5708 0 0"/>
        <body name="RL_thigh" pos="0 0.0955 0">
          <inertial pos="-0.004 -0.022 -0.033" mass="1.15" diaginertia="0.0058 0.0058 0.001"/>
          <joint name="RL_thigh_joint" class="thigh"/>
          <geom name="RL_thigh" type="capsule" size="0.02" fromto="0 0 0 0 0 -0.2"/>
          <body name="RL_calf" pos="0 0 -0.213">
            <inertial pos="0.005 0 -0.12" mass="0.19" diaginertia="0.0013 0.0013 0.00004"/>
            <joint name="RL_calf_joint" class="calf"/>
            <geom name="RL_calf" type="capsule" size="0.013" fromto="0 0 0 0 0 -0.19"/>
            <geom name="RL_foot" class="foot"/>
          </body>
        </body>
      </body>

      <!-- rear right -->
      <body name="RR_hip" pos="-0.1934 -0.0465 0">
        <inertial pos="0.005 -0.002 0" mass="0.68" diaginertia="0.00048 0.00088 0.0006"/>
        <joint name="RR_hip_joint" class="hip"/>
        <geom class="visual" type="cylinder" size="0.046 0.02" pos="0 -0.055 0" euler="1.5708 0 0"/>
        <body name="RR_thigh" pos="0 -0.0955 0">
          <inertial pos="-0.004 0.022 -0.033" mass="1.15" diaginertia="0.0058 0.0058 0.001"/>
          <joint name="RR_thigh_joint" class="thigh"/>
          <geom name="RR_thigh" type="capsule" size="0.02" fromto="0 0 0 0 0 -0.2"/>
          <body name="RR_calf" pos="0 0 -0.213">
            <inertial pos="0.005 0 -0.12" mass="0.19" diaginertia="0.0013 0.0013 0.00004"/>
            <joint name="RR_calf_joint" class="calf"/>
            <geom name="RR_calf" type="capsule" size="0.013" fromto="0 0 0 0 0 -0.19"/>
            <geom name="RR_foot" class="foot"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position class="quadruped" name="FL_hip_joint" joint="FL_hip_joint"/>
    <position class="quadruped" name="FL_thigh_joint" joint="FL_thigh_joint"/>
    <position class="quadruped" name="FL_calf_joint" joint="FL_calf_joint"/>
    <position class="quadruped" name="FR_hip_joint" joint="FR_hip_joint"/>
    <position class="quadruped" name="FR_thigh_joint" joint="FR_thigh_joint"/>
    <position class="quadruped" name="FR_calf_joint" joint="FR_calf_joint"/>
    <position class="quadruped" name="RL_hip_joint" joint="RL_hip_joint"/>
    <position class="quadruped" name="RL_thigh_joint" joint="RL_thigh_joint"/>
    <position class="quadruped" name="RL_calf_joint" joint="RL_calf_joint"/>
    <position class="quadruped" name="RR_hip_joint" joint="RR_hip_joint"/>
    <position class="quadruped" name="RR_thigh_joint" joint="RR_thigh_joint"/>
    <position class="quadruped" name="RR_calf_joint" joint="RR_calf_joint"/>
  </actuator>

  <sensor>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_acc" site="imu"/>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
  </sensor>

  <keyframe>
    <!-- Standing: hip 0, thigh 0.8, calf -1.5; base z = 0.213 * (cos(0.8) + cos(0.7)) + 0.022 (feet just touching). -->
    <key name="home"
         qpos="0 0 0.3333 1 0 0 0
               0 0.8 -1.5  0 0.8 -1.5  0 0.8 -1.5  0 0.8 -1.5"
         ctrl="0 0.8 -1.5  0 0.8 -1.5  0 0.8 -1.5  0 0.8 -1.5"/>
  </keyframe>
</mujoco>
