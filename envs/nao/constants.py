"""Figures of the NAO model (shared/nao-facts.md) that code needs besides the XML."""

import math
from pathlib import Path

XML_DIR = Path(__file__).parent / "xmls"
SCENE_XML = XML_DIR / "scene.xml"

HEAD = ("HeadYaw", "HeadPitch")
LEFT_ARM = ("LShoulderPitch", "LShoulderRoll", "LElbowYaw", "LElbowRoll")
RIGHT_ARM = ("RShoulderPitch", "RShoulderRoll", "RElbowYaw", "RElbowRoll")
LEFT_LEG = ("LHipYawPitch", "LHipRoll", "LHipPitch", "LKneePitch", "LAnklePitch", "LAnkleRoll")
RIGHT_LEG = ("RHipYawPitch", "RHipRoll", "RHipPitch", "RKneePitch", "RAnklePitch", "RAnkleRoll")
JOINTS = HEAD + LEFT_ARM + RIGHT_ARM + LEFT_LEG + RIGHT_LEG  # the actuator order of nao.xml

# Leg geometry of SimSpark 2011 (m).
HIP_OFFSET = (-0.01, 0.055, -0.115)  # left hip joint from the torso centre; the right one mirrors y
THIGH = 0.12
TIBIA = 0.10
ANKLE_TO_SOLE = 0.05
FOOT_FRONT = 0.11  # m, the foot box's front face ahead of the ankle (nao.xml)

BALL_RADIUS = 0.042  # m

TOTAL_MASS = 4.607  # kg, the sum of nao.xml's link masses (SimSpark: about 4.61 kg)

CONTROL_DT = 0.02  # s, the league's server cycle: one walk-engine tick
# The gyro reading a controller gets at a tick is the mean angular rate over the tick before it, as an
# IMU with an anti-aliasing filter gives it: one sample per tick would alias the torso's wobble, which
# repeats every step (a whole number of ticks), into a steady bias of the integrated heading.
MAX_JOINT_SPEED = 6.14  # rad/s, every joint of the simulated NAO (SimSpark 2011)

# A robot has fallen when its torso centre is this low (m; standing: 0.355) or this tilted (rad).
FALL_HEIGHT = 0.25
FALL_TILT = math.radians(45)
