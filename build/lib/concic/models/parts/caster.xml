<!-- Passive caster: free swivel (z) with a fork carrying a wheel that trails the swivel axis.

     Part names are local; the composer prefixes them with the caster's wheel name
     ("caster_left" -> caster_left_fork, caster_left_swivel, caster_left_stem,
     caster_left_wheel, caster_left_tyre, caster_left_contact, caster_left_load) and places
     the swivel at (x, y, r - h'). -->
<mujoco model="caster">
  <include file="defaults.xml"/>

  <worldbody>
    <body name="fork" childclass="vehicle">
      <joint name="swivel" class="swivel"/>
      <inertial pos="-0.015 0 0.02" mass="0.3" diaginertia="0.00015 0.00015 0.00015"/>
      <geom name="stem" class="visual" type="capsule" size="0.008" fromto="0 0 0.06 -0.03 0 0"
            rgba="0.6 0.6 0.6 1"/>
      <body name="wheel" pos="-0.03 0 0">
        <joint name="wheel" class="spin"/>
        <inertial pos="0 0 0" mass="0.6" diaginertia="0.000375 0.00075 0.000375"/>
        <geom name="tyre" class="wheel" size="0.05 0.015" zaxis="0 1 0"/>
        <site name="contact" class="contact" size="0.065"/>
      </body>
    </body>
  </worldbody>

  <sensor>
    <touch name="load" site="contact"/>
  </sensor>
</mujoco>
