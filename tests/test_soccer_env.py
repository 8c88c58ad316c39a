"""The Brax environment (MJX): jit and vmap of reset and step, and MJX against MuJoCo's C engine walking.

One compile of each function is shared by the module's tests (MJX compiles take 20-30 s on a CPU).
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nao_plan.envs.nao import c_engine, constants, kick, soccer

BATCH = 2
FAR_BALL = ((3.0, 3.5), (-0.5, 0.5))  # out of the robot's way for a second of walking


@pytest.fixture(scope="module")
def env():
    return soccer.NaoSoccer(ball_range=FAR_BALL)


@pytest.fixture(scope="module")
def batched(env):
    return jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))


def test_reset_and_step_jit_and_vmap_without_nan(env, batched):
    reset, step = batched
    state = reset(jax.random.split(jax.random.PRNGKey(0), BATCH))
    assert state.obs.shape == (BATCH, soccer.OBSERVATION_SIZE)
    balls = np.asarray(jax.vmap(env.ball_xy)(state.pipeline_state))
    assert not np.allclose(balls[0], balls[1])  # each member draws its own ball
    actions = jnp.stack([soccer.primitive_command("straight"), soccer.primitive_command("turn_left")])
    for _ in range(5):
        state = step(state, actions)
    assert bool(jnp.all(jnp.isfinite(state.obs))) and bool(jnp.all(state.done == 0))
    assert np.allclose(np.asarray(state.obs[:, -1]), 0.1, atol=1e-5)  # five 20 ms ticks


def test_bad_arguments_are_refused_before_tracing():
    with pytest.raises(ValueError, match="ball_range"):
        soccer.NaoSoccer(ball_range=((2.0, 1.0), (0.0, 1.0)))
    with pytest.raises(ValueError, match="primitive"):
        soccer.primitive_command("moonwalk")


@pytest.mark.parametrize("name", ["straight", "curve_left_0.5"])
def test_mjx_walks_like_the_c_engine(env, batched, name):
    """One second of the same walk from the same state in MJX and in the C engine.

    The engines differ in arithmetic (MJX runs float32 here, the C engine float64) and in how their
    solvers converge at the foot impacts, which amplify small differences every step (five and a half
    steps in 1 s). Measured with the shipped parameters, the torso paths part by up to 1.2 cm (the straight
    walk, 0.6 m walked) and the headings after 1 s (averaged over the last step, as the torso's yaw wobbles
    by up to 0.1 rad within each step) by 0.04 rad. The bounds, 3 cm and 0.10 rad, are a fifth and a third
    of the planner's kick-zone tolerances (0.15 m, 0.30 rad): close enough to run batches in MJX, not to
    mix the engines within one effect table (the calibration measures in the engine that executes).
    """
    reset, step = batched
    state = reset(jax.random.split(jax.random.PRNGKey(1), BATCH))
    command = soccer.primitive_command(name)
    path = []
    for _ in range(50):
        state = step(state, jnp.stack([command, command]))
        path.append(np.asarray(state.obs[0, :4]))
    path = np.array(path)
    mjx_base = np.column_stack([path[:, 0], path[:, 1], np.unwrap(np.arctan2(path[:, 3], path[:, 2]))])
    ball = tuple(np.asarray(jax.vmap(env.ball_xy)(state.pipeline_state))[0])
    c = c_engine.run_walk(np.tile(np.asarray(command[:3]), (50, 1)), env.walk_params, ball=ball)
    assert math.isnan(c.fell_at) and bool(jnp.all(state.done == 0))
    gap = np.abs(mjx_base[:, :2] - c.base[:, :2]).max()
    # The torso's yaw wobbles with every step (by up to 0.1 rad) and the two engines wobble out of step;
    # the heading that a primitive leaves behind is the mean over the last step.
    last_step = round(env.walk_params.step_period / constants.CONTROL_DT)
    heading_gap = abs(mjx_base[-last_step:, 2].mean() - c.base[-last_step:, 2].mean())
    assert gap <= 0.03 and heading_gap <= 0.10, (name, gap, heading_gap)


def test_the_mjx_runner_walks_like_the_c_engine():
    """`MjxRunner.rollout` (what the walk's tuning and the physics benchmark run in MJX) over half a second of the
    straight walk: the torso's path within the 3 cm of the test above, no fall, the poses in order."""
    from nao_plan.envs.nao import mjx_engine, walk

    runner, params = mjx_engine.MjxRunner(), walk.default_params()
    commands = np.tile(np.asarray(soccer.primitive_command("straight")[:3]), (25, 1))
    rollout = jax.jit(runner.rollout)(params, commands)
    c = c_engine.run_walk(commands, params)
    assert rollout.base.shape == (25, 3) and rollout.ball.shape == (25, 2)
    assert math.isnan(c.fell_at) and math.isinf(float(rollout.fell_at))
    assert np.abs(np.asarray(rollout.base)[:, :2] - c.base[:, :2]).max() <= 0.03
    assert np.asarray(rollout.base)[-1, 0] > 0.05  # it walked


def test_a_kick_in_mjx_kicks_like_the_c_engine(env, batched):
    """The kick action from standing, with the left foot for a ball on the left and the right foot for
    one on the right, in MJX and in the C engine: the kick begins at once, ends (a kick still asked for
    then begins the next one), and the ball travels as far and in the same direction in both engines.
    Measured with the shipped parameters: 2.46 m in both in the 2.1 s simulated, up to 1.3 cm apart
    sideways. The bound, 5 % of the C engine's travel, leaves room for the foot's impact on the ball,
    which amplifies the engines' small differences in arithmetic and solver convergence."""
    reset, step = batched
    state = reset(jax.random.split(jax.random.PRNGKey(2), BATCH))
    spots = jnp.stack([kick.ball_spot(env.walk_params, env.kick_params, jnp.array(left)) for left in (True, False)])
    state = jax.vmap(env.place_ball)(state, spots)
    action = jnp.tile(soccer.primitive_command("kick"), (BATCH, 1))
    ticks = round((kick.duration(env.kick_params) + 0.3) / constants.CONTROL_DT)
    kicking, balls = [], []
    for _ in range(ticks):
        state = step(state, action)
        kicking.append(np.asarray(state.info["motion"].kicking))
        balls.append(np.asarray(jax.vmap(env.ball_xy)(state.pipeline_state)))
    kicking, balls = np.array(kicking), np.array(balls)
    assert kicking[0].all() and kicking[ticks // 2].all()
    assert (~kicking).any(axis=0).all()  # the kick ended
    assert bool(jnp.all(state.done == 0))
    for member, left in enumerate((True, False)):
        c = c_engine.run_kick(left, seconds=ticks * constants.CONTROL_DT, params=env.kick_params,
                              walk_params=env.walk_params)
        mjx_travel = balls[-1, member] - np.asarray(spots[member])
        c_travel = c.ball[-1] - c.ball[0]
        assert np.linalg.norm(mjx_travel - c_travel) <= 0.05 * np.linalg.norm(c_travel), (left, mjx_travel, c_travel)
        assert mjx_travel[0] > 1.0


def test_brax_training_wrappers_keep_their_state_and_reset_episodes():
    """The wrapper every Brax user applies before `ppo` or `sac` (episode, vmap, auto-reset) on the registered goal
    variant: reset and step under jit, no NaN, the wrappers' own keys kept, an episode truncated and begun again."""
    from brax import envs
    from brax.envs.wrappers import training

    env = envs.get_environment("nao_soccer_goal", ball_range=FAR_BALL)
    assert isinstance(env, soccer.NaoSoccerGoal) and isinstance(envs.get_environment("nao_soccer"), soccer.NaoSoccer)
    wrapped = training.wrap(env, episode_length=3)
    reset, step = jax.jit(wrapped.reset), jax.jit(wrapped.step)
    state = reset(jax.random.split(jax.random.PRNGKey(3), 4))
    assert state.obs.shape == (4, soccer.OBSERVATION_SIZE + 2)  # the target, in the robot frame, too
    actions = jnp.tile(soccer.primitive_command("straight"), (4, 1))
    for tick in range(4):
        state = step(state, actions)
        assert bool(jnp.all(jnp.isfinite(state.obs))) and bool(jnp.all(jnp.isfinite(state.reward)))
        assert {"steps", "truncation", "first_obs", "motion", "gyro", "time"} <= set(state.info)
        assert {"ball_distance", "target_distance"} <= set(state.metrics)
        if tick == 2:  # the third step ends the episode ...
            assert np.all(np.asarray(state.info["truncation"]) == 1) and np.all(np.asarray(state.done) == 1)
    np.testing.assert_array_equal(np.asarray(state.info["steps"]), 1)  # ... and the fourth is the next one's first
    with pytest.raises(ValueError, match="target: must be"):
        soccer.NaoSoccer(target=(30.0, 0.0))


@pytest.mark.slow
def test_ppo_trains_on_the_wrapped_environment(monkeypatch):
    """`brax.training.agents.ppo` on the goal variant for a few thousand environment steps on the CPU: it completes
    and reports finite metrics.  Brax 0.14's PPO still calls `jax.device_put_replicated`, which JAX 0.10 removed
    (google/brax#671, open): the test puts the migration guide's replacement (`soccer.device_put_replicated`) back
    where it is missing."""
    from brax import envs
    from brax.training.agents.ppo import train as ppo

    if not hasattr(jax, "device_put_replicated"):
        monkeypatch.setattr(jax, "device_put_replicated", soccer.device_put_replicated, raising=False)

    metrics = []
    ppo.train(environment=envs.get_environment("nao_soccer_goal"), num_timesteps=2048, episode_length=64,
              num_envs=8, batch_size=8, num_minibatches=2, unroll_length=16, num_updates_per_batch=1,
              num_evals=2, num_eval_envs=8, seed=0, progress_fn=lambda steps, m: metrics.append(m))
    assert metrics and all(np.isfinite(float(v)) for m in metrics for v in m.values() if np.ndim(v) == 0)
