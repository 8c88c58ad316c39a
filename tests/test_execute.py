"""Plans executed in full physics (MuJoCo's C engine) with the monitor."""

import math

import numpy as np
import pytest

from nao_plan import Reference, Scenario
from nao_plan.envs import Monitor, execute, replay, replay_batch
from nao_plan.envs.nao.execute import _blocked, calibrated_planner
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


class _Measured:
    """What the monitor reads of the world: the torso's pose and the ball."""

    def __init__(self, pose, ball):
        self.pose, self.ball = tuple(pose), np.asarray(ball, float)

    def torso(self):
        return self.pose


def test_the_monitor_sees_the_next_walk_run_into_the_ball():
    """The plan's next walk taken in the planner's model from the world as measured: clear where the world is as
    predicted, blocked where the ball lies on its way (nearer than the planner's ball clearance)."""
    planner = calibrated_planner()
    plan = planner.plan(BEHIND_THE_BALL)
    model = Reference(planner.effects, planner.schema, planner.config.tolerances, planner.options.turn_towards)
    first, following = plan.steps[0], plan.steps[1]
    assert following.action != "kick"  # a walk after the first
    assert _blocked(model, BEHIND_THE_BALL, _Measured(first.pose, first.ball), first.action, following.action) is None
    on_the_way = following.pose[:2]  # the ball where the next walk takes the robot
    reason = _blocked(model, BEHIND_THE_BALL, _Measured(first.pose, on_the_way), first.action, following.action)
    assert reason is not None and following.action in reason
    with pytest.raises(ValueError, match="monitor.clearance"):
        Monitor(clearance="yes")


def test_no_plan_is_an_outcome_not_an_error():
    run = execute(Scenario(robot=(-9.0, 0.0, 3.0), ball=(0.0, 0.0), target=(4.5, 0.0)))
    assert run.outcome == "no_plan" and not run.kicked_to_target and math.isnan(run.time_to_kick)
    assert len(run.time) == 0


def test_bad_input_is_refused_before_anything_runs():
    with pytest.raises(ValueError, match="monitor.position_drift"):
        Monitor(position_drift=0.0)
    with pytest.raises(ValueError, match="ball"):
        execute(Scenario(robot=(0.0, 0.0, 0.0), ball=(30.0, 0.0), target=(4.5, 0.0)))


def test_a_batch_of_plans_replays_as_each_plan_alone():
    """`replay_batch` (every robot's step k rolled out together, the C engine's batch) against `replay` (one plan,
    the C engine's simulation), on plans from several starts and a scenario without one: the same outcomes, steps
    and poses."""
    scenarios = [BEHIND_THE_BALL, Scenario(robot=(-0.9, -0.7, 0.6), ball=(0.2, 0.1), target=(4.0, 1.5)),
                 Scenario(robot=(0.8, 0.5, 2.5), ball=(0.0, 0.0), target=(-4.0, 0.0)),
                 Scenario(robot=(-9.0, 0.0, 3.0), ball=(0.0, 0.0), target=(4.5, 0.0))]
    plans = calibrated_planner().plan(scenarios)
    assert plans.found[:3].all() and not plans.found[3]
    together = replay_batch(scenarios, plans)
    assert together.outcome[3] == "no_plan" and together.steps[3] == 0 and math.isnan(together.time_to_kick[3])
    for i in range(3):
        alone = replay(scenarios[i], plans[i])
        n = len(alone.poses)
        assert (together.outcome[i], together.steps[i]) == (alone.outcome, n), i
        assert together.kicked_to_target[i] == alone.kicked_to_target
        np.testing.assert_allclose(together.poses[i, :n, :2], alone.poses[:, :2], atol=0.02)
        np.testing.assert_allclose(together.balls[i, :n], alone.balls, atol=0.05)
        if alone.outcome in ("scored", "missed"):  # the kick's end, as `execute` counts it
            assert 0 < together.time_to_kick[i] <= plans.duration[i] + 5.0
    with pytest.raises(ValueError, match="plans"):
        replay_batch(scenarios[:2], plans)
    with pytest.raises(ValueError, match="engine"):
        replay_batch(scenarios, plans, engine="gpu")


@pytest.mark.slow
def test_a_batch_of_plans_replays_in_mjx_as_in_the_c_engine():
    """The open-loop batch in MJX (what a sweep's `physics_check = "mjx"` runs on an accelerator: each robot's whole
    plan on the device) against the C engine's step by step: the same outcomes and steps, the walks' poses within
    centimetres.  MJX's float32 contacts part the paths (4 cm after two 1 s straights in a run on this project's
    CPU, 2026-12-22, where another compiled MJX program gave 1.4 cm), and a kick's foot follows the ball's side,
    so a kick's approach and the robot's pose after it may differ more (0.4 m and 2 s in that run) while its outcome
    holds.  The MJX replay took 2 minutes there, compiles included (the step-by-step one 6)."""
    scenarios = [BEHIND_THE_BALL, Scenario(robot=(-0.9, -0.7, 0.6), ball=(0.2, 0.1), target=(4.0, 1.5)),
                 Scenario(robot=(-9.0, 0.0, 3.0), ball=(0.0, 0.0), target=(4.5, 0.0))]
    plans = calibrated_planner().plan(scenarios)
    by_c, by_mjx = replay_batch(scenarios, plans, "c"), replay_batch(scenarios, plans, "mjx")
    assert by_mjx.outcome.tolist() == by_c.outcome.tolist() and by_mjx.steps.tolist() == by_c.steps.tolist()
    assert by_mjx.kicked_to_target.tolist() == by_c.kicked_to_target.tolist()
    assert (np.isnan(by_mjx.time_to_kick) == np.isnan(by_c.time_to_kick)).all()
    walked = (plans.actions >= 0) & (np.arange(plans.actions.shape[1]) < plans.depth[:, None] - 1)
    walked &= ~np.isnan(by_c.poses[..., 0])
    assert walked.any()
    assert np.abs(by_mjx.poses[..., :2] - by_c.poses[..., :2])[walked].max() <= 0.15
