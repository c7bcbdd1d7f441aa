<!-- Steer-drive unit: steering hinge (z) carrying a driven wheel (hinge about y).

     Part names are local; the composer prefixes each with the unit's wheel name
     ("front" -> front_unit, front_steer, front_wheel, front_tyre, front_contact, front_load,
     actuators front_steer and front_wheel) and places the unit at (x, y, r - h').
     An undriven unit (tricycle fore wheel) gets the "spin" class and loses its motor. -->
<mujoco model="steer_unit">
  <include file="defaults.xml"/>

  <worldbody>
    <body name="unit" childclass="vehicle">
      <joint name="steer" class="steer"/>
      <inertial pos="0 0 0.06" mass="0.9" diaginertia="0.0018 0.0018 0.0018"/>
      <geom name="motor" class="visual" type="cylinder" size="0.03 0.04" pos="0 0 0.12"
            rgba="0.2 0.3 0.7 1"/>
      <body name="wheel">
        <joint name="wheel" class="drive"/>
        <inertial pos="0 0 0" mass="1.99" diaginertia="0.0028 0.0056 0.0028"/>
        <geom name="tyre" class="wheel" size="0.075 0.02" zaxis="0 1 0"/>
        <site name="contact" class="contact" size="0.1"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="steer" joint="steer" class="steer"/>
    <motor name="wheel" joint="wheel" class="drive"/>
  </actuator>

  <sensor>
    <touch name="load" site="contact"/>
  </sensor>
</mujoco>
