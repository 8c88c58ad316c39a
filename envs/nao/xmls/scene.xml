<!--
  The 2011 RoboCup 3D field (21 m x 14 m, flat) with the NAO and the ball (radius 0.042 m, mass 0.026 kg).
  The ball's rolling friction makes it stop (it decelerates by about 0.32 m/s^2); its free joint has no
  armature or damping (the robot's defaults would give it 0.01 kg m^2 of rotor inertia, 500 times its own).
  No feet-feet pair: the walk and the kick never bring the feet together (no contact in any primitive at
  the engine's limits, C engine), and the box-box pair cost MJX 12-15 % of its speed
  (experiments/benchmark_physics.py, "with_feet_pair").
-->
<mujoco model="nao_soccer">
  <include file="nao.xml"/>
  <asset>
    <texture name="grass" type="2d" builtin="checker" rgb1="0.2 0.5 0.2" rgb2="0.22 0.55 0.22" width="512"
             height="512"/>
    <material name="grass" texture="grass" texrepeat="21 14"/>
  </asset>
  <worldbody>
    <light pos="0 0 5" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="10.5 7 0.1" material="grass"/>
    <body name="ball" pos="0.3 0 0.042">
      <joint name="ball" type="free" damping="0" armature="0"/>
      <geom name="ball" type="sphere" size="0.042" mass="0.026" rgba="1 0.5 0 1"/>
    </body>
  </worldbody>
  <contact>
    <pair geom1="floor" geom2="l_foot" condim="3" friction="1 1 0.005 0.0001 0.0001"/>
    <pair geom1="floor" geom2="r_foot" condim="3" friction="1 1 0.005 0.0001 0.0001"/>
    <pair geom1="floor" geom2="ball" condim="6" friction="0.6 0.6 0.005 0.002 0.002"/>
    <pair geom1="ball" geom2="l_foot" condim="3" friction="0.6 0.6 0.005 0.0001 0.0001"/>
    <pair geom1="ball" geom2="r_foot" condim="3" friction="0.6 0.6 0.005 0.0001 0.0001"/>
    <pair geom1="ball" geom2="l_shank" condim="3" friction="0.6 0.6 0.005 0.0001 0.0001"/>
    <pair geom1="ball" geom2="r_shank" condim="3" friction="0.6 0.6 0.005 0.0001 0.0001"/>
  </contact>
</mujoco>
