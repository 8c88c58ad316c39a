"""Running the walk engine in MuJoCo's C engine: one robot, one thread, the 20 ms control tick."""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import mujoco
import numpy as np

from nao_plan.envs.nao import constants, kick, model as nao_model, motion, walk


class Trajectory(NamedTuple):
    time: np.ndarray  # [T] s, after each control tick
    base: np.ndarray  # [T, 3] torso (x, y, yaw); the yaw unwrapped
    height: np.ndarray  # [T] torso centre height (m)
    ball: np.ndarray  # [T, 2] the ball's centre (x, y)
    fell_at: float  # s, the first tick the robot counted as fallen; nan if it stayed up


_walk_control = jax.jit(walk.control)
_kick_control = jax.jit(kick.control)
_motion_control = jax.jit(motion.control)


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
    state = walk.init(params)
    commands = np.asarray(commands, dtype=np.float32)

    def controller(tick, gyro, seen_ball):
        nonlocal state
        state, targets = _walk_control(params, state, commands[tick], gyro)
        return targets

    return _simulate(controller, state.targets, len(commands), model, push, ball, stop_on_fall)


def run_kick(left: bool = True, ball_offset=(0.0, 0.0), seconds: float = 4.0, params: kick.KickParams | None = None,
             walk_params: walk.WalkParams | None = None, model: mujoco.MjModel | None = None,
             push: tuple[float, np.ndarray] | None = None, stop_on_fall: bool = True) -> Trajectory:
    """Kick with the left foot (or the right) from the standing pose, the ball at `kick.ball_spot` moved by
    `ball_offset` (x, y) m; simulate `seconds` (the robot stands still after the kick)."""
    params = kick.default_params() if params is None else params
    walk_params = walk.default_params() if walk_params is None else walk_params
    state = kick.init(walk_params)
    ball = np.asarray(kick.ball_spot(walk_params, params, left)) + np.asarray(ball_offset)
    left = np.array(left)

    def controller(tick, gyro, seen_ball):
        nonlocal state
        state, targets = _kick_control(params, walk_params, state, left, gyro)
        return targets

    ticks = round(seconds / constants.CONTROL_DT)
    return _simulate(controller, state.targets, ticks, model, push, tuple(ball), stop_on_fall)


def run_actions(actions, ball: tuple[float, float], walk_params: walk.WalkParams | None = None,
                kick_params: kick.KickParams | None = None, model: mujoco.MjModel | None = None,
                push: tuple[float, np.ndarray] | None = None, stop_on_fall: bool = True):
    """Run `motion.control` with `actions` [T, 4] (forward m/s, left m/s, turn rad/s, kick; one row per
    20 ms tick) from the standing pose, the ball at `ball` (x, y). Returns the trajectory and whether a
    kick was under way after each tick [T]."""
    walk_params = walk.default_params() if walk_params is None else walk_params
    kick_params = kick.default_params() if kick_params is None else kick_params
    state = motion.init(walk_params)
    actions = np.asarray(actions, dtype=np.float32)
    kicking = []

    def controller(tick, gyro, seen_ball):
        nonlocal state
        state, targets = _motion_control(walk_params, kick_params, state, actions[tick], seen_ball, gyro)
        kicking.append(bool(state.kicking))
        return targets

    trajectory = _simulate(controller, state.walk.targets, len(actions), model, push, ball, stop_on_fall)
    return trajectory, np.array(kicking[:len(trajectory.time)])


def _simulate(controller, targets, ticks: int, model, push, ball, stop_on_fall: bool) -> Trajectory:
    """Run `controller(tick, gyro, seen_ball) -> leg targets [12]` for `ticks` control ticks from the
    standing pose (legs at `targets`), the ball at `ball` (x, y) if given; `seen_ball` is the ball in the
    torso's yaw frame."""
    model = nao_model.load_model() if model is None else model
    data = nao_model.standing_data(model)
    ball_adr = model.jnt_qposadr[model.joint("ball").id]
    if ball is not None:
        data.qpos[ball_adr:ball_adr + 2] = ball
        mujoco.mj_forward(model, data)
    legs = nao_model.actuator_index(model, constants.LEFT_LEG + constants.RIGHT_LEG)
    gyro = model.sensor_adr[model.sensor("gyro").id]
    substeps = round(constants.CONTROL_DT / model.opt.timestep)
    data.ctrl[legs] = np.asarray(targets)
    mass = model.body_subtreemass[model.body("torso").id]
    times, bases, heights, balls, fell_at = [], [], [], [], math.nan
    reading = data.sensordata[gyro:gyro + 3].copy()
    for tick in range(ticks):
        t = (tick + 1) * constants.CONTROL_DT
        x, y, yaw, _, _ = torso_pose(model, data)
        seen = np.asarray(motion.ball_in_robot_frame((x, y, yaw), data.qpos[ball_adr:ball_adr + 2]))
        data.ctrl[legs] = np.asarray(controller(tick, reading, seen))
        if push is not None and t - constants.CONTROL_DT < push[0] <= t:
            data.qvel[:3] += np.asarray(push[1]) / mass
        reading = np.zeros(3)
        for _ in range(substeps):
            mujoco.mj_step(model, data)
            reading += data.sensordata[gyro:gyro + 3]
        reading /= substeps  # the IMU's reading: the mean rate over the tick (see constants.CONTROL_DT)
        x, y, yaw, height, _ = torso_pose(model, data)
        times.append(t)
        bases.append((x, y, yaw))
        heights.append(height)
        balls.append(data.qpos[ball_adr:ball_adr + 2].copy())
        if math.isnan(fell_at) and fallen(model, data):
            fell_at = t
            if stop_on_fall:
                break
    bases = np.array(bases).reshape(-1, 3)
    bases[:, 2] = np.unwrap(bases[:, 2])
    return Trajectory(np.array(times), bases, np.array(heights), np.array(balls).reshape(-1, 2), fell_at)
