<!-- Shared by every concic layout: compiler, option and the default classes.

     The composer (concic.sim.compose) renames the top class "vehicle" to the layout's
     model name. Wheel-ground contacts are frictionless (condim 1): the tyre forces come
     from concic.sim.tyres. -->
<mujoco model="defaults">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast"/>

  <default>
    <default class="vehicle">
      <joint damping="0" armature="0"/>
      <site group="4"/>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" density="0"/>
      </default>
      <default class="collision">
        <geom group="3" contype="2" conaffinity="1" condim="1" density="0" solref="0.005 1"/>
        <default class="wheel">
          <geom type="cylinder" rgba="0.1 0.1 0.1 1" solimp="0.9 0.9 0.001" solmix="1000000"/>
        </default>
      </default>
      <default class="roll">
        <joint type="hinge" axis="-1 0 0" stiffness="3400" damping="70"/>
      </default>
      <default class="steer">
        <joint type="hinge" axis="0 0 1" range="-0.825 0.825" armature="0.04"/>
        <position kp="6800" kv="34" timeconst="0.1" ctrlrange="-0.785 0.785"/>
      </default>
      <default class="drive">
        <joint type="hinge" axis="0 1 0"/>
        <motor ctrlrange="-20 20" forcerange="-20 20"/>
      </default>
      <default class="spin">
        <joint type="hinge" axis="0 1 0"/>
      </default>
      <default class="swivel">
        <joint type="hinge" axis="0 0 1" damping="0.001" armature="0.002"/>
      </default>
      <default class="contact">
        <site type="sphere" size="0.1" rgba="1 0.5 0 0.2"/>
      </default>
    </default>
  </default>
</mujoco>
