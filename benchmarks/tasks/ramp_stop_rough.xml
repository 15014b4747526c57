<!-- ramp_stop_rough.toml: ramp_stop.xml with the ramp at friction 1.0. -->
<mujoco model="ramp_stop">
  <worldbody>
    <frame name="robot_base" pos="0 0 0"/>
    <geom name="table" type="box" pos="0.45 0 -0.02" size="0.6 0.6 0.02" friction="0.3 0.005 0.0001"/>
    <geom name="ramp" type="box" pos="0.5 0 0.05" euler="25 0 0" size="0.1 0.1 0.02" friction="1.0 0.005 0.0001"/>
    <geom name="stop" type="box" pos="0.5 -0.08 0.06" size="0.06 0.02 0.06" friction="0.3 0.005 0.0001" solref="0.01 1"/>
  </worldbody>
</mujoco>
