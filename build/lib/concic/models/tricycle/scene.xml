<!-- tricycle scene (open this in the MuJoCo viewer). GENERATED from
     models/parts/floor.xml by concic.plants.mujoco.compose (write mode). -->
<mujoco model="tricycle scene">
  <include file="tricycle.xml"/>
  <statistic extent="2" center="0 0 0.3"/>
  <visual>
    <global azimuth="120" elevation="-20"/>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.6 0.6 0.6" specular="0 0 0"/>
  </visual>
  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512" height="3072"/>
    <texture name="groundplane" type="2d" builtin="checker" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3" mark="edge" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texrepeat="5 5" texuniform="true" reflectance="0.2"/>
  </asset>
  <worldbody>
    <light directional="true" pos="0 0 3" dir="0 0 -1"/>
    <geom name="floor" type="plane" contype="1" conaffinity="1" condim="1" size="0 0 0.05" material="groundplane"/>
  </worldbody>
</mujoco>
