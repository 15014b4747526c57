<!-- wall_slide_rough.toml: a 30 cm wall at friction 1.0 (face at y = 0.25) and an 18 cm stop against it (face at x = 0.60). -->
<mujoco model="wall_rough">
  <worldbody>
    <frame name="robot_base" pos="0 0 0"/>
    <geom name="table" type="box" pos="0.45 0 -0.02" size="0.6 0.6 0.02" friction="0.3 0.005 0.0001"/>
    <geom name="wall" type="box" pos="0.5 0.27 0.15" size="0.3 0.02 0.15" friction="1.0 0.005 0.0001"/>
    <geom name="stop" type="box" pos="0.62 0.22 0.09" size="0.02 0.03 0.09" friction="0.5 0.005 0.0001"/>
  </worldbody>
</mujoco>
