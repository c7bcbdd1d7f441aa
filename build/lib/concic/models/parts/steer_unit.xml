<!-- Steering half of a steer-drive unit: the steering hinge (z), the unit's mass and its
     steering motor. The composer hangs a drive_wheel part (driven, or with the "spin" class
     and no motor for the tricycle's fore wheel) at the unit's origin.

     Part names are local; the composer prefixes them with the wheel name ("front" ->
     front_unit, front_steer (joint and actuator), front_motor) and places the unit at
     (x, y, r - h'). -->
<mujoco model="steer_unit">
  <include file="defaults.xml"/>

  <worldbody>
    <body name="unit" childclass="vehicle">
      <joint name="steer" class="steer"/>
      <inertial pos="0 0 0.06" mass="0.9" diaginertia="0.0018 0.0018 0.0018"/>
      <geom name="motor" class="visual" type="cylinder" size="0.03 0.04" pos="0 0 0.12"
            rgba="0.2 0.3 0.7 1"/>
    </body>
  </worldbody>

  <actuator>
    <position name="steer" joint="steer" class="steer"/>
  </actuator>
</mujoco>
