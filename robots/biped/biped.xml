<!--
  A 10-joint biped (humanoid legs, ~22 kg), authored for legged-cmorl; primitive geoms only.
  Per leg: hip yaw (z), hip roll (x), hip pitch (y), knee (y), ankle pitch (y); flat box feet.
  Sign convention: x forward, y left, z up; positive hip pitch swings the leg backward, positive knee bends the
  knee (shin backward), so a crouch is hip -a, knee 2a, ankle -a.

  Collision scheme as in the quadruped: robot geoms contype=2 conaffinity=1, floor contype=1 conaffinity=2, so
  the robot touches the floor and never itself. The feet should be the only contacts; pelvis, torso, thighs and
  shins collide so that falls are detected. Geoms of class "visual" never collide.
-->
<mujoco model="biped">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast"/>

  <default>
    <default class="biped">
      <joint damping="0.2" armature="0.02"/>
      <geom contype="2" conaffinity="1" condim="3" friction="0.6 0.005 0.0001" density="0" rgba="0.25 0.25 0.28 1"/>
      <position kp="200" kv="6" forcerange="-80 80" inheritrange="1"/>
      <default class="hip_yaw">
        <joint axis="0 0 1" range="-0.6 0.6"/>
      </default>
      <default class="hip_roll">
        <joint axis="1 0 0" range="-0.5 0.5"/>
      </default>
      <default class="hip_pitch">
        <joint axis="0 1 0" range="-1.8 0.8"/>
      </default>
      <default class="knee">
        <joint axis="0 1 0" range="0 2.3"/>
      </default>
      <default class="ankle_pitch">
        <joint axis="0 1 0" range="-0.9 0.7"/>
      </default>
      <default class="foot">
        <geom type="box" size="0.11 0.05 0.02" pos="0.03 0 -0.04" friction="1.0 0.005 0.0001" priority="1"
              rgba="0.1 0.1 0.1 1"/>
      </default>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="pelvis" pos="0 0 0.85" childclass="biped">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="4.0" diaginertia="0.03 0.02 0.035"/>
      <geom name="pelvis" type="box" size="0.07 0.13 0.05" rgba="0.85 0.85 0.88 1"/>
      <site name="imu" pos="0 0 0" size="0.01"/>
      <body name="torso" pos="0 0 0.2">
        <!-- rigidly attached (no joint): a lumped upper body so the legs carry a realistic load -->
        <inertial pos="0 0 0" mass="5.0" diaginertia="0.08 0.065 0.04"/>
        <geom name="torso" type="box" size="0.08 0.12 0.15" rgba="0.85 0.85 0.88 1"/>
      </body>

      <!-- left leg -->
      <body name="L_hip_yaw_link" pos="0 0.09 -0.06">
        <inertial pos="0 0 -0.02" mass="0.8" diaginertia="0.0012 0.0012 0.0010"/>
        <joint name="L_hip_yaw_joint" class="hip_yaw"/>
        <geom class="visual" type="cylinder" size="0.04 0.03" pos="0 0 -0.01"/>
        <body name="L_hip_roll_link" pos="0 0 -0.04">
          <inertial pos="0 0 0" mass="0.8" diaginertia="0.0012 0.0010 0.0012"/>
          <joint name="L_hip_roll_joint" class="hip_roll"/>
          <geom class="visual" type="cylinder" size="0.045 0.04" euler="0 1.5708 0"/>
          <body name="L_thigh" pos="0 0 0">
            <inertial pos="0 0 -0.15" mass="2.5" diaginertia="0.0255 0.0255 0.003"/>
            <joint name="L_hip_pitch_joint" class="hip_pitch"/>
            <geom name="L_thigh" type="capsule" size="0.045" fromto="0 0 -0.03 0 0 -0.32"/>
            <body name="L_shin" pos="0 0 -0.35">
              <inertial pos="0 0 -0.15" mass="1.8" diaginertia="0.0184 0.0184 0.002"/>
              <joint name="L_knee_joint" class="knee"/>
              <geom name="L_shin" type="capsule" size="0.035" fromto="0 0 -0.02 0 0 -0.31"/>
              <body name="L_foot_link" pos="0 0 -0.35">
                <inertial pos="0.03 0 -0.04" mass="0.6" diaginertia="0.00058 0.0025 0.0029"/>
                <joint name="L_ankle_pitch_joint" class="ankle_pitch"/>
                <geom name="L_foot" class="foot"/>
              </body>
            </body>
          </body>
        </body>
      </body>
      <!-- right leg -->
      <body name="R_hip_yaw_link" pos="0 -0.09 -0.06">
        <inertial pos="0 0 -0.02" mass="0.8" diaginertia="0.0012 0.0012 0.0010"/>
        <joint name="R_hip_yaw_joint" class="hip_yaw"/>
        <geom class="visual" type="cylinder" size="0.04 0.03" pos="0 0 -0.01"/>
        <body name="R_hip_roll_link" pos="0 0 -0.04">
          <inertial pos="0 0 0" mass="0.8" diaginertia="0.0012 0.0010 0.0012"/>
          <joint name="R_hip_roll_joint" class="hip_roll"/>
          <geom class="visual" type="cylinder" size="0.045 0.04" euler="0 1.5708 0"/>
          <body name="R_thigh" pos="0 0 0">
            <inertial pos="0 0 -0.15" mass="2.5" diaginertia="0.0255 0.0255 0.003"/>
            <joint name="R_hip_pitch_joint" class="hip_pitch"/>
            <geom name="R_thigh" type="capsule" size="0.045" fromto="0 0 -0.03 0 0 -0.32"/>
            <body name="R_shin" pos="0 0 -0.35">
              <inertial pos="0 0 -0.15" mass="1.8" diaginertia="0.0184 0.0184 0.002"/>
              <joint name="R_knee_joint" class="knee"/>
              <geom name="R_shin" type="capsule" size="0.035" fromto="0 0 -0.02 0 0 -0.31"/>
              <body name="R_foot_link" pos="0 0 -0.35">
                <inertial pos="0.03 0 -0.04" mass="0.6" diaginertia="0.00058 0.0025 0.0029"/>
                <joint name="R_ankle_pitch_joint" class="ankle_pitch"/>
                <geom name="R_foot" class="foot"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position class="biped" name="L_hip_yaw_joint" joint="L_hip_yaw_joint"/>
    <position class="biped" name="L_hip_roll_joint" joint="L_hip_roll_joint"/>
    <position class="biped" name="L_hip_pitch_joint" joint="L_hip_pitch_joint"/>
    <position class="biped" name="L_knee_joint" joint="L_knee_joint"/>
    <position class="biped" name="L_ankle_pitch_joint" joint="L_ankle_pitch_joint"/>
    <position class="biped" name="R_hip_yaw_joint" joint="R_hip_yaw_joint"/>
    <position class="biped" name="R_hip_roll_joint" joint="R_hip_roll_joint"/>
    <position class="biped" name="R_hip_pitch_joint" joint="R_hip_pitch_joint"/>
    <position class="biped" name="R_knee_joint" joint="R_knee_joint"/>
    <position class="biped" name="R_ankle_pitch_joint" joint="R_ankle_pitch_joint"/>
  </actuator>

  <sensor>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_acc" site="imu"/>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
  </sensor>

  <keyframe>
    <!-- Standing with soft knees: hip pitch -0.3, knee 0.6, ankle -0.3 (foot flat, ankle under the hip);
         pelvis z = 0.10 (hip) + 2 * 0.35 * cos(0.3) + 0.06 (ankle to sole). -->
    <key name="home"
         qpos="0 0 0.8287 1 0 0 0
               0 0 -0.3 0.6 -0.3  0 0 -0.3 0.6 -0.3"
         ctrl="0 0 -0.3 0.6 -0.3  0 0 -0.3 0.6 -0.3"/>
  </keyframe>
</mujoco>
