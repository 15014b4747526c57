<!-- steel_rough.toml: a steel-stiff table (solref 0.004 s) at friction 1.0 and a soft rubber wall (solref 0.05 s). -->
<mujoco model="steel_rough">
  <worldbody>
    <frame name="robot_base" pos="0 0 0"/>
    <geom name="table" type="box" pos="0.45 0 -0.02" size="0.6 0.6 0.02" rgba="0.62 0.5 0.38 1"
          friction="1.0 0.005 0.0001" solref="0.004 1"/>
    <geom name="wall" type="box" pos="0.5 0.27 0.03" size="0.3 0.02 0.03" rgba="0.2 0.2 0.22 1"
          friction="0.9 0.005 0.0001" solref="0.05 1"/>
    <geom name="floor" type="plane" pos="0 0 -0.75" size="3 3 0.1" rgba="0.85 0.85 0.85 1" contype="0" conaffinity="0"/>
  </worldbody>
</mujoco>
