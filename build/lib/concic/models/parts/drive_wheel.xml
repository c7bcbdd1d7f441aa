<!-- Driven wheel (hinge about y) with its motor and load sensor: fixed on the base
     (tricycle aft wheels, diffdrive side wheels) or hung in a steer_unit.

     Part names are local; the composer prefixes them with the wheel name
     ("rear_left" -> rear_left_wheel (body, joint, actuator), rear_left_tyre,
     rear_left_contact, rear_left_load) and places the wheel centre at (x, y, r - h'). -->
<mujoco model="drive_wheel">
  <include file="defaults.xml"/>

  <worldbody>
    <body name="wheel" childclass="vehicle">
      <joint name="wheel" class="drive"/>
      <inertial pos="0 0 0" mass="1.99" diaginertia="0.0028 0.0056 0.0028"/>
      <geom name="tyre" class="wheel" size="0.075 0.02" zaxis="0 1 0"/>
      <site name="contact" class="contact" size="0.1"/>
    </body>
  </worldbody>

  <actuator>
    <motor name="wheel" joint="wheel" class="drive"/>
  </actuator>

  <sensor>
    <touch name="load" site="contact"/>
  </sensor>
</mujoco>
