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
KICK_ASKED = motion.APPROACH_SECONDS  # s, the kick is asked for this long (a plan's step asks as long)


LEFT = jnp.array(True)
AIMED_LEFT = -motion.KICK_DEFLECTION  # the aim at which a left-foot kick needs no turn


def test_approach_command_walks_towards_the_spot_and_stops_on_it():
    spot = kick.ball_spot(WALK, KICK, LEFT)
    command = lambda ball, aim=AIMED_LEFT: np.asarray(motion.approach_command(WALK, KICK, ball, aim, LEFT))
    ahead_left = command(spot + jnp.array([0.1, 0.05]))
    assert ahead_left[0] > 0 and ahead_left[1] > 0 and ahead_left[2] == 0
    behind_right = command(spot + jnp.array([-0.1, -0.05]))
    assert behind_right[0] < 0 and behind_right[1] < 0
    assert np.all(command(spot + 0.005) == 0)
    far = command(spot + jnp.array([3.0, -3.0]))
    assert far[0] == pytest.approx(motion.APPROACH_LIMITS[0]) and far[1] == pytest.approx(-motion.APPROACH_LIMITS[2])


def test_approach_turns_towards_the_aim_circling_the_ball():
    spot = kick.ball_spot(WALK, KICK, LEFT)
    left_of_heading = np.asarray(motion.approach_command(WALK, KICK, spot, AIMED_LEFT + 0.3, LEFT))
    # It turns left, and steps right so that the ball ahead stays where it is (circling it).
    assert left_of_heading[2] == pytest.approx(motion.APPROACH_TURN) and left_of_heading[1] < 0
    right_of_heading = np.asarray(motion.approach_command(WALK, KICK, spot, AIMED_LEFT - 0.1, LEFT))
    assert -motion.APPROACH_TURN < right_of_heading[2] < 0 and right_of_heading[1] > 0
    # Within half the tolerance no turn; the right foot's kick deflects the other way.
    assert np.all(np.asarray(motion.approach_command(WALK, KICK, spot, AIMED_LEFT + 0.01, LEFT)) == 0)
    right = np.asarray(motion.approach_command(WALK, KICK, kick.ball_spot(WALK, KICK, ~LEFT), AIMED_LEFT, ~LEFT))
    assert right[2] < 0
    # Aimed at nothing: no turn.
    assert np.all(np.asarray(motion.approach_command(WALK, KICK, spot, motion.NO_AIM, LEFT)) == 0)


def test_aim_is_the_ball_to_target_direction_from_the_heading():
    torso = np.array([[1.0, 1.0, 0.5], [0.0, 0.0, 3.0]])
    balls, targets = np.array([[2.0, 1.0], [1.0, 0.0]]), np.array([[2.0, 3.0], [-1.0, -0.1]])
    aims = np.asarray(motion.aim(torso, balls, targets))
    expected = [math.pi / 2 - 0.5, math.remainder(math.atan2(-0.1, -2.0) - 3.0, 2 * math.pi)]
    np.testing.assert_allclose(aims, expected, atol=1e-6)
    assert np.all(np.abs(aims) <= math.pi)


def test_control_vmaps_over_robots():
    states = jax.vmap(lambda _: motion.init(WALK))(jnp.arange(3))
    actions = jnp.array([[0.6, 0, 0, 0], [0, 0, 0, 1], [0, 0, 1, 0]], jnp.float32)
    balls = jnp.array([[1.0, 0.0], [0.16, 0.07], [0.3, -0.1]])
    step = jax.jit(jax.vmap(motion.control, in_axes=(None, None, 0, 0, 0, 0, 0)))
    states, targets = step(WALK, KICK, states, actions, balls, jnp.full(3, AIMED_LEFT), jnp.zeros((3, 3)))
    assert targets.shape == (3, 12) and bool(jnp.all(jnp.isfinite(targets)))
    # Only the robot asked to kick with the ball on its spot, aimed, kicks, at once, with its left foot.
    assert np.asarray(states.kicking).tolist() == [False, True, False]
    assert bool(states.kick_left[1])
    # Not aimed: it turns first.
    states = jax.vmap(lambda _: motion.init(WALK))(jnp.arange(3))
    states, _ = step(WALK, KICK, states, actions, balls, jnp.full(3, AIMED_LEFT + 0.2), jnp.zeros((3, 3)))
    assert not bool(states.kicking[1]) and bool(states.approaching[1])


def test_a_kick_that_names_its_foot_kicks_with_it_wherever_the_ball_lies():
    states = jax.vmap(lambda _: motion.init(WALK))(jnp.arange(3))
    actions = jnp.stack([jnp.asarray(motion.primitive_action("kick", foot)) for foot in ("right", "left", None)])
    balls = jnp.array([[0.16, 0.07], [0.16, -0.07], [0.16, -0.07]])  # the first two on the other foot's side
    step = jax.jit(jax.vmap(motion.control, in_axes=(None, None, 0, 0, 0, 0, 0)))
    aims = jnp.array([motion.KICK_DEFLECTION, AIMED_LEFT, motion.NO_AIM])  # each foot's straight kick, or none
    states, _ = step(WALK, KICK, states, actions, balls, aims, jnp.zeros((3, 3)))
    assert np.asarray(states.kick_left).tolist() == [False, True, False]
    # The named feet walk to their spots; the ball already lies at the right foot's spot for the third robot.
    assert np.asarray(states.approaching).tolist() == [True, True, False] and bool(states.kicking[2])
    with pytest.raises(ValueError, match="foot: must be None, or one of"):
        motion.primitive_action("straight", "left")
    with pytest.raises(ValueError, match="foot: must be None, or one of"):
        motion.primitive_action("kick", "both")


def _kick_from(ball, asked=KICK_ASKED, seconds=9.0, then=(0.0, 0.0, 0.0, 0.0), target=None):
    ticks, asked_ticks = round(seconds / constants.CONTROL_DT), round(asked / constants.CONTROL_DT)
    actions = np.tile(np.array(then, np.float32), (ticks, 1))
    actions[:asked_ticks] = (0, 0, 0, 1)
    return c_engine.run_actions(actions, ball, WALK, KICK, target=target)


TOL = Tolerances()


@pytest.mark.parametrize("ball, aim", [((0.25, 0.0), 0.0), ((TOL.kick_far, 0.1), TOL.heading),
                                       ((0.15, -TOL.kick_half_width), -TOL.heading), ((0.3, 0.12), -0.15)])
def test_kick_primitive_kicks_a_ball_from_the_kick_zone_to_its_target(ball, aim):
    """Anywhere in the planner's kick zone (`propositions.Tolerances`), the target anywhere within BallDir's
    tolerance of the heading, the robot walks to the kick spot of the foot on the ball's side, turning, and kicks
    the ball >= 3 m within 0.1 rad of the line from the ball to the target (measured: 0.00 +- 0.03 rad)."""
    target = (ball[0] + 5 * math.cos(aim), ball[1] + 5 * math.sin(aim))
    run, kicking = _kick_from(ball, target=target)
    assert math.isnan(run.fell_at)
    assert kicking.any() and run.time[np.argmax(kicking)] <= KICK_ASKED
    assert not kicking[-1]  # one kick, and it ended
    start = np.argmax(kicking)
    line = math.atan2(target[1] - run.ball[start, 1], target[0] - run.ball[start, 0])
    travel = run.ball[-1] - run.ball[start]
    assert np.hypot(*travel) >= 3.0, (ball, travel)
    assert abs(math.remainder(math.atan2(travel[1], travel[0]) - line, 2 * math.pi)) <= 0.1, (ball, aim, travel)


@pytest.mark.parametrize("walk_in, ball, aim", [(1.0, (0.8, 0.05), 0.0), (0.0, (0.28, 0.12), 0.2)])
def test_the_approach_stops_once_the_kick_may_begin(walk_in, ball, aim):
    """Asked for after `walk_in` s of the straight walk (the robot arriving at speed), or from standing with the ball
    at the kick zone's far corner, the kick begins within 1.4 s and sends the ball on its way.  Measured 1.00 s and
    1.10 s; 2.26 s and 1.64 s while the approach's deadbands were tighter than the torso's sway and the walk's heading
    correction kept it stepping (before 2026-12-24)."""
    ticks, walked = round(7.0 / constants.CONTROL_DT), round(walk_in / constants.CONTROL_DT)
    actions = np.zeros((ticks, 4), np.float32)
    actions[:walked] = motion.primitive_action("straight")
    actions[walked:walked + round(KICK_ASKED / constants.CONTROL_DT)] = (0, 0, 0, 1)
    target = (ball[0] + 5 * math.cos(aim), ball[1] + 5 * math.sin(aim))
    run, kicking = c_engine.run_actions(actions, ball, WALK, KICK, target=target)
    assert math.isnan(run.fell_at) and kicking.any()
    start = int(np.argmax(kicking))
    assert run.time[start] - walk_in <= 1.4, run.time[start] - walk_in
    assert np.hypot(*(run.ball[-1] - run.ball[start])) >= 3.0


def test_taking_the_kick_back_before_it_begins_walks_on():
    run, kicking = _kick_from((0.4, 0.0), asked=0.1, seconds=2.0, then=(0.6, 0.0, 0.0, 0.0))
    assert not kicking.any() and math.isnan(run.fell_at)
    assert run.base[-1, 0] > 0.5  # it walked on, straight through where the ball was
