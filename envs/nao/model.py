"""Loading the soccer scene in MuJoCo's C engine and in MJX (the same XML)."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from nao_plan.envs.nao import constants, kinematics

STAND_DEPTH = 0.19  # m, ankle joint below the hip joint when standing (knees bent)


def load_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(constants.SCENE_XML))


def load_mjx_model(model: mujoco.MjModel | None = None):
    from mujoco import mjx

    return mjx.put_model(model if model is not None else load_model())


def joint_qpos_index(model: mujoco.MjModel, names=constants.JOINTS) -> list[int]:
    """qpos addresses of the named hinge joints."""
    return [int(model.jnt_qposadr[model.joint(n).id]) for n in names]


def actuator_index(model: mujoco.MjModel, names=constants.JOINTS) -> list[int]:
    """ctrl addresses of the actuators of the named joints."""
    return [int(model.actuator(n).id) for n in names]


def standing_data(model: mujoco.MjModel, depth: float = STAND_DEPTH) -> mujoco.MjData:
    """A crouched standing state: feet flat under the hips, soles on the floor, arms down, servos holding it."""
    data = mujoco.MjData(model)
    for side, names in (("l", constants.LEFT_LEG), ("r", constants.RIGHT_LEG)):
        leg = np.asarray(kinematics.leg_ik(np.array([0.0, 0.0, -depth]), 0.0, side))
        for name, value in zip(names, leg):
            data.qpos[model.jnt_qposadr[model.joint(name).id]] = value
    for name in ("LShoulderPitch", "RShoulderPitch"):
        data.qpos[model.jnt_qposadr[model.joint(name).id]] = math.radians(90)
    data.qpos[2] = -constants.HIP_OFFSET[2] + depth + constants.ANKLE_TO_SOLE + 1e-3
    data.ctrl[:] = data.qpos[joint_qpos_index(model)]
    mujoco.mj_forward(model, data)
    return data
