"""The soccer scene as a Brax `PipelineEnv` (MJX backend) whose actions are motion-primitive commands.

Registered with Brax as `nao_soccer` (`NaoSoccer`) and `nao_soccer_goal` (`NaoSoccerGoal`, a target to kick the
ball to): `brax.envs.get_environment("nao_soccer")` once `nao_plan.envs.nao.soccer` is imported, and
`brax.envs.wrappers.training.wrap` applies as to any Brax environment (`step` keeps every key of `state.info` and
`state.metrics` it is given).

Action [4]: (forward m/s, left m/s, turn rad/s, kick): the twist of a `nao_plan.effects.PRIMITIVES` entry and, for
the kick, a last component > 0.5 (`primitive_command`; `motion.KICK_LEFT` or `KICK_RIGHT` name the kicking foot,
which is otherwise the one on the ball's side). Each `step` is one 20 ms control tick of `motion.control` (the
walk engine, or the kick primitive: approach the kick spot, then kick; with a target the approach turns to aim at
it), which turns the action into leg joint targets, followed by the physics steps of that tick. The motion state
rides in `state.info["motion"]`, the gyro reading for the next tick (the mean rate over the tick, see
`constants.CONTROL_DT`) in `state.info["gyro"]`.

Observation [17] (with a target [19]): torso (x, y, cos yaw, sin yaw, height), the gyro [3], the ball relative to
the torso in its yaw frame (x, y), the ball's velocity in the world (x, y), the walk phase (cos, sin), whether the
left foot swings, the kick's progress (0 when walking, 0 -> 1 over a kick), the time since reset (s), and with a
target the target relative to the torso in its yaw frame (x, y). Reward: the decrease over the tick of the
robot-to-ball distance (m; a shaping for approaching the ball that a planner or a learner can replace), or with a
target of the ball-to-target distance (m; the ball reaching the target from d m away earns d in all). `done` when
the torso falls (lower than `constants.FALL_HEIGHT` or tilted more than `constants.FALL_TILT`), and with a target
when the ball lies within `GOAL_RADIUS` of it. Metrics: `ball_distance` (m, robot to ball), with a target
`target_distance` (m, ball to target).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from brax import envs
from brax.envs.base import PipelineEnv, State
from brax.io import mjcf

from nao_plan.propositions import Tolerances
from nao_plan.scenario import Field
from nao_plan.envs.nao import base, constants, kick, model as nao_model, motion, walk

OBSERVATION_SIZE = 17  # without a target; 19 with one
ACTION_SIZE = 4
GOAL_RADIUS = Tolerances().target_radius  # m: the planner's BallTarg (half the 2.1 m goal of 2011)
GOAL_TARGET = (4.5, 0.0)  # m, `NaoSoccerGoal`'s target unless given: beyond every ball of `reset`, within a kick


def primitive_command(name: str) -> jax.Array:
    """The action [4] of a primitive of `nao_plan.effects.PRIMITIVES` (`motion.primitive_action`: its twist, and
    for the kick the foot on the ball's side)."""
    return jnp.asarray(motion.primitive_action(name))


class NaoSoccer(PipelineEnv):
    """The NAO and the ball on the 2011 field; jit and vmap `reset` and `step`."""

    def __init__(self, walk_params: walk.WalkParams | None = None, kick_params: kick.KickParams | None = None,
                 ball_range=((0.3, 2.0), (-1.0, 1.0)), target: tuple[float, float] | None = None):
        """`ball_range` ((x lo, x hi), (y lo, y hi)), m: where `reset` places the ball, uniformly, ahead of
        the robot (which stands at the origin facing +x).  `target` (x, y), m, on the field: the point the ball is
        to reach (see the module's docstring); None: none."""
        model = nao_model.load_model()
        self._walk_params = walk.default_params() if walk_params is None else walk_params
        walk.check(self._walk_params)
        self._kick_params = kick.default_params() if kick_params is None else kick_params
        kick.check(self._kick_params)
        self._ball_range = np.asarray(ball_range, np.float32)
        if self._ball_range.shape != (2, 2) or np.any(self._ball_range[:, 0] > self._ball_range[:, 1]):
            raise ValueError(f"ball_range: expected ((x lo, x hi), (y lo, y hi)) with lo <= hi, got {ball_range}")
        self._target = None if target is None else jnp.asarray(Field().point("target", target), jnp.float32)
        super().__init__(mjcf.load_model(model), backend="mjx", n_frames=base.Addresses.of(model).substeps)
        a = base.Addresses.of(model)
        self._legs, self._gyro, self._ball_qpos, self._ball_qvel = jnp.asarray(a.legs), a.gyro, a.ball_qpos, a.ball_qvel
        standing = nao_model.standing_data(model)
        self._q0, self._ctrl0 = jnp.asarray(standing.qpos), jnp.asarray(standing.ctrl)

    @property
    def action_size(self) -> int:
        return ACTION_SIZE

    @property
    def walk_params(self) -> walk.WalkParams:
        return self._walk_params

    @property
    def kick_params(self) -> kick.KickParams:
        return self._kick_params

    def ball_xy(self, pipeline_state) -> jax.Array:
        """The ball's position [2] on the field (m)."""
        return pipeline_state.qpos[self._ball_qpos:self._ball_qpos + 2]

    def place_ball(self, state: State, xy) -> State:
        """The state with the ball moved to `xy` [2] on the field (m), at rest."""
        q = state.pipeline_state.qpos.at[self._ball_qpos:self._ball_qpos + 2].set(jnp.asarray(xy, jnp.float32))
        qd = state.pipeline_state.qvel.at[self._ball_qvel:self._ball_qvel + 6].set(0.0)
        pipeline_state = state.pipeline_state.replace(qpos=q, qvel=qd)
        return state.replace(pipeline_state=pipeline_state, obs=self._observe(pipeline_state, state.info),
                             metrics={**state.metrics, **self._metrics(pipeline_state)})

    def reset(self, rng: jax.Array) -> State:
        lo, hi = self._ball_range[:, 0], self._ball_range[:, 1]
        ball = jax.random.uniform(rng, (2,), minval=lo, maxval=hi)
        q = self._q0.at[self._ball_qpos:self._ball_qpos + 2].set(ball)
        motion_state = motion.init(self._walk_params)
        ctrl = self._ctrl0.at[self._legs].set(motion_state.walk.targets)
        pipeline_state = self.pipeline_init(q, jnp.zeros(self.sys.nv), ctrl=ctrl)
        info = {"motion": motion_state, "gyro": pipeline_state.sensordata[self._gyro], "time": jnp.zeros(())}
        obs = self._observe(pipeline_state, info)
        zero = jnp.zeros(())
        return State(pipeline_state, obs, zero, zero, self._metrics(pipeline_state), info)

    def step(self, state: State, action: jax.Array) -> State:
        before = state.pipeline_state
        # Without a target a kick aims at nothing (it does not turn first).
        aim = motion.NO_AIM if self._target is None else motion.aim(self._torso(before), self.ball_xy(before),
                                                                      self._target)
        motion_state, targets = motion.control(self._walk_params, self._kick_params, state.info["motion"], action,
                                               self._ball_in_robot_frame(before), aim, state.info["gyro"])
        ctrl = before.ctrl.at[self._legs].set(targets)
        pipeline_state, gyro = self._physics(before, ctrl)
        done = base.fallen(pipeline_state.qpos, jnp)
        metrics = self._metrics(pipeline_state)
        if self._target is None:
            reward = self._ball_distance(before) - metrics["ball_distance"]
        else:
            reward = self._target_distance(before) - metrics["target_distance"]
            done |= metrics["target_distance"] <= GOAL_RADIUS
        # Every key the caller's wrappers keep in `info` and `metrics` stays.
        info = {**state.info, "motion": motion_state, "gyro": gyro, "time": state.info["time"] + constants.CONTROL_DT}
        return state.replace(pipeline_state=pipeline_state, obs=self._observe(pipeline_state, info),
                             reward=reward, done=done.astype(jnp.float32), metrics={**state.metrics, **metrics},
                             info=info)

    def _metrics(self, pipeline_state) -> dict:
        metrics = {"ball_distance": self._ball_distance(pipeline_state)}
        if self._target is not None:
            metrics["target_distance"] = self._target_distance(pipeline_state)
        return metrics

    def _target_distance(self, pipeline_state):
        return jnp.linalg.norm(self.ball_xy(pipeline_state) - self._target)

    def _torso(self, pipeline_state):
        x, y, yaw, _, _ = base.torso_pose(pipeline_state.qpos, jnp)
        return jnp.stack([x, y, yaw])

    def _physics(self, pipeline_state, ctrl):
        """`pipeline_step` that also returns the gyro reading [3], the mean rate over the tick (see
        `constants.CONTROL_DT`); `info["gyro"]` carries it to the next tick's control."""

        def substep(carry, _):
            pipeline_state, total = carry
            pipeline_state = self._pipeline.step(self.sys, pipeline_state, ctrl, self._debug)
            return (pipeline_state, total + pipeline_state.sensordata[self._gyro]), None

        # A cold start, as every runner's tick (`base`).
        pipeline_state = pipeline_state.replace(qacc_warmstart=jnp.zeros_like(pipeline_state.qacc_warmstart))
        (pipeline_state, total), _ = jax.lax.scan(substep, (pipeline_state, jnp.zeros(3)), (), self._n_frames)
        return pipeline_state, total / self._n_frames

    def _ball_distance(self, pipeline_state):
        ball = self.ball_xy(pipeline_state)
        return jnp.hypot(ball[0] - pipeline_state.qpos[0], ball[1] - pipeline_state.qpos[1])

    def _ball_in_robot_frame(self, pipeline_state):
        return motion.ball_in_robot_frame(self._torso(pipeline_state), self.ball_xy(pipeline_state))

    def _observe(self, pipeline_state, info):
        q, qd = pipeline_state.qpos, pipeline_state.qvel
        x, y, yaw, height, _ = base.torso_pose(q, jnp)
        motion_state = info["motion"]
        phase = 2 * jnp.pi * motion_state.walk.phase
        return jnp.concatenate([
            jnp.stack([x, y, jnp.cos(yaw), jnp.sin(yaw), height]), info["gyro"],
            self._ball_in_robot_frame(pipeline_state), qd[self._ball_qvel:self._ball_qvel + 2],
            jnp.stack([jnp.cos(phase), jnp.sin(phase), motion_state.walk.left_swings.astype(jnp.float32),
                       motion.kick_progress(self._kick_params, motion_state), info["time"]]),
        ] + ([] if self._target is None else [motion.ball_in_robot_frame(self._torso(pipeline_state), self._target)]))


class NaoSoccerGoal(NaoSoccer):
    """`NaoSoccer` with a target the ball is to reach (default `GOAL_TARGET`): Brax's `nao_soccer_goal`."""

    def __init__(self, target: tuple[float, float] = GOAL_TARGET, **kwargs):
        super().__init__(target=target, **kwargs)


envs.register_environment("nao_soccer", NaoSoccer)
envs.register_environment("nao_soccer_goal", NaoSoccerGoal)


def device_put_replicated(x, devices):
    """What `jax.device_put_replicated` did, JAX's migration guide's drop-in: `x` stacked once per device.  Brax 0.14's
    PPO still calls it and JAX 0.10 removed it (google/brax#671, open); a PPO run on JAX >= 0.10 sets it back
    (`jax.device_put_replicated = device_put_replicated`) where it is missing."""
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    sharding = NamedSharding(Mesh(np.array(devices), ("x",)), PartitionSpec("x"))
    return jax.tree.map(lambda y: jax.device_put(jnp.stack([y] * len(devices)), sharding), x)
