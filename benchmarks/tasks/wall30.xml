<!-- wall30_slide.toml: a low wall turned 30 degrees about z, its face's normal (0.5, -0.866, 0). -->
<mujoco model="wall30">
  <worldbody>
    <frame name="robot_base" pos="0 0 0"/>
    <geom name="table" type="box" pos="0.45 0 -0.02" size="0.6 0.6 0.02" friction="0.3 0.005 0.0001"/>
    <geom name="wall" type="box" pos="0.5 0.30 0.03" euler="0 0 30" size="0.2 0.02 0.03" friction="0.4 0.005 0.0001"/>
  </worldbody>
</mujoco>
