<!-- edge_slide_off.toml: a soft platform (solref 0.08 s) on the table. -->
<mujoco model="edge">
  <worldbody>
    <frame name="robot_base" pos="0 0 0"/>
    <geom name="table" type="box" pos="0.45 0 -0.02" size="0.6 0.6 0.02" friction="0.3 0.005 0.0001"/>
    <geom name="platform" type="box" pos="0.45 -0.05 0.02" size="0.08 0.08 0.02" friction="0.4 0.005 0.0001" solref="0.08 1"/>
  </worldbody>
</mujoco>
