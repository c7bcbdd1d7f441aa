<!-- CONCIC III in tricycle form (thesis 7.2): steered fore unit, two fixed driven aft wheels.

     GENERATED from models/parts/*.xml by concic.plants.mujoco.compose (write mode): edit the
     parts or concic/plants/mujoco/compose.py and regenerate, not this file
     (tests/test_compose.py). Template: the numbers are the tricycle preset's (an ASSUMED
     parameter set); concic.plants.mujoco.model rewrites every mass, inertia, position,
     size and gain from the Vehicle dataclass, so this file serves any tricycle vehicle
     file.
     Frames: base origin at the vehicle's CG at zero roll, U = +x forward, W = +y left. -->
<mujoco model="tricycle">
  <compiler autolimits="true" angle="radian"/>
  <option timestep="0.001" integrator="implicitfast"/>
  <default>
    <default class="tricycle">
      <joint armature="0" damping="0"/>
      <site group="4"/>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0"/>
      </default>
      <default class="collision">
        <geom contype="2" conaffinity="1" condim="1" group="3" density="0" solref="0.005 1"/>
        <default class="wheel">
          <geom type="cylinder" solmix="1e+06" solimp="0.9 0.9 0.001" rgba="0.1 0.1 0.1 1"/>
        </default>
      </default>
      <default class="roll">
        <joint type="hinge" axis="-1 0 0" stiffness="3400" damping="70"/>
      </default>
      <default class="steer">
        <joint type="hinge" axis="0 0 1" range="-0.825 0.825" armature="0.04"/>
        <position ctrlrange="-0.785 0.785" kp="6800" kv="34" timeconst="0.1"/>
      </default>
      <default class="drive">
        <joint type="hinge" axis="0 1 0"/>
        <motor ctrlrange="-20 20" forcerange="-20 20"/>
      </default>
      <default class="spin">
        <joint type="hinge" axis="0 1 0"/>
      </default>
      <default class="swivel">
        <joint type="hinge" axis="0 0 1" armature="0.002" damping="0.001"/>
      </default>
      <default class="contact">
        <site type="sphere" size="0.1" rgba="1 0.5 0 0.2"/>
      </default>
    </default>
  </default>
  <worldbody>
    <body name="base" childclass="tricycle" pos="0 0 0.3">
      <freejoint name="base"/>
      <inertial pos="0.0255754 0 0.0665366" mass="22.42" diaginertia="0.55 0.55 0.55"/>
      <site name="imu" size="0.02"/>
      <geom name="chassis" class="visual" type="box" size="0.45 0.28 0.01" pos="0 0 -0.12" rgba="0.4 0.4 0.45 1"/>
      <body name="sprung" pos="0 0 -0.12">
        <joint name="roll" class="roll"/>
        <inertial pos="0 0 0.12" mass="120" diaginertia="7.49 14.8 14.8"/>
        <geom name="shell" class="visual" type="box" size="0.5 0.325 0.25" pos="0 0 0.12" rgba="0.85 0.55 0.1 0.6"/>
        <geom name="shell_collision" class="collision" type="box" size="0.5 0.325 0.25" pos="0 0 0.12"/>
      </body>
      <body name="front_unit" pos="0.38 0 -0.225">
        <joint name="front_steer" class="steer"/>
        <inertial pos="0 0 0.06" mass="0.9" diaginertia="0.0018 0.0018 0.0018"/>
        <geom name="front_motor" class="visual" type="cylinder" size="0.03 0.04" pos="0 0 0.12" rgba="0.2 0.3 0.7 1"/>
        <body name="front_wheel">
          <joint name="front_wheel" class="spin"/>
          <inertial pos="0 0 0" mass="1.99" diaginertia="0.0028 0.0056 0.0028"/>
          <geom name="front_tyre" class="wheel" size="0.075 0.02" zaxis="0 1 0"/>
          <site name="front_contact" class="contact" size="0.1"/>
        </body>
      </body>
      <body name="rear_left_wheel" pos="-0.42 0.25 -0.225">
        <joint name="rear_left_wheel" class="drive"/>
        <inertial pos="0 0 0" mass="1.99" diaginertia="0.0028 0.0056 0.0028"/>
        <geom name="rear_left_tyre" class="wheel" size="0.075 0.02" zaxis="0 1 0"/>
        <site name="rear_left_contact" class="contact" size="0.1"/>
      </body>
      <body name="rear_right_wheel" pos="-0.42 -0.25 -0.225">
        <joint name="rear_right_wheel" class="drive"/>
        <inertial pos="0 0 0" mass="1.99" diaginertia="0.0028 0.0056 0.0028"/>
        <geom name="rear_right_tyre" class="wheel" size="0.075 0.02" zaxis="0 1 0"/>
        <site name="rear_right_contact" class="contact" size="0.1"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="front_steer" class="steer" joint="front_steer"/>
    <motor name="rear_left_wheel" class="drive" joint="rear_left_wheel"/>
    <motor name="rear_right_wheel" class="drive" joint="rear_right_wheel"/>
  </actuator>
  <sensor>
    <touch name="front_load" site="front_contact"/>
    <touch name="rear_left_load" site="rear_left_contact"/>
    <touch name="rear_right_load" site="rear_right_contact"/>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_accel" site="imu"/>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
  </sensor>
  <keyframe>
    <key name="home" qpos="0 0 0.3 1 0 0 0 0 0 0 0 0" act="0"/>
  </keyframe>
</mujoco>
