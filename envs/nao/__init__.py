"""The NAO of the RoboCup 3D league of 2011 in MuJoCo: model, kinematics, walk engine, Brax env."""
