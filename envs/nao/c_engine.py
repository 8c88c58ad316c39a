"""Running the walk engine in MuJoCo's C engine: one robot, one thread, the 20 ms control tick."""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import mujoco
import numpy as np

from nao_plan.envs.nao import constants, model as nao_model, walk


class Trajectory(NamedTuple):
    time: np.ndarray  # [T] s, after each control tick
    base: np.ndarray  # [T, 3] torso (x, y, yaw); the yaw unwrapped
    height: np.ndarray  # [T] torso centre height (m)
    fell_at: float  # s, the first tick the robot counted as fallen; nan if it stayed up


_control = jax.jit(walk.control)


def torso_pose(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[float, float, float, float, float]:
    """(x, y, yaw, height, tilt) of the torso; tilt is the angle of its z axis from the vertical."""
    mat = data.xmat[model.body("torso").id].reshape(3, 3)
    pos = data.xpos[model.body("torso").id]
    return (float(pos[0]), float(pos[1]), math.atan2(mat[1, 0], mat[0, 0]), float(pos[2]),
            math.acos(min(1.0, float(mat[2, 2]))))


def fallen(model: mujoco.MjModel, data: mujoco.MjData) -> bool:
    """Whether the torso is lower than `constants.FALL_HEIGHT` or tilted more than `constants.FALL_TILT`."""
    _, _, _, height, tilt = torso_pose(model, data)
    return height < constants.FALL_HEIGHT or tilt > constants.FALL_TILT


def mean_twist(base: np.ndarray) -> np.ndarray:
    """The mean (forward m/s, left m/s, turn rad/s) over a stretch of a trajectory's `base` [T, 3], each
    tick's displacement taken in the robot's frame of that tick."""
    delta = np.diff(base, axis=0)
    c, s = np.cos(base[:-1, 2]), np.sin(base[:-1, 2])
    seconds = len(delta) * constants.CONTROL_DT
    return np.array([(c * delta[:, 0] + s * delta[:, 1]).sum(), (-s * delta[:, 0] + c * delta[:, 1]).sum(),
                     delta[:, 2].sum()]) / seconds


def run_walk(commands, params: walk.WalkParams | None = None, model: mujoco.MjModel | None = None,
         push: tuple[float, np.ndarray] | None = None, ball: tuple[float, float] | None = None,
         stop_on_fall: bool = True) -> Trajectory:
    """Walk with `commands` [T, 3] (forward m/s, left m/s, turn rad/s; one row per 20 ms tick) from the
    standing pose. `push` = (time s, impulse [3] N s) adds a torso velocity change at that time; `ball`
    (x, y) moves the ball from where the scene puts it."""
    params = walk.default_params() if params is None else params
    model = nao_model.load_model() if model is None else model
    data = nao_model.standing_data(model)
    if ball is not None:
        adr = model.jnt_qposadr[model.joint("ball").id]
        data.qpos[adr:adr + 2] = ball
        mujoco.mj_forward(model, data)
    legs = nao_model.actuator_index(model, constants.LEFT_LEG + constants.RIGHT_LEG)
    gyro = model.sensor_adr[model.sensor("gyro").id]
    substeps = round(constants.CONTROL_DT / model.opt.timestep)
    state = walk.init(params)
    data.ctrl[legs] = np.asarray(state.targets)
    mass = model.body_subtreemass[model.body("torso").id]
    commands = np.asarray(commands, dtype=np.float32)
    times, bases, heights, fell_at = [], [], [], math.nan
    for tick, command in enumerate(commands):
        t = (tick + 1) * constants.CONTROL_DT
        state, targets = _control(params, state, command, data.sensordata[gyro:gyro + 3])
        data.ctrl[legs] = np.asarray(targets)
        if push is not None and t - constants.CONTROL_DT < push[0] <= t:
            data.qvel[:3] += np.asarray(push[1]) / mass
        for _ in range(substeps):
            mujoco.mj_step(model, data)
        x, y, yaw, height, _ = torso_pose(model, data)
        times.append(t)
        bases.append((x, y, yaw))
        heights.append(height)
        if math.isnan(fell_at) and fallen(model, data):
            fell_at = t
            if stop_on_fall:
                break
    bases = np.array(bases).reshape(-1, 3)
    bases[:, 2] = np.unwrap(bases[:, 2])
    return Trajectory(np.array(times), bases, np.array(heights), fell_at)
