"""The kick: its keyframes (continuity with the walk, the joint speed limit, mirror symmetry), its
parameters' checks, and kicks in MuJoCo's C engine with either foot."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nao_plan.envs.nao import c_engine, constants, kick, walk

WALK = walk.default_params()
KICK = kick.default_params()
DT = constants.CONTROL_DT
control = jax.jit(kick.control)


def _targets(left: bool, seconds: float):
    state, rows = kick.init(WALK), []
    for _ in range(round(seconds / DT)):
        state, targets = control(KICK, WALK, state, jnp.array(left), jnp.zeros(3))
        rows.append(np.asarray(targets))
    return np.array(rows)


def test_kick_begins_and_ends_in_the_walk_stance():
    rows = _targets(True, kick.duration(KICK) + 0.5)
    stance = np.asarray(walk.init(WALK).targets)
    speed = constants.MAX_JOINT_SPEED * DT
    assert np.all(np.abs(np.diff(rows, axis=0)) <= speed + 1e-6)  # never faster than the servos
    assert np.abs(rows[0] - stance).max() < 0.02  # the first tick barely moves from the walk's stance
    assert np.abs(rows[-1] - stance).max() < 1e-4  # and the kick ends in it
    assert np.abs(rows - stance).max() > 0.3  # in between, it does move the legs


def test_the_swing_runs_at_the_joint_speed_limit():
    rows = _targets(True, kick.duration(KICK))
    steps = np.abs(np.diff(rows, axis=0)).max(axis=1)
    assert steps.max() >= constants.MAX_JOINT_SPEED * DT - 1e-6


def test_a_right_kick_mirrors_a_left_kick():
    left, right = _targets(True, kick.duration(KICK)), _targets(False, kick.duration(KICK))
    # Mirroring y flips the signs of the roll joints (hip roll, ankle roll); the pitch joints and the hip
    # yaw-pitch (which toes in either foot for negative angles) keep theirs.
    mirror = np.array([1, -1, 1, 1, 1, -1])
    np.testing.assert_allclose(right[:, 6:], left[:, :6] * mirror, atol=1e-5)
    np.testing.assert_allclose(right[:, :6], left[:, 6:] * mirror, atol=1e-5)


def test_kick_vmaps_over_robots_with_different_feet():
    states = jax.vmap(lambda _: kick.init(WALK))(jnp.arange(2))
    feet = jnp.array([True, False])
    _, targets = jax.jit(jax.vmap(kick.control, in_axes=(None, None, 0, 0, 0)))(KICK, WALK, states, feet,
                                                                                  jnp.zeros((2, 3)))
    assert targets.shape == (2, 12) and bool(jnp.all(jnp.isfinite(targets)))


def test_ball_spot_is_in_front_of_the_kicking_foot():
    for left, sign in ((True, 1.0), (False, -1.0)):
        x, y = np.asarray(kick.ball_spot(WALK, KICK, jnp.array(left)))
        assert y == pytest.approx(sign * WALK.foot_width / 2)
        assert x > constants.FOOT_FRONT + constants.BALL_RADIUS + constants.HIP_OFFSET[0] + WALK.foot_forward


def test_bad_kick_params_name_the_field():
    with pytest.raises(ValueError, match="reach"):
        kick.check(KICK._replace(reach=0.5))
    with pytest.raises(ValueError, match="swing_time"):
        kick.check(KICK._replace(swing_time=float("nan")))
    with pytest.raises(ValueError, match="shift"):
        kick.check(KICK._replace(shift=-0.01))


@pytest.mark.parametrize("left", [True, False])
def test_kick_sends_the_ball_metres_along_the_heading(left):
    """The issue's target: >= 3 m within 10 degrees of the heading, the robot standing. The ball rolls
    on after 8 s (it decelerates by about 0.32 m/s^2 on the scene's rolling friction), so the travel
    measured here is less than where it comes to rest."""
    run = c_engine.run_kick(left, seconds=8.0)
    travel = run.ball[-1] - run.ball[0]
    assert math.isnan(run.fell_at)
    assert travel[0] >= 3.0, travel
    assert abs(math.degrees(math.atan2(travel[1], travel[0]))) <= 10.0, travel
    assert np.abs(run.base[-1, :2] - run.base[0, :2]).max() < 0.05  # it kicked, it did not walk


def test_the_tuned_parameters_ship_with_the_package():
    assert kick.PARAMS_FILE.exists() and walk.PARAMS_FILE.exists()
    assert KICK != kick.KickParams() and WALK != walk.WalkParams()
    assert kick.load_params(kick.PARAMS_FILE) == KICK
