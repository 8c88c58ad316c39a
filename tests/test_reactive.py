"""The reactive baseline (`nao_plan.envs.nao.reactive`): its geometry, its actions, and runs in the C engine."""

import math

import numpy as np
import pytest

from nao_plan import Scenario
from nao_plan.envs.nao import motion, reactive

PARAMS = reactive.ReactiveParams()
BALL, TARGET = np.array([0.0, 0.0]), np.array([4.0, 0.0])


def test_the_waypoint_is_behind_the_ball_or_round_it_on_the_robots_side():
    behind, line = reactive.waypoint(PARAMS, BALL, TARGET, np.array([-1.5, 0.2]))
    np.testing.assert_allclose(behind, [-PARAMS.behind, 0.0], atol=1e-6)
    np.testing.assert_allclose(line, [1.0, 0.0], atol=1e-6)
    for side in (+1, -1):  # in front of the ball, left or right of the line: round it on that side
        orbit, _ = reactive.waypoint(PARAMS, BALL, TARGET, np.array([1.0, side * 0.3]))
        assert math.isclose(float(np.linalg.norm(orbit - BALL)), PARAMS.clearance, rel_tol=1e-5)
        assert np.sign(orbit[1]) == side
        # orbit_step further round towards the point behind the ball than the robot is
        robot_angle = math.atan2(0.3, 1.0)
        assert math.isclose(math.atan2(abs(orbit[1]), orbit[0]), robot_angle + PARAMS.orbit_step, abs_tol=1e-5)


def test_actions_walk_within_the_primitives_speeds_and_kick_from_the_zone():
    far = np.asarray(reactive.action(PARAMS, (-3.0, 1.0, 2.0), BALL, TARGET, False))
    assert far[3] == 0 and 0 <= far[0] <= PARAMS.forward and abs(far[2]) <= PARAMS.turn + 1e-6
    assert far[2] < 0  # facing away to the left of the point: it turns right
    ready = np.asarray(reactive.action(PARAMS, (-0.25, 0.02, 0.1), BALL, TARGET, False))
    assert ready[3] == motion.KICK_BALL_SIDE
    askew = np.asarray(reactive.action(PARAMS, (-0.25, 0.02, 0.6), BALL, TARGET, False))  # beyond kick_heading
    assert askew[3] == 0
    # A kick under way stays asked for while the ball is near, though the zone's test fails meanwhile.
    held = np.asarray(reactive.action(PARAMS, (-0.12, 0.02, 0.6), BALL, TARGET, True))
    assert held[3] == motion.KICK_BALL_SIDE


def test_bad_params_are_refused_naming_the_field():
    with pytest.raises(ValueError, match="params.forward: must be a finite number > 0"):
        reactive.ReactiveParams(forward=-1.0)
    with pytest.raises(ValueError, match=r"params.behind: must lie in the kick zone"):
        reactive.ReactiveParams(behind=0.5)
    with pytest.raises(ValueError, match="max_seconds"):
        reactive.run(Scenario(robot=(-1, 0, 0), ball=(0, 0), target=(4, 0)), max_seconds=math.inf)
    with pytest.raises(ValueError, match="ball"):
        reactive.run(Scenario(robot=(-1, 0, 0), ball=(30, 0), target=(4, 0)))


@pytest.mark.parametrize("robot", [(-1.2, -0.6, 0.5), (1.0, 0.3, 3.0)], ids=["behind", "in_front"])
def test_it_walks_round_the_ball_and_scores_in_physics(robot):
    """From behind the ball, and from in front of it (round it without touching the ball), the kick scores."""
    run = reactive.run(Scenario(robot=robot, ball=tuple(BALL), target=tuple(TARGET)))
    assert run.outcome == "scored" and run.kicked_to_target and run.replans == 0 and not run.plans
    kick_began = int(round(run.time_to_kick / 0.02)) - 150  # well before the kick's end: still approaching
    assert np.linalg.norm(run.ball[:max(kick_began, 1)] - BALL, axis=1).max() < 0.05
    assert 2.0 < run.time_to_kick < 20.0
