"""The soccer scene as a Brax `PipelineEnv` (MJX backend) whose actions are walk commands.

An action is a motion-primitive command [3] (forward m/s, left m/s, turn rad/s), the twist of a
`nao_plan.effects.PRIMITIVES` entry (`primitive_command`); each `step` is one 20 ms control tick of
the walk engine, which turns the command into leg joint targets, followed by the physics steps of
that tick. The walk engine's state rides in `state.info["walk"]`.

Observation [16]: torso (x, y, cos yaw, sin yaw, height), the gyro [3], the ball relative to the
torso in its yaw frame (x, y), the ball's velocity in the world (x, y), the walk phase (cos, sin),
whether the left foot swings, and the time since reset. `done` when the torso falls (lower than
`constants.FALL_HEIGHT` or tilted more than `constants.FALL_TILT`). The reward is the decrease of the
robot-to-ball distance over the tick (m), a shaping for approaching the ball that a planner or a
learner can replace.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import PipelineEnv, State
from brax.io import mjcf

from nao_plan.effects import PRIMITIVES
from nao_plan.envs.nao import constants, model as nao_model, mjx_walk, walk

OBSERVATION_SIZE = 16


def primitive_command(name: str) -> jax.Array:
    """The walk command [3] of a primitive of `nao_plan.effects.PRIMITIVES` (the kick: stand still)."""
    if name not in PRIMITIVES:
        raise ValueError(f"primitive: unknown name {name!r}; known: {tuple(PRIMITIVES)}")
    spec = PRIMITIVES[name]
    return jnp.array([spec.forward, spec.lateral, spec.turn], jnp.float32)


class NaoSoccer(PipelineEnv):
    """The NAO and the ball on the 2011 field; jit and vmap `reset` and `step`."""

    def __init__(self, walk_params: walk.WalkParams | None = None, ball_range=((0.3, 2.0), (-1.0, 1.0))):
        """`ball_range` ((x lo, x hi), (y lo, y hi)), m: where `reset` places the ball, uniformly, ahead of
        the robot (which stands at the origin facing +x)."""
        model = nao_model.load_model()
        self._walk_params = walk.default_params() if walk_params is None else walk_params
        walk.check(self._walk_params)
        self._ball_range = np.asarray(ball_range, np.float32)
        if self._ball_range.shape != (2, 2) or np.any(self._ball_range[:, 0] > self._ball_range[:, 1]):
            raise ValueError(f"ball_range: expected ((x lo, x hi), (y lo, y hi)) with lo <= hi, got {ball_range}")
        substeps = round(constants.CONTROL_DT / model.opt.timestep)
        super().__init__(mjcf.load_model(model), backend="mjx", n_frames=substeps)
        self._legs = jnp.asarray(nao_model.actuator_index(model, constants.LEFT_LEG + constants.RIGHT_LEG))
        adr = int(model.sensor_adr[model.sensor("gyro").id])
        self._gyro = slice(adr, adr + 3)
        self._ball_qpos = int(model.jnt_qposadr[model.joint("ball").id])
        self._ball_qvel = int(model.jnt_dofadr[model.joint("ball").id])
        standing = nao_model.standing_data(model)
        self._q0, self._ctrl0 = jnp.asarray(standing.qpos), jnp.asarray(standing.ctrl)

    @property
    def action_size(self) -> int:
        return 3

    @property
    def walk_params(self) -> walk.WalkParams:
        return self._walk_params

    def ball_xy(self, pipeline_state) -> jax.Array:
        """The ball's position [2] on the field (m)."""
        return pipeline_state.qpos[self._ball_qpos:self._ball_qpos + 2]

    def reset(self, rng: jax.Array) -> State:
        lo, hi = self._ball_range[:, 0], self._ball_range[:, 1]
        ball = jax.random.uniform(rng, (2,), minval=lo, maxval=hi)
        q = self._q0.at[self._ball_qpos:self._ball_qpos + 2].set(ball)
        walk_state = walk.init(self._walk_params)
        ctrl = self._ctrl0.at[self._legs].set(walk_state.targets)
        pipeline_state = self.pipeline_init(q, jnp.zeros(self.sys.nv), ctrl=ctrl)
        info = {"walk": walk_state, "time": jnp.zeros(())}
        obs = self._observe(pipeline_state, walk_state, info["time"])
        zero = jnp.zeros(())
        return State(pipeline_state, obs, zero, zero, {"ball_distance": self._ball_distance(pipeline_state)}, info)

    def step(self, state: State, action: jax.Array) -> State:
        walk_state, targets = walk.control(self._walk_params, state.info["walk"], action,
                                           state.pipeline_state.sensordata[self._gyro])
        ctrl = state.pipeline_state.ctrl.at[self._legs].set(targets)
        pipeline_state = self.pipeline_step(state.pipeline_state, ctrl)
        time = state.info["time"] + constants.CONTROL_DT
        fallen = mjx_walk.fallen(pipeline_state.qpos)
        distance = self._ball_distance(pipeline_state)
        reward = state.metrics["ball_distance"] - distance
        info = {"walk": walk_state, "time": time}
        return state.replace(pipeline_state=pipeline_state, obs=self._observe(pipeline_state, walk_state, time),
                             reward=reward, done=fallen.astype(jnp.float32), metrics={"ball_distance": distance},
                             info=info)

    def _ball_distance(self, pipeline_state):
        ball = self.ball_xy(pipeline_state)
        return jnp.hypot(ball[0] - pipeline_state.qpos[0], ball[1] - pipeline_state.qpos[1])

    def _observe(self, pipeline_state, walk_state: walk.WalkState, time):
        q, qd = pipeline_state.qpos, pipeline_state.qvel
        x, y, yaw, height, _ = mjx_walk.torso_pose(q)
        c, s = jnp.cos(yaw), jnp.sin(yaw)
        ball = self.ball_xy(pipeline_state)
        dx, dy = ball[0] - x, ball[1] - y
        ball = jnp.stack([c * dx + s * dy, -s * dx + c * dy])  # in the torso's yaw frame
        phase = 2 * jnp.pi * walk_state.phase
        return jnp.concatenate([
            jnp.stack([x, y, c, s, height]), pipeline_state.sensordata[self._gyro], ball,
            qd[self._ball_qvel:self._ball_qvel + 2],
            jnp.stack([jnp.cos(phase), jnp.sin(phase), walk_state.left_swings.astype(jnp.float32), time]),
        ])
