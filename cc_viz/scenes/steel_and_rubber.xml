<!-- Environment for the steel_and_rubber task: a steel plate (contact stiffness solref 0.004 s,
     stiffer than the tool tip's 0.03 s; friction 0.2) and a rubber mat (solref 0.05 s, softer;
     friction 0.9) side by side on the table, 2 cm high. A geom's own solref replaces the tip's in
     its contact pair (scene._add_tip_pairs); without one the tip's softness applies. -->
<mujoco model="steel_and_rubber">
  <worldbody>
    <frame name="robot_base" pos="0 0 0"/>
    <geom name="table" type="box" pos="0.45 0 -0.02" size="0.6 0.6 0.02" rgba="0.62 0.5 0.38 1"
          friction="0.3 0.005 0.0001"/>
    <geom name="steel" type="box" pos="0.45 -0.1 0.01" size="0.08 0.08 0.01" rgba="0.7 0.72 0.75 1"
          friction="0.2 0.005 0.0001" solref="0.004 1"/>
    <geom name="rubber" type="box" pos="0.45 0.1 0.01" size="0.08 0.08 0.01" rgba="0.2 0.2 0.22 1"
          friction="0.9 0.005 0.0001" solref="0.05 1"/>
    <geom name="floor" type="plane" pos="0 0 -0.75" size="3 3 0.1" rgba="0.85 0.85 0.85 1" contype="0" conaffinity="0"/>
  </worldbody>
</mujoco>
