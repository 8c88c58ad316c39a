"""The walk engine: its contract as a JAX function, and the primitives walked in MuJoCo's C engine.

Behaviour, not exact figures: every walking primitive for 10 s without a fall, the speed's sign and
magnitude, the curve's radius, a push survived. The C engine runs 10 s of walking in a fraction of a
second, so these are fast tests; the MJX comparison lives in test_soccer_env.py.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nao_plan.effects import PRIMITIVES
from nao_plan.envs.nao import c_engine, constants, model as nao_model, walk

PARAMS = walk.default_params()
TICKS = round(10.0 / constants.CONTROL_DT)


@pytest.fixture(scope="module")
def mj_model():
    return nao_model.load_model()


def _command(name):
    spec = PRIMITIVES[name]
    return np.array([spec.forward, spec.lateral, spec.turn], np.float32)


def _walk(mj_model, command, ticks=TICKS, **kwargs):
    return c_engine.run_walk(np.tile(command, (ticks, 1)), PARAMS, mj_model, **kwargs)


def test_shipped_params_are_tuned_and_valid():
    assert walk.PARAMS_FILE.exists()
    walk.check(PARAMS)
    with pytest.raises(ValueError, match="step_period"):
        walk.check(PARAMS._replace(step_period=0.01))


def test_control_is_a_pure_vmappable_function():
    """Batched over robots and over parameter sets; targets change at most at the joint speed limit."""
    robots = 3
    params = jax.tree.map(lambda v: jnp.full(robots, v, jnp.float32), PARAMS)
    params = params._replace(step_period=jnp.array([0.2, 0.24, 0.3], jnp.float32))
    state = jax.vmap(walk.init)(params)
    commands = jnp.array([[0.6, 0.0, 0.0], [0.0, 0.0, 1.0], [-0.2, 0.1, -0.5]], jnp.float32)
    control = jax.jit(jax.vmap(walk.control))
    previous = state.targets
    for _ in range(40):
        state, targets = control(params, state, commands, jnp.zeros((robots, 3)))
        assert targets.shape == (robots, 12) and bool(jnp.all(jnp.isfinite(targets)))
        step = float(jnp.max(jnp.abs(targets - previous)))
        assert step <= constants.MAX_JOINT_SPEED * constants.CONTROL_DT + 1e-5
        previous = targets
    # Different step periods reach different phases: the batch members are independent.
    assert len(set(np.round(np.asarray(state.phase), 4))) == robots


def test_feet_move_continuously_when_the_command_jumps():
    """A command change takes effect at a foot exchange, where each foot starts from where it was."""
    state = walk.init(PARAMS)
    control = jax.jit(walk.control)
    commands = [np.array([0.6, 0.0, 0.0])] * 30 + [np.array([-0.2, 0.2, -1.5])] * 30 + [np.zeros(3)] * 30
    feet = []
    for command in commands:
        state, _ = control(PARAMS, state, command, jnp.zeros(3))
        feet.append(np.concatenate([o for o, _ in walk._feet(PARAMS, state)]))
    jumps = np.abs(np.diff(np.array(feet), axis=0)).max()
    # The fastest a foot moves in one tick is a whole step in its swing.
    largest_step = PARAMS.max_forward * PARAMS.step_period
    assert jumps < largest_step * 0.6, jumps


def test_steps_stay_inside_the_limits():
    """Commands beyond the limits are scaled into the diamond of the limits, and the feet toe in only."""
    state = walk.init(PARAMS)
    control = jax.jit(walk.control)
    for _ in range(60):
        state, _ = control(PARAMS, state, np.array([5.0, 5.0, 5.0]), jnp.zeros(3))
        left, right = walk._feet(PARAMS, state)
        assert float(left[0][2]) <= 1e-6 and float(right[0][2]) >= -1e-6  # yaws: toes inwards
    limits = np.array([PARAMS.max_forward, PARAMS.max_side, PARAMS.max_turn]) * PARAMS.step_period
    assert float(np.sum(np.abs(np.asarray(state.step)) / limits)) <= 1.0 + 1e-5


WALKS = ["straight", "backward", "side_left", "side_right", "turn_left", "turn_right", "curve_left_0.5",
         "curve_left_1.0", "curve_left_1.5", "curve_right_0.5", "curve_right_1.0", "curve_right_1.5"]


@pytest.mark.parametrize("name", WALKS)
def test_every_primitive_walks_ten_seconds(mj_model, name):
    """No fall in 10 s; the speed has the command's sign and is within 12 % of it, the curve's radius within 8 %
    (the shipped parameters, measured in the C engine: speeds 1-9 % off, the side steps the most; radii 0-5 %; the
    calibration writes these effects into the planner's tables)."""
    command = _command(name)
    trajectory = _walk(mj_model, command)
    assert math.isnan(trajectory.fell_at), f"{name} fell at {trajectory.fell_at} s"
    # Speeds from the last 8 s, in the robot's frame at each tick, averaged (the first 2 s accelerate).
    measured = c_engine.mean_twist(trajectory.base[-401:])
    forward, left, turn = measured
    for axis, (want, got) in enumerate(zip(command, measured)):
        if abs(want) > 1e-6:
            assert np.sign(got) == np.sign(want) and abs(got - want) <= 0.12 * abs(want), (name, measured)
        else:
            # No motion asked along this axis: little of it (measured: at most 0.016 m/s and 0.021 rad/s).
            assert abs(got) <= (0.03 if axis < 2 else 0.05), (name, measured)
    if name.startswith("curve"):
        radius = math.hypot(forward, left) / abs(turn)
        want = float(name.rsplit("_", 1)[1])
        assert abs(radius - want) <= 0.08 * want, (name, radius)


@pytest.mark.parametrize("yaw_rate", [0.0, 0.1])
def test_asked_to_stand_it_stops_at_a_foot_exchange_and_walks_on_as_from_standing(yaw_rate):
    """A zero command after walking: the walk slows, stops stepping at a foot exchange with the feet in their places,
    and stands in `init`'s state (the feet on the floor, the targets those of the stance) until a command comes; the
    walk that follows is the one from standing, tick by tick.  So too while the gyro reads the torso yawing
    (`yaw_rate` rad/s): the heading's correction would otherwise keep the feet turning, and the robot stepping."""
    control = jax.jit(walk.control)
    straight, still = _command("straight"), np.zeros(3, np.float32)
    state = walk.init(PARAMS)
    for _ in range(40):
        state, _ = control(PARAMS, state, straight, jnp.zeros(3))
    assert not bool(walk.standing(state))
    stood_at = None
    for tick in range(100):
        state, targets = control(PARAMS, state, still, jnp.array([0.0, 0.0, yaw_rate]))
        if stood_at is None and bool(walk.standing(state)):
            stood_at = tick
        assert stood_at is None or bool(walk.standing(state)), tick  # once standing, it stays
    # It slows over `accel_steps` steps, then takes one zero step back to the stance.
    assert stood_at is not None and stood_at * constants.CONTROL_DT <= (PARAMS.accel_steps + 2) * PARAMS.step_period
    fresh = walk.init(PARAMS)
    np.testing.assert_allclose(np.asarray(targets), np.asarray(fresh.targets), atol=1e-6)
    for _ in range(30):
        state, after_stop = control(PARAMS, state, straight, jnp.zeros(3))
        fresh, after_init = control(PARAMS, fresh, straight, jnp.zeros(3))
        np.testing.assert_allclose(np.asarray(after_stop), np.asarray(after_init), atol=1e-6)


def test_standing_it_survives_a_push_and_keeps_its_feet_down(mj_model):
    """A zero command from the start: the robot stands (no foot lifts, the torso stays where it was) and takes a
    1 N s shove from any side."""
    trajectory = _walk(mj_model, np.zeros(3), ticks=100)
    assert math.isnan(trajectory.fell_at)
    assert np.abs(trajectory.base[-1] - trajectory.base[0]).max() < 0.01, trajectory.base[-1] - trajectory.base[0]
    for angle in np.linspace(0, 2 * np.pi, 4, endpoint=False):
        impulse = 1.0 * np.array([np.cos(angle), np.sin(angle), 0.0])
        trajectory = _walk(mj_model, np.zeros(3), ticks=250, push=(2.0, impulse))
        assert math.isnan(trajectory.fell_at), (angle, trajectory.fell_at)


def test_a_fall_is_detected(mj_model):
    """A hard shove topples the robot, and the trajectory says when."""
    trajectory = _walk(mj_model, np.zeros(3), ticks=150, push=(1.0, np.array([0.0, 8.0, 0.0])))
    assert 1.0 < trajectory.fell_at < 3.0


@pytest.mark.parametrize("command", [(0.0, 0.0, 5.0), (0.0, 0.0, -5.0), (0.0, 5.0, 0.0), (5.0, 0.0, 5.0),
                                     (-5.0, 0.0, 0.0)])
def test_the_feet_never_meet(mj_model, command):
    """The scene has no feet-feet contact pair (MJX's costliest collision): at the engine's limits of turning,
    side steps, curves and backward steps the foot boxes stay apart. Measured: 1.6 mm at the turning limits
    (the toed-in feet pass close), more than 1 cm otherwise; so a foot through the other foot would go
    unnoticed only beyond what the engine commands."""
    import mujoco

    data = nao_model.standing_data(mj_model)
    legs = nao_model.actuator_index(mj_model, constants.LEFT_LEG + constants.RIGHT_LEG)
    gyro = mj_model.sensor_adr[mj_model.sensor("gyro").id]
    left, right = mj_model.geom("l_foot").id, mj_model.geom("r_foot").id
    control = jax.jit(walk.control)
    state, gap = walk.init(PARAMS), np.inf
    for _ in range(round(4.0 / constants.CONTROL_DT)):
        state, targets = control(PARAMS, state, jnp.asarray(command, jnp.float32), data.sensordata[gyro:gyro + 3])
        data.ctrl[legs] = np.asarray(targets)
        for _ in range(round(constants.CONTROL_DT / mj_model.opt.timestep)):
            mujoco.mj_step(mj_model, data)
        gap = min(gap, mujoco.mj_geomDistance(mj_model, data, left, right, 0.2, None))
    assert gap > 0.0, gap
