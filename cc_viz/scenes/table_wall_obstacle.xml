<!-- Environment for the three_contacts task: the table (contact 1), a wall across +y (contact 2),
     and an obstacle against the wall blocking +x (contact 3). Surfaces differ in friction.
     Both are low (6 and 5 cm): the tip centre touches them 1.5 cm up, and the wrist (link 7,
     ~12 cm above the tip) must pass over them without touching. -->
<mujoco model="table_wall_obstacle">
  <worldbody>
    <frame name="robot_base" pos="0 0 0"/>
    <geom name="table" type="box" pos="0.45 0 -0.02" size="0.6 0.6 0.02" rgba="0.62 0.5 0.38 1"
          friction="0.3 0.005 0.0001"/>
    <geom name="wall" type="box" pos="0.5 0.27 0.03" size="0.3 0.02 0.03" rgba="0.55 0.6 0.7 1"
          friction="0.2 0.005 0.0001"/>
    <geom name="obstacle" type="box" pos="0.72 0.19 0.025" size="0.02 0.06 0.025" rgba="0.75 0.35 0.3 1"
          friction="0.4 0.005 0.0001"/>
    <geom name="floor" type="plane" pos="0 0 -0.75" size="3 3 0.1" rgba="0.85 0.85 0.85 1" contype="0" conaffinity="0"/>
  </worldbody>
</mujoco>
