"""The Panda (one URDF -> Pinocchio model + MuJoCo spec), scenes, the simulator, inverse kinematics and reach."""
