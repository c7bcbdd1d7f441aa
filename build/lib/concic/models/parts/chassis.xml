<!-- Base on a free joint, sprung body on the roll hinge, IMU: every layout's core.

     Frames: the base origin is the vehicle's CG at zero roll, h' above the ground,
     U = +x forward, W = +y left. The roll hinge (axis -x, so roll > 0 leans toward +W as
     in equations.md) sits h below the CG, on the roll axis. Names here are final. -->
<mujoco model="chassis">
  <include file="defaults.xml"/>

  <worldbody>
    <body name="base" pos="0 0 0.3" childclass="vehicle">
      <freejoint name="base"/>
      <inertial pos="0 0 0.078" mass="22.42" diaginertia="0.55 0.55 0.55"/>
      <site name="imu" size="0.02"/>
      <geom name="chassis" class="visual" type="box" size="0.45 0.28 0.01" pos="0 0 -0.12"
            rgba="0.4 0.4 0.45 1"/>
      <body name="sprung" pos="0 0 -0.12">
        <joint name="roll" class="roll"/>
        <inertial pos="0 0 0.12" mass="120" diaginertia="7.49 14.8 14.8"/>
        <geom name="shell" class="visual" type="box" size="0.5 0.325 0.25" pos="0 0 0.12"
              rgba="0.85 0.55 0.1 0.6"/>
        <geom name="shell_collision" class="collision" type="box" size="0.5 0.325 0.25"
              pos="0 0 0.12"/>
      </body>
    </body>
  </worldbody>

  <sensor>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_accel" site="imu"/>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
  </sensor>
</mujoco>
