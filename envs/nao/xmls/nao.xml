<!--
  NAO of the RoboCup 3D simulation league of 2011 (rcssserver3d 0.6.5, robot type 0), written from the
  published figures in shared/nao-facts.md. Frame: x forward, y left, z up (the real NAO's; SimSpark's is
  x right, y forward). Joint ranges keep SimSpark's meaning: positive hip, knee and ankle pitch swing the
  limb forward / toes up, positive roll is to the robot's left, negative hip yaw-pitch turns the toes in.
  Collision geometry is primitive: box feet, capsule legs, a sphere head; only the contact pairs listed in
  scene.xml exist (feet-floor, ball-floor, ball-feet, ball-shanks), so that MJX runs it fast.
  Total mass 4.607 kg (SimSpark: about 4.61 kg).
-->
<mujoco model="nao">
  <compiler angle="degree" inertiafromgeom="true" autolimits="true"/>
  <!-- Few solver iterations, as MuJoCo Playground's locomotion scenes use: MJX runs a fixed number of them for
       the whole batch. The tests check that the robot still stands and that MJX and the C engine agree.
       Elliptic friction cones: the default pyramidal ones approximate friction along the world's x and y axes, and
       a rolling ball's path bent towards or away from them (a ball rolling off at 0.3 rad from x came to rest at
       0.5 rad from its start, 15 % farther than one along x). -->
  <option timestep="0.002" integrator="implicitfast" iterations="4" ls_iterations="8" cone="elliptic"/>

  <default>
    <joint damping="0.1" armature="0.01"/>
    <geom contype="0" conaffinity="0" rgba="0.85 0.85 0.9 1"/>
    <position kp="20" kv="0.5" forcerange="-5 5"/>
    <default class="leg">
      <!-- Leg servos: kp 100 N m/rad, kv 2, +-20 N m walked on such a model (nao-facts.md). -->
      <position kp="100" kv="2" forcerange="-20 20"/>
    </default>
    <default class="foot">
      <geom type="box" size="0.08 0.04 0.015" pos="0.03 0 -0.035" mass="0.2" friction="1 0.005 0.0001"
            rgba="0.3 0.3 0.35 1"/>
    </default>
  </default>

  <worldbody>
    <body name="torso" pos="0 0 0.385">
      <freejoint name="root"/>
      <geom name="torso" type="box" size="0.05 0.05 0.09" mass="1.2171"/>
      <site name="imu" pos="0 0 0"/>

      <body name="neck" pos="0 0 0.09">
        <joint name="HeadYaw" axis="0 0 1" range="-120 120"/>
        <inertial pos="0 0 0" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>
        <body name="head">
          <joint name="HeadPitch" axis="0 1 0" range="-45 45"/>
          <geom name="head" type="sphere" size="0.065" pos="0 0 0.065" mass="0.35"/>
        </body>
      </body>

      <body name="l_shoulder" pos="0 0.098 0.075">
        <joint name="LShoulderPitch" axis="0 1 0" range="-120 120"/>
        <inertial pos="0 0 0" mass="0.07" diaginertia="1e-5 1e-5 1e-5"/>
        <body name="l_upper_arm">
          <joint name="LShoulderRoll" axis="0 0 1" range="-1 95"/>
          <geom type="capsule" fromto="0 0 0 0.09 0 0" size="0.02" mass="0.15"/>
          <body name="l_elbow" pos="0.09 0 0">
            <joint name="LElbowYaw" axis="1 0 0" range="-120 120"/>
            <inertial pos="0 0 0" mass="0.035" diaginertia="1e-6 1e-6 1e-6"/>
            <body name="l_lower_arm">
              <joint name="LElbowRoll" axis="0 0 1" range="-90 1"/>
              <geom type="capsule" fromto="0 0 0 0.11 0 0" size="0.02" mass="0.2"/>
            </body>
          </body>
        </body>
      </body>
      <body name="r_shoulder" pos="0 -0.098 0.075">
        <joint name="RShoulderPitch" axis="0 1 0" range="-120 120"/>
        <inertial pos="0 0 0" mass="0.07" diaginertia="1e-5 1e-5 1e-5"/>
        <body name="r_upper_arm">
          <joint name="RShoulderRoll" axis="0 0 1" range="-95 1"/>
          <geom type="capsule" fromto="0 0 0 0.09 0 0" size="0.02" mass="0.15"/>
          <body name="r_elbow" pos="0.09 0 0">
            <joint name="RElbowYaw" axis="1 0 0" range="-120 120"/>
            <inertial pos="0 0 0" mass="0.035" diaginertia="1e-6 1e-6 1e-6"/>
            <body name="r_lower_arm">
              <joint name="RElbowRoll" axis="0 0 1" range="-1 90"/>
              <geom type="capsule" fromto="0 0 0 0.11 0 0" size="0.02" mass="0.2"/>
            </body>
          </body>
        </body>
      </body>

      <body name="l_hip1" pos="-0.01 0.055 -0.115">
        <!-- SimSpark's axis (-0.7071, 0, 0.7071) in its frame (x right, y forward) is (0, 0.7071, 0.7071) here. -->
        <joint name="LHipYawPitch" axis="0 0.7071 0.7071" range="-90 1"/>
        <inertial pos="0 0 0" mass="0.09" diaginertia="1e-5 1e-5 1e-5"/>
        <body name="l_hip2">
          <joint name="LHipRoll" axis="1 0 0" range="-25 45"/>
          <inertial pos="0 0 0" mass="0.125" diaginertia="1e-5 1e-5 1e-5"/>
          <body name="l_thigh">
            <joint name="LHipPitch" axis="0 -1 0" range="-25 100"/>
            <geom type="capsule" fromto="0 0 -0.01 0 0 -0.11" size="0.03" mass="0.275"/>
            <body name="l_shank" pos="0 0 -0.12">
              <joint name="LKneePitch" axis="0 -1 0" range="-130 1"/>
              <geom name="l_shank" type="capsule" fromto="0 0 -0.01 0 0 -0.09" size="0.025" mass="0.225"/>
              <body name="l_ankle" pos="0 0 -0.1">
                <joint name="LAnklePitch" axis="0 -1 0" range="-45 75"/>
                <inertial pos="0 0 0" mass="0.125" diaginertia="1e-5 1e-5 1e-5"/>
                <body name="l_foot">
                  <joint name="LAnkleRoll" axis="1 0 0" range="-45 25"/>
                  <geom name="l_foot" class="foot"/>
                  <site name="l_sole" pos="0 0 -0.05"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="r_hip1" pos="-0.01 -0.055 -0.115">
        <joint name="RHipYawPitch" axis="0 0.7071 -0.7071" range="-90 1"/>
        <inertial pos="0 0 0" mass="0.09" diaginertia="1e-5 1e-5 1e-5"/>
        <body name="r_hip2">
          <joint name="RHipRoll" axis="1 0 0" range="-45 25"/>
          <inertial pos="0 0 0" mass="0.125" diaginertia="1e-5 1e-5 1e-5"/>
          <body name="r_thigh">
            <joint name="RHipPitch" axis="0 -1 0" range="-25 100"/>
            <geom type="capsule" fromto="0 0 -0.01 0 0 -0.11" size="0.03" mass="0.275"/>
            <body name="r_shank" pos="0 0 -0.12">
              <joint name="RKneePitch" axis="0 -1 0" range="-130 1"/>
              <geom name="r_shank" type="capsule" fromto="0 0 -0.01 0 0 -0.09" size="0.025" mass="0.225"/>
              <body name="r_ankle" pos="0 0 -0.1">
                <joint name="RAnklePitch" axis="0 -1 0" range="-45 75"/>
                <inertial pos="0 0 0" mass="0.125" diaginertia="1e-5 1e-5 1e-5"/>
                <body name="r_foot">
                  <joint name="RAnkleRoll" axis="1 0 0" range="-25 45"/>
                  <geom name="r_foot" class="foot"/>
                  <site name="r_sole" pos="0 0 -0.05"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="HeadYaw" joint="HeadYaw"/>
    <position name="HeadPitch" joint="HeadPitch"/>
    <position name="LShoulderPitch" joint="LShoulderPitch"/>
    <position name="LShoulderRoll" joint="LShoulderRoll"/>
    <position name="LElbowYaw" joint="LElbowYaw"/>
    <position name="LElbowRoll" joint="LElbowRoll"/>
    <position name="RShoulderPitch" joint="RShoulderPitch"/>
    <position name="RShoulderRoll" joint="RShoulderRoll"/>
    <position name="RElbowYaw" joint="RElbowYaw"/>
    <position name="RElbowRoll" joint="RElbowRoll"/>
    <position name="LHipYawPitch" joint="LHipYawPitch" class="leg"/>
    <position name="LHipRoll" joint="LHipRoll" class="leg"/>
    <position name="LHipPitch" joint="LHipPitch" class="leg"/>
    <position name="LKneePitch" joint="LKneePitch" class="leg"/>
    <position name="LAnklePitch" joint="LAnklePitch" class="leg"/>
    <position name="LAnkleRoll" joint="LAnkleRoll" class="leg"/>
    <position name="RHipYawPitch" joint="RHipYawPitch" class="leg"/>
    <position name="RHipRoll" joint="RHipRoll" class="leg"/>
    <position name="RHipPitch" joint="RHipPitch" class="leg"/>
    <position name="RKneePitch" joint="RKneePitch" class="leg"/>
    <position name="RAnklePitch" joint="RAnklePitch" class="leg"/>
    <position name="RAnkleRoll" joint="RAnkleRoll" class="leg"/>
  </actuator>

  <sensor>
    <gyro name="gyro" site="imu"/>
    <accelerometer name="accelerometer" site="imu"/>
  </sensor>
</mujoco>
