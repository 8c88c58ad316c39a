"""Batches of NAOs in physics, advanced control tick by control tick: MuJoCo's C engine across the cores
(`CEngine`) or MJX (`MjxEngine`), behind one interface.

A tick is what `c_engine.Simulation.tick` does for one robot: the motion controller (`motion.control`,
jitted and vmapped over the batch) turns each robot's action, its view of the ball, its aim at its target (a field
point its kicks are for, `motion.aim`) and its gyro reading into leg targets; the physics runs the tick's
substeps; the gyro reading for the next tick is the mean rate over them.  Between calls a robot is a row of host
arrays (`Robots`): MuJoCo's `mjSTATE_FULLPHYSICS` vector (time, qpos, qvel), the motion controller's state and
the gyro reading, whichever engine rolls it out.  The compiled parts see few shapes, so that a planner compiles
them once: the C engine's motion controller runs in blocks of `CONTROL_BLOCK` robots, MJX's batches are padded to
powers of two (or to a fixed batch).
"""

from __future__ import annotations

import math
import os
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from nao_plan.envs.nao import base, kick, model as nao_model, motion, walk

FULLPHYSICS = mujoco.mjtState.mjSTATE_FULLPHYSICS
# The smallest padded batch of MJX: on a CPU a call costs its width; on an accelerator a tick of 1 024 walking robots
# took 28 ms and one of 4 096 52 ms (H100, 2026-12-15, experiments/results/benchmark_physics_search/) while each
# new shape compiles in 10-30 s, so there the shapes that a search's or a replay's shrinking batches meet are few.
_MIN_PAD_CPU, _MIN_PAD_ACCELERATOR = 16, 1024
# Robots per call of the C engine's compiled motion controller: one shape, one compile (about 5 s on a 2-core CPU),
# and a layer of the physics search is a few calls a tick.
CONTROL_BLOCK = 64
# The motion controller of a block of robots, one tick: with one kick for all, or a kick each (a tuner's candidates).
_control = jax.jit(jax.vmap(motion.control, in_axes=(None, None, 0, 0, 0, 0, 0)))
_control_each_kick = jax.jit(jax.vmap(motion.control, in_axes=(None, 0, 0, 0, 0, 0, 0)))
_init = jax.jit(motion.init)  # one compile, where its operations one by one compile dozens


class Robots(NamedTuple):
    """R robots (and their balls) in physics, with their controllers' state; numpy arrays."""

    physics: np.ndarray  # [R, 1 + nq + nv] float64: mjSTATE_FULLPHYSICS (time, qpos, qvel)
    motion: motion.MotionState  # [R]
    gyro: np.ndarray  # [R, 3] the gyro reading the next tick's control gets

    def __len__(self) -> int:
        return self.gyro.shape[0]


class Tick(NamedTuple):
    """What R robots are like after a tick ([R, ...]), or after each of T ticks ([T, R, ...]); numpy."""

    torso: np.ndarray  # [..., R, 3] x, y, yaw
    ball: np.ndarray  # [..., R, 2]
    fallen: np.ndarray  # [..., R] bool
    kicking: np.ndarray  # [..., R] bool: a kick is under way


def take(tree, rows):
    """The rows `rows` of every leaf of a batch."""
    return jax.tree.map(lambda v: v[rows], tree)


def put(tree, rows, values):
    """A copy of the batch `tree` with its rows `rows` replaced by `values`."""

    def one(whole, part):
        whole = np.array(whole, copy=True)
        whole[rows] = part
        return whole

    return jax.tree.map(one, tree, values)


def concatenate(trees):
    """Batches joined along their leading axis."""
    return jax.tree.map(lambda *v: np.concatenate(v), *trees)


def _padded(n: int, smallest: int) -> int:
    return max(smallest, 1 << (n - 1).bit_length())


def _pad(tree, size: int):
    """Each leaf's leading axis padded to `size` with copies of its first row."""
    return jax.tree.map(lambda v: np.concatenate([v, np.repeat(v[:1], size - len(v), 0)]) if size > len(v) else v,
                        tree)


class _Engine:
    """What the two engines share: the model, its addresses, the motions' parameters, the robots' start."""

    def __init__(self, model: mujoco.MjModel | None, walk_params: walk.WalkParams | None,
                 kick_params: kick.KickParams | None):
        self.model = nao_model.load_model() if model is None else model
        self.addresses = base.Addresses.of(self.model)
        self.walk_params = walk.default_params() if walk_params is None else walk_params
        self.kick_params = kick.default_params() if kick_params is None else kick_params
        self._qpos = slice(1, 1 + self.model.nq)  # in mjSTATE_FULLPHYSICS
        self._qvel = slice(1 + self.model.nq, 1 + self.model.nq + self.model.nv)
        self._ctrl = nao_model.standing_data(self.model).ctrl.copy()  # the arms' and the head's targets
        self._start = jax.device_get(_init(self.walk_params))  # the motion controller of a standing robot

    def standing_data(self, pose, ball) -> mujoco.MjData:
        """The C engine's data of a robot standing with its torso at `pose` (x, y, yaw), the ball at `ball` (x, y),
        the legs' servos at the walk's first targets: where `c_engine.Simulation` starts."""
        data = nao_model.standing_data(self.model)
        data.qpos[:2] = pose[:2]
        data.qpos[3:7] = (math.cos(pose[2] / 2), 0.0, 0.0, math.sin(pose[2] / 2))  # about the vertical
        a = self.addresses
        data.qpos[a.ball_qpos:a.ball_qpos + 2] = ball
        data.ctrl[a.legs] = self._start.walk.targets
        mujoco.mj_forward(self.model, data)
        return data

    def of_data(self, datas, states: motion.MotionState, gyros) -> Robots:
        """Robots from C-engine data (one each), their motion controllers' states ([R]) and gyro readings."""
        size = mujoco.mj_stateSize(self.model, FULLPHYSICS)
        physics = np.empty((len(datas), size))
        for row, data in zip(physics, datas):
            mujoco.mj_getState(self.model, data, row, FULLPHYSICS)
        return Robots(physics=physics, motion=jax.device_get(states), gyro=np.asarray(gyros, np.float64))

    def standing(self, poses, balls) -> Robots:
        """Robots standing at `poses` [R, 3], their balls at `balls` [R, 2], about to walk."""
        datas = [self.standing_data(p, b) for p, b in zip(np.asarray(poses, float), np.asarray(balls, float))]
        states = jax.tree.map(lambda v: np.repeat(np.asarray(v)[None], len(datas), 0), self._start)
        return self.of_data(datas, states, [d.sensordata[self.addresses.gyro] for d in datas])

    def read(self, robots: Robots) -> Tick:
        """Where the robots and their balls are, whether they fell, whether they kick."""
        qpos = robots.physics[:, self._qpos]
        x, y, yaw, _, _ = base.torso_pose(qpos)
        a = self.addresses
        return Tick(torso=np.stack([x, y, yaw], -1), ball=qpos[:, a.ball_qpos:a.ball_qpos + 2].copy(),
                    fallen=base.fallen(qpos), kicking=np.asarray(robots.motion.kicking))

    def ball_velocity(self, robots: Robots) -> np.ndarray:
        """[R, 2] each ball's velocity (x, y), m/s."""
        a = self.addresses
        return robots.physics[:, self._qvel][:, a.ball_qvel:a.ball_qvel + 2]

    def tick(self, robots: Robots, actions, targets=None) -> tuple[Robots, Tick]:
        """One control tick of every robot with its action [R, 4] (and `targets`, as `run` takes them)."""
        robots, trace = self.run(robots, actions, 1, targets)
        return robots, jax.tree.map(lambda v: v[0], trace)

    def run(self, robots: Robots, actions, ticks: int, targets=None) -> tuple[Robots, Tick]:
        """`ticks` control ticks of every robot, each holding its action [R, 4]; the robots after each tick.
        `targets` [R, 2]: the field point each robot's kick is aimed at (None: none, `motion.NO_AIM`)."""
        raise NotImplementedError


class CEngine(_Engine):
    """MuJoCo's C engine, the batch's substeps spread over `threads` cores by `mujoco.rollout`.

    `kick_params`: one kick for every robot, or one per robot of every call (`KickParams` of [R] leaves, in the
    call's robot order: `experiments/tune_kick.py` scores a population of kicks in one batch)."""

    def __init__(self, model: mujoco.MjModel | None = None, threads: int | None = None,
                 walk_params: walk.WalkParams | None = None, kick_params: kick.KickParams | None = None):
        super().__init__(model, walk_params, kick_params)
        from mujoco import rollout

        self.threads = threads or os.cpu_count() or 1
        self._datas = [mujoco.MjData(self.model) for _ in range(self.threads)]
        self._rollout = rollout.Rollout(nthread=self.threads)

    def close(self) -> None:
        self._rollout.close()

    def run(self, robots: Robots, actions, ticks: int, targets=None) -> tuple[Robots, Tick]:
        count = len(robots)
        actions = np.asarray(actions, np.float32)
        a, steps = self.addresses, self.addresses.substeps
        ctrl = np.repeat(self._ctrl[None], count, 0)
        trace = []
        for _ in range(ticks):
            now = self.read(robots)
            aims = (np.full(count, motion.NO_AIM) if targets is None
                    else np.asarray(motion.aim(now.torso, now.ball, targets)))
            state, legs = _controlled(self.walk_params, self.kick_params, robots.motion, actions,
                                      _seen(now).astype(np.float32), aims.astype(np.float32),
                                      robots.gyro.astype(np.float32))
            ctrl[:, a.legs] = legs
            states, sensors = self._rollout.rollout(self.model, self._datas, robots.physics,
                                                    np.repeat(ctrl[:, None], steps, 1), nstep=steps)
            robots = Robots(physics=states[:, -1], motion=state,
                            gyro=sensors[:, :, a.gyro].mean(1))
            trace.append(self.read(robots))
        return robots, jax.tree.map(lambda *v: np.stack(v), *trace)


def _controlled(walk_params, kick_params, states: motion.MotionState, actions, seen, aims, gyros):
    """One tick of R robots' motion controllers, `CONTROL_BLOCK` robots a call (the last block padded): their new
    states [R] and leg targets [R, 12] (numpy).  `kick_params`: one kick, or [R] leaves (one each)."""
    count, parts = len(actions), []
    each = np.ndim(kick_params.shift) == 1
    if each and len(kick_params.shift) != count:
        raise ValueError(f"kick_params: one per robot needs {count} (got {len(kick_params.shift)})")
    for start in range(0, count, CONTROL_BLOCK):
        rows = slice(start, min(start + CONTROL_BLOCK, count))
        block = _pad(take((states, actions, seen, aims, gyros), rows), CONTROL_BLOCK)
        kicks = _pad(take(kick_params, rows), CONTROL_BLOCK) if each else kick_params
        state, targets = jax.device_get((_control_each_kick if each else _control)(walk_params, kicks, *block))
        parts.append(take((state, targets), slice(0, rows.stop - rows.start)))
    return concatenate(parts)


def _seen(now: Tick) -> np.ndarray:
    """[R, 2] each robot's ball in its torso's yaw frame (`motion.ball_in_robot_frame`, in numpy)."""
    c, s = np.cos(now.torso[:, 2]), np.sin(now.torso[:, 2])
    d = now.ball - now.torso[:, :2]
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], -1)


class MjxEngine(_Engine):
    """MJX: a run of ticks of the whole (padded) batch is one jitted call, the controller and the substeps
    together, the robots spread over the devices."""

    def __init__(self, model: mujoco.MjModel | None = None, walk_params: walk.WalkParams | None = None,
                 kick_params: kick.KickParams | None = None, batch: int | None = None, devices=None):
        """`batch`: run every call in chunks of exactly this many robots (padded), so that one shape compiles per
        run length; default: each call padded to a power of two, at least 16 robots on a CPU and 1 024 on an
        accelerator.  `devices`: the robots of a call are spread over these (default JAX's local devices), each
        device rolling out its share."""
        super().__init__(model, walk_params, kick_params)
        from jax.sharding import Mesh, NamedSharding, PartitionSpec
        from mujoco import mjx

        if batch is not None and not (isinstance(batch, int) and batch >= 1):
            raise ValueError(f"batch: must be None or an integer >= 1 (got {batch!r})")
        self.devices = tuple(jax.local_devices() if devices is None else devices)
        if not self.devices:
            raise ValueError("devices: must hold at least one device (got none)")
        if batch is not None and batch % len(self.devices):
            raise ValueError(f"batch: must be a multiple of the {len(self.devices)} devices (got {batch})")
        self.batch = batch
        self._smallest = _MIN_PAD_CPU if self.devices[0].platform == "cpu" else _MIN_PAD_ACCELERATOR
        self._spread = NamedSharding(Mesh(np.array(self.devices), ("robots",)), PartitionSpec("robots"))
        self._mjx = mjx
        self.mx = mjx.put_model(self.model)
        self._template = mjx.put_data(self.model, nao_model.standing_data(self.model))
        self._runs = {}  # ticks -> the compiled run

    def data_of(self, physics):
        """One robot's MJX data from its `mjSTATE_FULLPHYSICS` row (traced; the rest as the standing robot's: a
        tick starts its solver cold and computes everything else from the state)."""
        return self._template.replace(time=physics[0], qpos=physics[self._qpos], qvel=physics[self._qvel])

    @staticmethod
    def physics_of(data):
        """The `mjSTATE_FULLPHYSICS` row of one robot's MJX data (traced)."""
        return jnp.concatenate([jnp.reshape(data.time, (1,)), data.qpos, data.qvel])

    def control_tick(self, data, state: motion.MotionState, gyro, action, target):
        """One control tick of one robot (traced, for a caller's `vmap` and `scan`): the motion controller with
        `action` [4], its kicks aimed at the field point `target` [2] (nan: none, `motion.NO_AIM`), then the tick's
        substeps.  Returns the data, the motion state and the gyro reading after it, and what it shows (`Tick`)."""
        a = self.addresses
        x, y, yaw, _, _ = base.torso_pose(data.qpos, jnp)
        ball, torso = data.qpos[a.ball_qpos:a.ball_qpos + 2], jnp.stack([x, y, yaw])
        state, targets = motion.control(self.walk_params, self.kick_params, state, action,
                                        motion.ball_in_robot_frame(torso, ball), motion.aim(torso, ball, target), gyro)
        # A cold start, as every runner's tick (`base`).
        data = data.replace(ctrl=data.ctrl.at[jnp.asarray(a.legs)].set(targets),
                            qacc_warmstart=jnp.zeros_like(data.qacc_warmstart))

        def substep(_, inner):
            data, total = inner
            data = self._mjx.step(self.mx, data)
            return data, total + data.sensordata[a.gyro]

        data, total = jax.lax.fori_loop(0, a.substeps, substep, (data, jnp.zeros(3)))
        x, y, yaw, _, _ = base.torso_pose(data.qpos, jnp)
        seen = Tick(torso=jnp.stack([x, y, yaw]), ball=data.qpos[a.ball_qpos:a.ball_qpos + 2],
                    fallen=base.fallen(data.qpos, jnp), kicking=state.kicking)
        return data, state, total / a.substeps, seen

    def _one(self, physics, state: motion.MotionState, action, gyro, target, ticks: int):
        def one_tick(carry, _):
            data, state, gyro, seen = self.control_tick(*carry, action, target)
            return (data, state, gyro), seen

        (data, state, gyro), trace = jax.lax.scan(one_tick, (self.data_of(physics), state, gyro), None, length=ticks)
        return self.physics_of(data), state, gyro, trace

    def padded_size(self, count: int) -> int:
        """How many robots a call for `count` runs: a power of two of at least the platform's smallest, a multiple
        of the devices; or, with a fixed `batch`, a multiple of it."""
        if self.batch is not None:
            return -(-count // self.batch) * self.batch
        shares = len(self.devices)
        return -(-_padded(count, self._smallest) // shares) * shares

    def spread(self, tree, size: int):
        """A batch `tree` (numpy, float64 as float32) padded to `size` rows with copies of its first and put on
        the engine's devices, each holding its share of the rows."""
        tree = jax.tree.map(lambda v: v.astype(np.float32) if v.dtype == np.float64 else v, _pad(tree, size))
        return jax.device_put(tree, self._spread)

    def run(self, robots: Robots, actions, ticks: int, targets=None) -> tuple[Robots, Tick]:
        if ticks not in self._runs:
            self._runs[ticks] = jax.jit(jax.vmap(lambda p, s, u, g, t: self._one(p, s, u, g, t, ticks)))
        count = len(robots)
        size = self.padded_size(count) if self.batch is None else self.batch
        actions = np.asarray(actions, np.float32)
        targets = np.full((count, 2), motion.NO_AIM, np.float32) if targets is None else np.asarray(targets, np.float32)
        parts = []
        for start in range(0, count, size):
            rows = slice(start, min(start + size, count))
            part = take(robots, rows)
            inputs = self.spread((part.physics, part.motion, actions[rows], part.gyro, targets[rows]), size)
            parts.append(jax.device_get(self._runs[ticks](*inputs)) + (rows.stop - rows.start,))
        physics, state, gyro, trace = _joined(parts)
        robots = Robots(physics=np.asarray(physics, np.float64), motion=state, gyro=np.asarray(gyro, np.float64))
        # The trace is [R, T, ...] from the vmap; [T, R, ...] as the interface has it.
        return robots, jax.tree.map(lambda v: np.swapaxes(v, 0, 1), trace)


def _joined(parts):
    """The calls' outputs (physics, motion, gyro, trace, rows used) joined along the robots, padding dropped."""
    return tuple(concatenate([take(part[k], slice(0, part[4])) for part in parts]) for k in range(4))
