"""The motion controller: the approach to the kick spot, the walk-to-kick handover, and the kick primitive
in MuJoCo's C engine from balls across the planner's kick zone."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nao_plan.envs.nao import c_engine, constants, kick, motion, walk
from nao_plan.propositions import Tolerances

WALK = walk.default_params()
KICK = kick.default_params()
KICK_ASKED = 1.6  # s, the kick is asked for this long (enough to reach the spot from anywhere in the zone)


def test_approach_command_walks_towards_the_spot_and_stops_on_it():
    spot = kick.ball_spot(WALK, KICK, jnp.array(True))
    ahead_left = np.asarray(motion.approach_command(WALK, KICK, spot + jnp.array([0.1, 0.05]), jnp.array(True)))
    assert ahead_left[0] > 0 and ahead_left[1] > 0 and ahead_left[2] == 0
    behind_right = np.asarray(motion.approach_command(WALK, KICK, spot + jnp.array([-0.1, -0.05]), jnp.array(True)))
    assert behind_right[0] < 0 and behind_right[1] < 0
    assert np.all(np.asarray(motion.approach_command(WALK, KICK, spot + 0.005, jnp.array(True))) == 0)
    far = np.asarray(motion.approach_command(WALK, KICK, spot + jnp.array([3.0, -3.0]), jnp.array(True)))
    assert far[0] == pytest.approx(motion.APPROACH_LIMITS[0]) and far[1] == pytest.approx(-motion.APPROACH_LIMITS[2])


def test_control_vmaps_over_robots():
    states = jax.vmap(lambda _: motion.init(WALK))(jnp.arange(3))
    actions = jnp.array([[0.6, 0, 0, 0], [0, 0, 0, 1], [0, 0, 1, 0]], jnp.float32)
    balls = jnp.array([[1.0, 0.0], [0.16, 0.07], [0.3, -0.1]])
    step = jax.jit(jax.vmap(motion.control, in_axes=(None, None, 0, 0, 0, 0)))
    states, targets = step(WALK, KICK, states, actions, balls, jnp.zeros((3, 3)))
    assert targets.shape == (3, 12) and bool(jnp.all(jnp.isfinite(targets)))
    # Only the robot asked to kick with the ball on its spot kicks, at once, with its left foot.
    assert np.asarray(states.kicking).tolist() == [False, True, False]
    assert bool(states.kick_left[1])


def test_a_kick_that_names_its_foot_kicks_with_it_wherever_the_ball_lies():
    states = jax.vmap(lambda _: motion.init(WALK))(jnp.arange(3))
    actions = jnp.stack([jnp.asarray(motion.primitive_action("kick", foot)) for foot in ("right", "left", None)])
    balls = jnp.array([[0.16, 0.07], [0.16, -0.07], [0.16, -0.07]])  # the first two on the other foot's side
    step = jax.jit(jax.vmap(motion.control, in_axes=(None, None, 0, 0, 0, 0)))
    states, _ = step(WALK, KICK, states, actions, balls, jnp.zeros((3, 3)))
    assert np.asarray(states.kick_left).tolist() == [False, True, False]
    # The named feet walk to their spots; the ball already lies at the right foot's spot for the third robot.
    assert np.asarray(states.approaching).tolist() == [True, True, False] and bool(states.kicking[2])
    with pytest.raises(ValueError, match="foot: must be None, or one of"):
        motion.primitive_action("straight", "left")
    with pytest.raises(ValueError, match="foot: must be None, or one of"):
        motion.primitive_action("kick", "both")


def _kick_from(ball, asked=KICK_ASKED, seconds=8.0, then=(0.0, 0.0, 0.0, 0.0)):
    ticks, asked_ticks = round(seconds / constants.CONTROL_DT), round(asked / constants.CONTROL_DT)
    actions = np.tile(np.array(then, np.float32), (ticks, 1))
    actions[:asked_ticks] = (0, 0, 0, 1)
    return c_engine.run_actions(actions, ball, WALK, KICK)


TOL = Tolerances()


@pytest.mark.parametrize("ball", [(0.25, 0.0), (TOL.kick_far, 0.1), (0.15, -TOL.kick_half_width), (0.3, 0.12)])
def test_kick_primitive_kicks_a_ball_from_the_kick_zone(ball):
    """Anywhere in the planner's kick zone (`propositions.Tolerances`) the robot walks to the kick spot of
    the foot on the ball's side and kicks the ball >= 3 m within 10 degrees of its heading."""
    run, kicking = _kick_from(ball)
    assert math.isnan(run.fell_at)
    began = run.time[np.argmax(kicking)]
    assert kicking.any() and began <= KICK_ASKED, began
    assert not kicking[-1]  # one kick, and it ended
    start = np.argmax(kicking)
    heading = run.base[start, 2]
    travel = run.ball[-1] - run.ball[start]
    along = math.cos(heading) * travel[0] + math.sin(heading) * travel[1]
    across = -math.sin(heading) * travel[0] + math.cos(heading) * travel[1]
    assert along >= 3.0, (ball, travel)
    assert abs(math.degrees(math.atan2(across, along))) <= 10.0, (ball, travel)


def test_taking_the_kick_back_before_it_begins_walks_on():
    run, kicking = _kick_from((0.4, 0.0), asked=0.1, seconds=2.0, then=(0.6, 0.0, 0.0, 0.0))
    assert not kicking.any() and math.isnan(run.fell_at)
    assert run.base[-1, 0] > 0.5  # it walked on, straight through where the ball was
