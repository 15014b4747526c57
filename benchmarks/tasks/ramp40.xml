<!-- ramp40_slide_up.toml: a ramp tilted 40 degrees about x (rising towards +y) at friction 0.8. -->
<mujoco model="ramp40">
  <worldbody>
    <frame name="robot_base" pos="0 0 0"/>
    <geom name="table" type="box" pos="0.45 0 -0.02" size="0.6 0.6 0.02" friction="0.3 0.005 0.0001"/>
    <geom name="ramp" type="box" pos="0.5 0 0.06" euler="40 0 0" size="0.1 0.1 0.02" friction="0.8 0.005 0.0001"/>
  </worldbody>
</mujoco>
