"""The NAO scene's addresses and readings, written once for every runner (the C engine's, MJX's, the batch
rollouts of the physics-built search, the Brax environment).

`Addresses.of(model)` holds where the legs' actuators, the gyro, the ball and the torso live in the scene's
arrays; `torso_pose` and `fallen` read a state's `qpos` with numpy or jax.numpy alike (`xp`).

A control tick's physics starts its constraint solver cold (`qacc_warmstart` zero) in every runner: the batch
rollouts keep only the physical state (`mjSTATE_FULLPHYSICS`) between ticks, and with the scene's 4 solver
iterations a warm start moves a 2 s walk's end by 1.6 cm and 9 mrad, so that a plan rolled out in a batch would not
replay as it ran.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from nao_plan.envs.nao import constants, model as nao_model


class Addresses(NamedTuple):
    legs: np.ndarray  # [12] ctrl indices of LEFT_LEG then RIGHT_LEG
    gyro: slice  # the gyro's [3] in sensordata
    ball_qpos: int  # the ball's free joint in qpos (x, y, z, quaternion)
    ball_qvel: int  # ... and in qvel (linear, angular)
    substeps: int  # physics steps per control tick
    torso_mass: float  # kg, the whole robot (the torso's subtree): an impulse on the torso moves this much

    @classmethod
    def of(cls, model: mujoco.MjModel) -> "Addresses":
        gyro = int(model.sensor_adr[model.sensor("gyro").id])
        ball = model.joint("ball").id
        return cls(legs=np.asarray(nao_model.actuator_index(model, constants.LEFT_LEG + constants.RIGHT_LEG)),
                   gyro=slice(gyro, gyro + 3), ball_qpos=int(model.jnt_qposadr[ball]),
                   ball_qvel=int(model.jnt_dofadr[ball]), substeps=round(constants.CONTROL_DT / model.opt.timestep),
                   torso_mass=float(model.body_subtreemass[model.body("torso").id]))


def torso_pose(qpos, xp=np):
    """(x, y, yaw, height, cos tilt) of the free-joint torso from qpos (its first 7 entries)."""
    w, x, y, z = qpos[..., 3], qpos[..., 4], qpos[..., 5], qpos[..., 6]
    yaw = xp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    up = 1 - 2 * (x * x + y * y)  # the z component of the torso's z axis
    return qpos[..., 0], qpos[..., 1], yaw, qpos[..., 2], up


def fallen(qpos, xp=np):
    """Whether the torso is lower than `constants.FALL_HEIGHT` or tilted more than `constants.FALL_TILT`."""
    _, _, _, height, up = torso_pose(qpos, xp)
    return (height < constants.FALL_HEIGHT) | (up < np.cos(constants.FALL_TILT))
