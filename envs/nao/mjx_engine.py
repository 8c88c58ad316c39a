"""Walking and kicking NAOs in MJX: the walk engine or the kick and the physics of one robot in one
`lax.scan`, for `jax.vmap`.

`MjxRunner(model)` holds the MJX model and the addresses the engines need; its methods are pure
functions of arrays (the caller jits and vmaps them, over robots and over parameters).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco

from nao_plan.envs.nao import base, constants, kick, model as nao_model, walk


class Rollout(NamedTuple):
    base: jax.Array  # [T, 3] torso (x, y, yaw) after each control tick; the yaw unwrapped
    height: jax.Array  # [T] torso centre height (m)
    ball: jax.Array  # [T, 2] the ball's centre (x, y)
    fell_at: jax.Array  # [] s, the first tick counted as fallen; inf if the robot stayed up


class MjxRunner:
    def __init__(self, model: mujoco.MjModel | None = None):
        from mujoco import mjx

        self._mjx = mjx
        self.model = nao_model.load_model() if model is None else model
        self.mx = mjx.put_model(self.model)
        self.addresses = base.Addresses.of(self.model)
        self._standing = mjx.put_data(self.model, nao_model.standing_data(self.model))

    def reset(self, params: walk.WalkParams):
        """The walk state, the MJX data of the standing robot and its gyro reading [3]."""
        state = walk.init(params)
        a = self.addresses
        data = self._standing.replace(ctrl=self._standing.ctrl.at[jnp.asarray(a.legs)].set(state.targets))
        return state, data, data.sensordata[a.gyro]

    def tick(self, params: walk.WalkParams, state: walk.WalkState, data, gyro, command, impulse=jnp.zeros(3)):
        """One 20 ms control tick of the walk from the gyro reading [3] of the tick before; `impulse` [3]
        (N s) pushes the torso at its start. Returns the walk state, the data and the new gyro reading."""
        state, targets = walk.control(params, state, command, gyro)
        return (state,) + self._physics(data, targets, impulse)

    def _physics(self, data, targets, impulse):
        """The tick's physics steps: the data after them and the gyro reading, the mean rate over the tick
        (see `constants.CONTROL_DT`)."""
        a = self.addresses
        data = data.replace(ctrl=data.ctrl.at[jnp.asarray(a.legs)].set(targets),
                            qvel=data.qvel.at[:3].add(impulse / a.torso_mass))

        def substep(_, carry):
            data, total = carry
            data = self._mjx.step(self.mx, data)
            return data, total + data.sensordata[a.gyro]

        data, total = jax.lax.fori_loop(0, a.substeps, substep, (data, jnp.zeros(3)))
        return data, total / a.substeps

    def rollout(self, params: walk.WalkParams, commands, push_tick=-1, impulse=jnp.zeros(3)) -> Rollout:
        """Walk with `commands` [T, 3] from standing; push with `impulse` at tick `push_tick` (-1: never)."""
        state, data, gyro = self.reset(params)

        def control(state, data, gyro, tick, command):
            return self.tick(params, state, data, gyro, command, jnp.where(tick == push_tick, impulse, 0.0))

        return self._scan(control, state, data, gyro, jnp.asarray(commands, jnp.float32))

    def kick_rollout(self, params: kick.KickParams, walk_params: walk.WalkParams, left, ball_offset,
                     ticks: int) -> Rollout:
        """Kick with the left foot (`left` true) or the right one from standing, the ball at
        `kick.ball_spot` moved by `ball_offset` [2] (m); `ticks` control ticks in all."""
        _, data, gyro = self.reset(walk_params)
        ball = kick.ball_spot(walk_params, params, left) + ball_offset
        b = self.addresses.ball_qpos
        data = data.replace(qpos=data.qpos.at[b:b + 2].set(ball))
        state = kick.init(walk_params)

        def control(state, data, gyro, tick, _):
            state, targets = kick.control(params, walk_params, state, left, gyro)
            return (state,) + self._physics(data, targets, jnp.zeros(3))

        return self._scan(control, state, data, gyro, jnp.zeros((ticks, 0)))

    def _scan(self, control, state, data, gyro, inputs) -> Rollout:
        """Run `control(state, data, gyro, tick, input) -> (state, data, gyro)` over `inputs` [T, ...]."""
        ball = self.addresses.ball_qpos

        def body(carry, tick_input):
            state, data, gyro, yaw, fell_at = carry
            tick, value = tick_input
            state, data, gyro = control(state, data, gyro, tick, value)
            x, y, new_yaw, height, _ = base.torso_pose(data.qpos, jnp)
            yaw = yaw + jnp.arctan2(jnp.sin(new_yaw - yaw), jnp.cos(new_yaw - yaw))
            t = (tick + 1) * constants.CONTROL_DT
            fell_at = jnp.where(base.fallen(data.qpos, jnp) & jnp.isinf(fell_at), t, fell_at)
            return (state, data, gyro, yaw, fell_at), (jnp.stack([x, y, yaw]), height,
                                                       data.qpos[ball:ball + 2])

        ticks = jnp.arange(inputs.shape[0])
        carry = (state, data, gyro, jnp.zeros(()), jnp.array(jnp.inf))
        (_, _, _, _, fell_at), (pose, height, ball) = jax.lax.scan(body, carry, (ticks, inputs))
        return Rollout(base=pose, height=height, ball=ball, fell_at=fell_at)
