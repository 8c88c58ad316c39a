"""Running the walk engine in MuJoCo's C engine: one robot, one thread, the 20 ms control tick."""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import mujoco
import numpy as np

from nao_plan.envs.nao import base, constants, kick, model as nao_model, motion, walk


class Trajectory(NamedTuple):
    time: np.ndarray  # [T] s, after each control tick
    base: np.ndarray  # [T, 3] torso (x, y, yaw); the yaw unwrapped
    height: np.ndarray  # [T] torso centre height (m)
    ball: np.ndarray  # [T, 2] the ball's centre (x, y)
    fell_at: float  # s, the first tick the robot counted as fallen; nan if it stayed up


_walk_control = jax.jit(walk.control)
_kick_control = jax.jit(kick.control)
_motion_control = jax.jit(motion.control)


def torso_pose(data: mujoco.MjData) -> tuple[float, float, float, float, float]:
    """(x, y, yaw, height, tilt) of the torso after the last step (`base.torso_pose` of qpos); tilt is the angle
    of its z axis from the vertical."""
    x, y, yaw, height, up = base.torso_pose(data.qpos)
    return float(x), float(y), float(yaw), float(height), math.acos(min(1.0, float(up)))


def fallen(data: mujoco.MjData) -> bool:
    """Whether the torso is lower than `constants.FALL_HEIGHT` or tilted more than `constants.FALL_TILT`."""
    return bool(base.fallen(data.qpos))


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

    def controller(tick, gyro, sim):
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

    def controller(tick, gyro, sim):
        nonlocal state
        state, targets = _kick_control(params, walk_params, state, left, gyro)
        return targets

    ticks = round(seconds / constants.CONTROL_DT)
    return _simulate(controller, state.targets, ticks, model, push, tuple(ball), stop_on_fall)


def run_actions(actions, ball: tuple[float, float], walk_params: walk.WalkParams | None = None,
                kick_params: kick.KickParams | None = None, model: mujoco.MjModel | None = None,
                push: tuple[float, np.ndarray] | None = None, stop_on_fall: bool = True,
                target: tuple[float, float] | None = None):
    """Run `motion.control` with `actions` [T, 4] (forward m/s, left m/s, turn rad/s, kick; one row per
    20 ms tick) from the standing pose, the ball at `ball` (x, y), a kick aimed at `target` (x, y; None: at nothing,
    `motion.NO_AIM`). Returns the trajectory and whether a kick was under way after each tick [T]."""
    walk_params = walk.default_params() if walk_params is None else walk_params
    kick_params = kick.default_params() if kick_params is None else kick_params
    state = motion.init(walk_params)
    actions = np.asarray(actions, dtype=np.float32)
    kicking = []

    def controller(tick, gyro, sim):
        nonlocal state
        aim = motion.NO_AIM if target is None else sim.aim(target)
        state, targets = _motion_control(walk_params, kick_params, state, actions[tick], sim.seen_ball(), aim, gyro)
        kicking.append(bool(state.kicking))
        return targets

    trajectory = _simulate(controller, state.walk.targets, len(actions), model, push, ball, stop_on_fall)
    return trajectory, np.array(kicking[:len(trajectory.time)])


class Simulation:
    """The robot and the ball in the C engine, advanced one 20 ms control tick at a time.

    The robot starts standing (`model.standing_data`), its torso at `pose` (x, y, yaw; default the origin,
    facing +x), the ball at `ball` (x, y; default where the scene puts it), the legs' servos at `targets`.
    """

    def __init__(self, targets, model: mujoco.MjModel | None = None, ball: tuple[float, float] | None = None,
                 pose: tuple[float, float, float] | None = None):
        self.model = nao_model.load_model() if model is None else model
        self.addresses = base.Addresses.of(self.model)
        self.data = nao_model.standing_data(self.model)
        a = self.addresses
        if pose is not None:
            self.data.qpos[:2] = pose[:2]
            self.data.qpos[3:7] = (math.cos(pose[2] / 2), 0.0, 0.0, math.sin(pose[2] / 2))  # about the vertical
        if ball is not None:
            self.data.qpos[a.ball_qpos:a.ball_qpos + 2] = ball
        if pose is not None or ball is not None:
            mujoco.mj_forward(self.model, self.data)
        self.data.ctrl[a.legs] = np.asarray(targets)
        self.gyro = self.data.sensordata[a.gyro].copy()  # the reading a controller gets
        self.ticks = 0

    @property
    def time(self) -> float:
        return self.ticks * constants.CONTROL_DT

    @property
    def ball(self) -> np.ndarray:
        """The ball's centre (x, y) on the field."""
        a = self.addresses
        return self.data.qpos[a.ball_qpos:a.ball_qpos + 2].copy()

    def place_ball(self, ball: tuple[float, float]) -> None:
        """Put the ball at rest at (x, y)."""
        a = self.addresses
        self.data.qpos[a.ball_qpos:a.ball_qpos + 2] = ball
        self.data.qvel[a.ball_qvel:a.ball_qvel + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def torso(self) -> tuple[float, float, float]:
        """The torso's (x, y, yaw)."""
        return torso_pose(self.data)[:3]

    def seen_ball(self) -> np.ndarray:
        """The ball in the torso's yaw frame, as the motion controller takes it."""
        return np.asarray(motion.ball_in_robot_frame(self.torso(), self.ball))

    def aim(self, target) -> float:
        """The motion controller's aim at `target` (x, y): `motion.aim` of the robot and the ball as they are."""
        return float(motion.aim(np.asarray(self.torso()), self.ball, np.asarray(target, float)))

    def fallen(self) -> bool:
        return fallen(self.data)

    def tick(self, targets, push=None) -> None:
        """Hold the leg `targets` [12] for one control tick; `push` [3] N s: an impulse on the torso first."""
        a = self.addresses
        self.data.ctrl[a.legs] = np.asarray(targets)
        if push is not None:
            self.data.qvel[:3] += np.asarray(push) / a.torso_mass
        reading = np.zeros(3)
        self.data.qacc_warmstart[:] = 0.0  # a cold start, as every runner's tick (`base`)
        for _ in range(a.substeps):
            mujoco.mj_step(self.model, self.data)
            reading += self.data.sensordata[a.gyro]
        self.gyro = reading / a.substeps  # the IMU's reading: the mean rate over the tick (constants.CONTROL_DT)
        self.ticks += 1


def _simulate(controller, targets, ticks: int, model, push, ball, stop_on_fall: bool) -> Trajectory:
    """Run `controller(tick, gyro, sim) -> leg targets [12]` for `ticks` control ticks from the standing pose
    (legs at `targets`), the ball at `ball` (x, y) if given; `sim`: the `Simulation`, to be looked at."""
    sim = Simulation(targets, model, ball)
    times, bases, heights, balls, fell_at = [], [], [], [], math.nan
    for tick in range(ticks):
        t = (tick + 1) * constants.CONTROL_DT
        targets = controller(tick, sim.gyro, sim)
        sim.tick(targets, push[1] if push is not None and t - constants.CONTROL_DT < push[0] <= t else None)
        x, y, yaw, height, _ = torso_pose(sim.data)
        times.append(t)
        bases.append((x, y, yaw))
        heights.append(height)
        balls.append(sim.ball)
        if math.isnan(fell_at) and sim.fallen():
            fell_at = t
            if stop_on_fall:
                break
    bases = np.array(bases).reshape(-1, 3)
    bases[:, 2] = np.unwrap(bases[:, 2])
    return Trajectory(np.array(times), bases, np.array(heights), np.array(balls).reshape(-1, 2), fell_at)
