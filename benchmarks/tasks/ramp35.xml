<!-- ramp35_retouch.toml: a ramp tilted 35 degrees about y, normal (sin 35, 0, cos 35). -->
<mujoco model="ramp35">
  <worldbody>
    <frame name="robot_base" pos="0 0 0"/>
    <geom name="table" type="box" pos="0.45 0 -0.02" size="0.6 0.6 0.02" rgba="0.62 0.5 0.38 1"
          friction="0.3 0.005 0.0001"/>
    <geom name="ramp" type="box" pos="0.5 0 0.05" euler="0 35 0" size="0.1 0.1 0.02" rgba="0.45 0.55 0.7 1"
          friction="0.6 0.005 0.0001"/>
    <geom name="floor" type="plane" pos="0 0 -0.75" size="3 3 0.1" rgba="0.85 0.85 0.85 1" contype="0" conaffinity="0"/>
  </worldbody>
</mujoco>
