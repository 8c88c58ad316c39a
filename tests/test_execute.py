"""Plans executed in full physics (MuJoCo's C engine) with the monitor."""

import math

import numpy as np
import pytest

from nao_plan import Scenario
from nao_plan.envs import Monitor, execute
from nao_plan.envs.nao import c_engine, walk

BEHIND_THE_BALL = Scenario(robot=(-1.2, 0.1, 0.0), ball=(0.0, 0.0), target=(4.5, 0.0))


def test_the_simulation_starts_the_robot_at_the_scenario_pose():
    sim = c_engine.Simulation(walk.init(walk.default_params()).targets, pose=(1.0, -2.0, 2.5), ball=(3.0, 1.0))
    x, y, yaw = sim.torso()
    assert (x, y) == pytest.approx((1.0, -2.0), abs=1e-9) and yaw == pytest.approx(2.5, abs=1e-9)
    np.testing.assert_allclose(sim.ball, (3.0, 1.0))
    assert not sim.fallen()


def test_a_plan_walks_up_to_the_ball_and_scores():
    run = execute(BEHIND_THE_BALL)
    plan = run.plans[0]
    assert plan.actions[-1] == "kick" and plan.status == "planned"
    assert run.outcome == "scored" and run.kicked_to_target
    # The plan's predictions held: no re-plan, and the physics took about the time planned.
    assert run.replans == 0, run.reasons
    assert abs(run.time_to_kick - plan.duration) < 0.25 * plan.duration
    np.testing.assert_allclose(run.base[0, :2], BEHIND_THE_BALL.robot[:2], atol=0.05)
    assert np.min(np.linalg.norm(run.ball - BEHIND_THE_BALL.target, axis=1)) <= 1.0
    assert len(run.time) == len(run.base) == len(run.ball)


def test_the_monitor_replans_when_the_ball_is_moved():
    """Someone puts the ball 0.5 m to the side after 1 s: the monitor sees it, the robot re-plans and scores."""
    run = execute(BEHIND_THE_BALL, move_ball=(1.0, (0.3, 0.4)))
    assert run.replans >= 1 and run.reasons[0].startswith("the ball lay"), run.reasons
    assert len(run.plans) == run.replans + 1
    assert run.plans[1].actions != run.plans[0].actions
    assert run.outcome == "scored" and run.kicked_to_target, (run.outcome, run.reasons)


def test_no_plan_is_an_outcome_not_an_error():
    run = execute(Scenario(robot=(-9.0, 0.0, 3.0), ball=(0.0, 0.0), target=(4.5, 0.0)))
    assert run.outcome == "no_plan" and not run.kicked_to_target and math.isnan(run.time_to_kick)
    assert len(run.time) == 0


def test_bad_input_is_refused_before_anything_runs():
    with pytest.raises(ValueError, match="monitor.position_drift"):
        Monitor(position_drift=0.0)
    with pytest.raises(ValueError, match="ball"):
        execute(Scenario(robot=(0.0, 0.0, 0.0), ball=(30.0, 0.0), target=(4.5, 0.0)))
