<!-- Differential drive (CONCIC II layout, thesis 7.4): driven side wheels, fore and aft casters.

     GENERATED from models/parts/*.xml by concic.plants.mujoco.compose (write mode): edit the
     parts or concic/plants/mujoco/compose.py and regenerate, not this file
     (tests/test_compose.py). Template: the numbers are the diffdrive preset's (an ASSUMED
     parameter set); concic.plants.mujoco.model rewrites every mass, inertia, position,
     size and gain from the Vehicle dataclass, so this file serves any diffdrive vehicle
     file.
     Frames: base origin at the vehicle's CG at zero roll, U = +x forward, W = +y left. -->
<mujoco model="diffdrive">
  <compiler autolimits="true" angle="radian"/>
  <option timestep="0.001" integrator="implicitfast"/>
  <default>
    <default class="diffdrive">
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
    <body name="base" childclass="diffdrive" pos="0 0 0.3">
      <freejoint name="base"/>
      <inertial pos="0.00200714 0 0.0594781" mass="22.42" diaginertia="0.55 0.55 0.55"/>
      <site name="imu" size="0.02"/>
      <geom name="chassis" class="visual" type="box" size="0.45 0.28 0.01" pos="0 0 -0.12" rgba="0.4 0.4 0.45 1"/>
      <body name="sprung" pos="0 0 -0.12">
        <joint name="roll" class="roll"/>
        <inertial pos="0 0 0.12" mass="120" diaginertia="7.49 14.8 14.8"/>
        <geom name="shell" class="visual" type="box" size="0.5 0.325 0.25" pos="0 0 0.12" rgba="0.85 0.55 0.1 0.6"/>
        <geom name="shell_collision" class="collision" type="box" size="0.5 0.325 0.25" pos="0 0 0.12"/>
      </body>
      <body name="drive_left_wheel" pos="0 0.3 -0.225">
        <joint name="drive_left_wheel" class="drive"/>
        <inertial pos="0 0 0" mass="1.99" diaginertia="0.0028 0.0056 0.0028"/>
        <geom name="drive_left_tyre" class="wheel" size="0.075 0.02" zaxis="0 1 0"/>
        <site name="drive_left_contact" class="contact" size="0.1"/>
      </body>
      <body name="drive_right_wheel" pos="0 -0.3 -0.225">
        <joint name="drive_right_wheel" class="drive"/>
        <inertial pos="0 0 0" mass="1.99" diaginertia="0.0028 0.0056 0.0028"/>
        <geom name="drive_right_tyre" class="wheel" size="0.075 0.02" zaxis="0 1 0"/>
        <site name="drive_right_contact" class="contact" size="0.1"/>
      </body>
      <body name="caster_front_fork" pos="0.4 0 -0.25">
        <joint name="caster_front_swivel" class="swivel"/>
        <inertial pos="-0.015 0 0.02" mass="0.3" diaginertia="0.00015 0.00015 0.00015"/>
        <geom name="caster_front_stem" class="visual" type="capsule" size="0.008" fromto="0 0 0.06 -0.03 0 0" rgba="0.6 0.6 0.6 1"/>
        <body name="caster_front_wheel" pos="-0.03 0 0">
          <joint name="caster_front_wheel" class="spin"/>
          <inertial pos="0 0 0" mass="0.6" diaginertia="0.000375 0.00075 0.000375"/>
          <geom name="caster_front_tyre" class="wheel" size="0.05 0.015" zaxis="0 1 0"/>
          <site name="caster_front_contact" class="contact" size="0.065"/>
        </body>
      </body>
      <body name="caster_rear_fork" pos="-0.4 0 -0.25">
        <joint name="caster_rear_swivel" class="swivel"/>
        <inertial pos="-0.015 0 0.02" mass="0.3" diaginertia="0.00015 0.00015 0.00015"/>
        <geom name="caster_rear_stem" class="visual" type="capsule" size="0.008" fromto="0 0 0.06 -0.03 0 0" rgba="0.6 0.6 0.6 1"/>
        <body name="caster_rear_wheel" pos="-0.03 0 0">
          <joint name="caster_rear_wheel" class="spin"/>
          <inertial pos="0 0 0" mass="0.6" diaginertia="0.000375 0.00075 0.000375"/>
          <geom name="caster_rear_tyre" class="wheel" size="0.05 0.015" zaxis="0 1 0"/>
          <site name="caster_rear_contact" class="contact" size="0.065"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="drive_left_wheel" class="drive" joint="drive_left_wheel"/>
    <motor name="drive_right_wheel" class="drive" joint="drive_right_wheel"/>
  </actuator>
  <sensor>
    <touch name="drive_left_load" site="drive_left_contact"/>
    <touch name="drive_right_load" site="drive_right_contact"/>
    <touch name="caster_front_load" site="caster_front_contact"/>
    <touch name="caster_rear_load" site="caster_rear_contact"/>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_accel" site="imu"/>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
  </sensor>
  <keyframe>
    <key name="home" qpos="0 0 0.3 1 0 0 0 0 0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
