"""The device replay (`replay_batch` with an engine that traces a tick, MJX's on an accelerator: each robot's whole
plan in one scan) against the host's step-by-step replay (every robot's step k together, the kicks tick by tick), on
a kinematic stand-in for the physics that both can run: the same outcomes, steps, kick times, poses and balls.
MJX itself against the C engine is the slow test in `test_execute.py`."""

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from nao_plan import Planner, PlannerConfig, Scenario
from nao_plan.envs import replay_batch
from nao_plan.envs.nao import constants, rollouts

DT = constants.CONTROL_DT
FRICTION = 0.96  # the kicked ball keeps this share of its speed a tick
KICK_TICKS = 10  # a kick lasts this long once the robot stands on its spot
SPOT = 0.15  # m behind the ball along the heading
DEFLECTION = 0.2  # rad: the ball leaves this much left of the heading (some kicks miss)


class Data(NamedTuple):
    time: jax.Array
    qpos: jax.Array  # [5] x, y, yaw, ball x, ball y
    qvel: jax.Array  # [2] the ball's velocity


class Motion(NamedTuple):
    kicking: jax.Array  # bool
    timer: jax.Array  # int32: ticks into the kick


class Addresses(NamedTuple):
    ball_qpos: int = 3
    ball_qvel: int = 0
    substeps: int = 1


def control_tick(data, state: Motion, gyro, action, target):
    """One tick of the kinematic robot (traced)."""
    x, y, yaw, bx, by = data.qpos
    heading = jnp.stack([jnp.cos(yaw), jnp.sin(yaw)])
    spot = jnp.stack([bx, by]) - SPOT * heading
    to_spot = spot - jnp.stack([x, y])
    approaching = (action[3] > 0.5) & ~state.kicking
    on_spot = jnp.linalg.norm(to_spot) < 0.02
    begins = approaching & on_spot
    step = jnp.clip(to_spot, -0.3 * DT, 0.3 * DT)
    forward, left, turn = action[0] * DT, action[1] * DT, action[2] * DT
    walk = jnp.stack([x + heading[0] * forward - heading[1] * left, y + heading[1] * forward + heading[0] * left,
                      yaw + turn])
    pose = jnp.where(approaching & ~on_spot, jnp.stack([x + step[0], y + step[1], yaw]),
                     jnp.where(approaching | state.kicking, jnp.stack([x, y, yaw]), walk))
    timer = jnp.where(state.kicking, state.timer + 1, jnp.where(begins, 0, state.timer))
    ends = state.kicking & (timer >= KICK_TICKS)
    distance = jnp.linalg.norm(target - jnp.stack([bx, by]))
    kicked = jnp.stack([jnp.cos(yaw + DEFLECTION), jnp.sin(yaw + DEFLECTION)])
    launch = kicked * distance * (1 - FRICTION) / DT  # rolls to rest at the target's distance
    velocity = jnp.where(ends, launch, data.qvel * FRICTION)
    ball = jnp.stack([bx, by]) + velocity * DT
    data = Data(time=data.time + DT, qpos=jnp.concatenate([pose, ball]), qvel=velocity)
    state = Motion(kicking=(state.kicking | begins) & ~ends, timer=timer)
    return data, state, gyro, rollouts.Tick(torso=pose, ball=ball, fallen=jnp.array(False),
                                            kicking=state.kicking)


class KinematicHost:
    """A point robot that walks its twist exactly; a kick walks it to a spot behind the ball along its heading, then
    sends the ball `DEFLECTION` off the heading, just far enough to stop at the target's distance; the host's
    interface."""

    addresses = Addresses()

    def standing(self, poses, balls) -> rollouts.Robots:
        count = len(poses)
        physics = np.concatenate([np.zeros((count, 1)), poses, balls, np.zeros((count, 2))], 1)
        return rollouts.Robots(physics=physics, motion=Motion(np.zeros(count, bool), np.zeros(count, np.int32)),
                               gyro=np.zeros((count, 3)))

    def data_of(self, physics):
        return Data(time=physics[0], qpos=physics[1:6], qvel=physics[6:8])

    @staticmethod
    def physics_of(data):
        return jnp.concatenate([data.time[None], data.qpos, data.qvel])

    def read(self, robots: rollouts.Robots) -> rollouts.Tick:
        q = robots.physics[:, 1:6]
        return rollouts.Tick(torso=q[:, :3], ball=q[:, 3:5].copy(), fallen=np.zeros(len(q), bool),
                             kicking=np.asarray(robots.motion.kicking))

    def ball_velocity(self, robots: rollouts.Robots) -> np.ndarray:
        return robots.physics[:, 6:8]

    def tick(self, robots, actions, targets=None):
        robots, trace = self.run(robots, actions, 1, targets)
        return robots, jax.tree.map(lambda v: v[0], trace)

    def run(self, robots: rollouts.Robots, actions, ticks: int, targets=None):
        targets = np.full((len(robots), 2), np.nan) if targets is None else targets
        physics, state, gyro, trace = _run(ticks)(jnp.asarray(robots.physics, jnp.float32), robots.motion,
                                                  jnp.asarray(robots.gyro, jnp.float32),
                                                  jnp.asarray(actions, jnp.float32), jnp.asarray(targets, jnp.float32))
        robots = rollouts.Robots(physics=np.asarray(physics, np.float64), motion=jax.device_get(state),
                                 gyro=np.asarray(gyro, np.float64))
        return robots, jax.tree.map(lambda v: np.swapaxes(np.asarray(v), 0, 1), trace)


class KinematicDevice(KinematicHost):
    """The same robot with the device's interface too (`control_tick` traced in the replay's scan)."""

    control_tick = staticmethod(control_tick)

    def padded_size(self, count: int) -> int:
        return count + 3  # padded, as MJX pads

    def spread(self, tree, size: int):
        pad = lambda v: np.concatenate([v, np.repeat(v[:1], size - len(v), 0)])
        return jax.tree.map(lambda v: jnp.asarray(pad(np.asarray(v).astype(np.float32) if np.asarray(v).dtype
                                                              == np.float64 else np.asarray(v))), tree)


@functools.lru_cache(maxsize=None)
def _run(ticks: int):
    """The host's run of `ticks` ticks of a batch, compiled once per length."""

    def one(physics, state, gyro, action, target):
        def body(carry, _):
            data, state, gyro, seen = control_tick(*carry, action, target)
            return (data, state, gyro), seen

        (data, state, gyro), trace = jax.lax.scan(body, (KinematicHost().data_of(physics), state, gyro), None,
                                                  length=ticks)
        return KinematicHost.physics_of(data), state, gyro, trace

    return jax.jit(jax.vmap(one))


def test_the_device_replay_gives_the_hosts_step_by_step_replay():
    scenarios = [Scenario(robot=(-1.2, 0.1, 0.0), ball=(0.0, 0.0), target=(4.5, 0.0)),
                 Scenario(robot=(-0.9, -0.7, 0.6), ball=(0.2, 0.1), target=(4.0, 1.5)),
                 Scenario(robot=(0.8, 0.5, 2.5), ball=(0.0, 0.0), target=(-4.0, 0.0)),
                 Scenario(robot=(1.5, -1.0, 1.0), ball=(0.5, 0.5), target=(-3.0, 3.0)),
                 Scenario(robot=(-9.0, 0.0, 3.0), ball=(0.0, 0.0), target=(4.5, 0.0))]
    plans = Planner("analytic", PlannerConfig(depth=6)).plan_batch(scenarios)
    assert plans.found[:4].all() and not plans.found[4]
    by_steps = replay_batch(scenarios, plans, KinematicHost())
    on_device = replay_batch(scenarios, plans, KinematicDevice())
    assert by_steps.outcome.tolist() == on_device.outcome.tolist()
    assert {"scored", "missed"} <= set(on_device.outcome) and on_device.outcome[4] == "no_plan"
    np.testing.assert_array_equal(on_device.steps, by_steps.steps)
    np.testing.assert_array_equal(on_device.steps[:4], plans.depth[:4])
    np.testing.assert_array_equal(on_device.kicked_to_target, by_steps.kicked_to_target)
    np.testing.assert_allclose(on_device.time_to_kick, by_steps.time_to_kick, atol=1e-9, equal_nan=True)
    np.testing.assert_allclose(on_device.poses, by_steps.poses, atol=1e-4, equal_nan=True)
    np.testing.assert_allclose(on_device.balls, by_steps.balls, atol=1e-4, equal_nan=True)
