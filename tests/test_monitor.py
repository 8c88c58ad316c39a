"""The monitor (the paper's Fig. 5 and 6): each re-plan trigger and each outcome of `execute`, driven in physics.

Most runs execute a hand-made plan whose predictions are wrong in exactly one way, so that one trigger must fire
and no other can; `Monitor.max_seconds` ends a run right after the step that matters. The drift predicate itself
is tested at its thresholds without physics. The C engine runs a second of walking in a few tens of milliseconds;
a re-plan uses the execution's planner, compiled once for the session (`execute.calibrated_planner`).
"""

import dataclasses
import math
import types

import numpy as np
import pytest

import nao_plan
from nao_plan import Scenario
from nao_plan.effects import PRIMITIVES
from nao_plan.envs import Monitor, execute
from nao_plan.envs.nao import execute as execute_module
from nao_plan.envs.nao import model as nao_model
from nao_plan.planner import Plan, Step
from nao_plan.scenario import as_batch

UNKNOWN = {"HaBall": False, "BallDir": False, "BallTarg": False}


def handmade(scenario: Scenario, steps) -> Plan:
    """A plan of (action, predicted pose, predicted ball) steps, as if a planner had made it."""
    made = tuple(Step(a, PRIMITIVES[a].duration, tuple(map(float, pose)), tuple(map(float, ball)), dict(UNKNOWN))
                 for a, pose, ball in steps)
    return Plan(status="planned", found=True, actions=tuple(s.action for s in made),
                durations=tuple(s.duration for s in made), steps=made, start=scenario.robot, depth=len(made),
                duration=sum(s.duration for s in made), success_probability=1.0, nodes_expanded=0, nodes_generated=0)


FAR = Scenario(robot=(-3.0, 0.0, 0.0), ball=(0.0, 0.0), target=(4.5, 0.0))


def stay(scenario: Scenario, action: str) -> Plan:
    """`action` predicted to leave the robot where it stands, then the kick."""
    return handmade(scenario, [(action, scenario.robot, scenario.ball), ("kick", scenario.robot, scenario.target)])


# -- the drift predicate at its thresholds ----------------------------------------------------------------------

def _world(torso, ball):
    return types.SimpleNamespace(torso=lambda: torso, ball=np.asarray(ball, float))


def _step(pose, ball):
    return Step("straight", 1.0, pose, ball, dict(UNKNOWN))


@pytest.mark.parametrize("torso,ball,expected", [
    ((0.0, 0.0, 0.0), (1.0, 0.0), None),
    ((0.0, 0.0, 0.0), (1.0, 0.16), "the ball lay 0.16 m"),
    ((0.0, 0.0, 0.0), (1.0, 0.14), None),
    ((0.0, 0.31, 0.0), (1.0, 0.0), "the robot stood 0.31 m"),
    ((0.29, 0.0, 0.0), (1.0, 0.0), None),
    ((0.0, 0.0, 0.31), (1.0, 0.0), "the robot faced 0.31 rad"),
    ((0.0, 0.0, -0.31), (1.0, 0.0), "the robot faced 0.31 rad"),
    ((0.0, 0.0, 0.29), (1.0, 0.0), None),
])
def test_drift_fires_past_each_threshold_and_not_before(torso, ball, expected):
    reason = execute_module._drift(Monitor(), _step((0.0, 0.0, 0.0), (1.0, 0.0)), _world(torso, ball))
    assert (reason is None) if expected is None else reason.startswith(expected), reason


def test_headings_are_compared_on_the_circle():
    """3.1 rad and -3.1 rad are 0.08 rad apart, not 6.2."""
    monitor = Monitor()
    assert execute_module._drift(monitor, _step((0.0, 0.0, -3.1), (1.0, 0.0)), _world((0.0, 0.0, 3.1), (1.0, 0.0))) is None
    turned = execute_module._drift(monitor, _step((0.0, 0.0, 2.9), (1.0, 0.0)), _world((0.0, 0.0, -2.9), (1.0, 0.0)))
    assert turned.startswith("the robot faced 0.48 rad"), turned


# -- each trigger in physics --------------------------------------------------------------------------------------

def test_position_drift_replans():
    """The plan says the straight walk leaves the robot where it stood; it walks on, so the position check fires
    (the heading stays put, so the heading check cannot)."""
    run = execute(FAR, stay(FAR, "straight"), monitor=Monitor(max_seconds=1.0))
    assert run.reasons and run.reasons[0].startswith("the robot stood"), run.reasons
    assert run.outcome == "gave_up" and run.replans == 0


def test_heading_drift_replans():
    """The plan says the turn does not turn; the robot turns in place (moving little), so the heading check fires."""
    run = execute(FAR, stay(FAR, "turn_left"), monitor=Monitor(max_seconds=1.0))
    assert run.reasons and run.reasons[0].startswith("the robot faced"), run.reasons
    assert run.outcome == "gave_up"


def test_approach_timeout_replans():
    """The plan kicks a ball 3 m away at once: the approach (at most 0.3 m/s) cannot reach it in 4 s."""
    run = execute(FAR, handmade(FAR, [("kick", FAR.robot, FAR.target)]), monitor=Monitor(max_seconds=4.0))
    assert run.reasons and run.reasons[0].startswith("the kick had not begun 4.0 s"), run.reasons
    assert run.outcome == "gave_up" and not run.kicked_to_target
    assert run.time[-1] == pytest.approx(4.0, abs=0.03)


def test_time_runs_out():
    """`max_seconds`: no re-plan once the physics has run that long (here the first step's re-plan)."""
    run = execute(FAR, stay(FAR, "straight"), monitor=Monitor(max_seconds=1.0))
    assert run.outcome == "gave_up" and run.replans == 0 and len(run.plans) == 1
    longer = execute(FAR, stay(FAR, "straight"), monitor=Monitor(max_seconds=1.5, max_replans=1))
    assert longer.replans == 1  # with time left it re-plans


def test_max_seconds_stops_a_primitive_on_time():
    """A primitive longer than the time left is cut on the tick the time runs out: the physics never runs longer."""
    long_walk = handmade(FAR, [("straight", FAR.robot, FAR.ball), ("kick", FAR.robot, FAR.target)])
    long_walk = dataclasses.replace(long_walk, steps=(dataclasses.replace(long_walk.steps[0], duration=30.0),
                                                      long_walk.steps[1]))
    run = execute(FAR, long_walk, monitor=Monitor(max_seconds=0.5))
    assert run.outcome == "gave_up" and run.time[-1] == pytest.approx(0.5, abs=1e-6)
    assert run.reasons[-1].startswith("the physics ran the monitor's max_seconds")


def test_a_push_shoves_the_robot():
    """`push`: an impulse on the torso at its time; the robot is knocked sideways and walks on."""
    plan = stay(FAR, "straight")
    calm = execute(FAR, plan, monitor=Monitor(max_seconds=1.0))
    pushed = execute(FAR, plan, monitor=Monitor(max_seconds=1.0), push=(0.3, (0.0, 1.0)))
    knocked = pushed.base[:, 1] - calm.base[:, 1]
    assert knocked[14:25].max() > 0.005 and abs(knocked[-1]) > 0.02 and pushed.outcome == "gave_up"
    np.testing.assert_array_equal(pushed.base[:14], calm.base[:14])  # nothing before the push


def test_a_robot_that_leaves_the_field_ends_the_run():
    """A walk out over the line ends the run on the tick the torso crosses it, with its own outcome and reason."""
    edge = Scenario(robot=(10.2, 0.0, 0.0), ball=(8.0, 0.0), target=(4.5, 0.0))
    long_walk = dataclasses.replace(stay(edge, "straight"), steps=(dataclasses.replace(
        stay(edge, "straight").steps[0], duration=30.0), stay(edge, "straight").steps[1]))
    run = execute(edge, long_walk)
    assert run.outcome == "left_field" and run.reasons[-1].startswith("the robot left the field at (11.5")
    assert abs(run.base[-1, 0]) <= 10.5 + execute_module.OFF_FIELD and run.time[-1] < 5.0


def test_a_physics_state_gone_unstable_ends_the_run():
    """MuJoCo resets a state it finds unstable and carries on; the run ends there instead, saying so."""
    scene = nao_model.load_model()
    scene.opt.gravity[:] = (0.0, 0.0, -1e10)
    run = execute(FAR, stay(FAR, "straight"), scene=scene)
    assert run.outcome == "diverged" and "unstable" in run.reasons[-1] and len(run.time) == 0


def test_bad_arguments_are_refused_before_planning():
    planner = execute_module.calibrated_planner()
    batch = as_batch([FAR, FAR])
    for kwargs, field in [(dict(scenario=batch), "scenario: execute runs one scenario"),
                          (dict(scenario=FAR, plan="straight"), "plan: must be None or a Plan"),
                          (dict(scenario=FAR, move_ball=(0.5, (math.nan, 0.0))), "move_ball: the point"),
                          (dict(scenario=FAR, move_ball=(0.5, (30.0, 0.0))), "move_ball: the point"),
                          (dict(scenario=FAR, move_ball=(-1.0, (0.0, 0.0))), "move_ball: the time"),
                          (dict(scenario=FAR, move_ball=0.5), "move_ball: must be None or"),
                          (dict(scenario=FAR, push=(-1.0, (0.0, 0.0))), "push: the time"),
                          (dict(scenario=FAR, push=(0.5, (20.0, 0.0))), "push: the impulse"),
                          (dict(scenario=FAR, push=(0.5, (math.nan, 0.0))), "push: the impulse"),
                          (dict(scenario=FAR, push=0.5), "push: must be None or")]:
        with pytest.raises(ValueError, match=field):
            execute(planner=planner, **kwargs)
    strange = dataclasses.replace(nao_plan.analytic_effects(("straight", "kick")), names=("stroll", "kick"))
    with pytest.raises(ValueError, match="planner.effects: primitive: unknown name"):
        execute(FAR, planner=nao_plan.Planner(strange, nao_plan.PlannerConfig(actions=None)))


def test_replans_run_out():
    """`max_replans`: every step drifts past 1 cm, so each plan is cut after its first step; one re-plan is allowed,
    the second is not."""
    run = execute(FAR, monitor=Monitor(position_drift=0.01, max_replans=1))
    assert run.outcome == "gave_up" and run.replans == 1 and len(run.reasons) == 2, run.reasons
    assert all(r.startswith("the robot stood") for r in run.reasons)


def test_a_replan_that_finds_nothing_ends_the_run():
    """Far from the ball, facing away: after the first step's drift the planner has no plan within its depth."""
    lost = Scenario(robot=(-9.0, 0.0, 3.0), ball=(0.0, 0.0), target=(4.5, 0.0))
    run = execute(lost, stay(lost, "straight"))
    assert run.outcome == "no_plan" and run.replans == 1 and not run.plans[-1].found
    assert run.reasons[0].startswith("the robot stood")


def test_a_fall_ends_the_run():
    """Servos at 2 % of their stiffness cannot hold the robot up."""
    weak = nao_model.load_model()
    weak.actuator_gainprm[:, 0] *= 0.02
    weak.actuator_biasprm[:, 1:3] *= 0.02
    run = execute(FAR, stay(FAR, "straight"), scene=weak)
    assert run.outcome == "fell" and not run.kicked_to_target and run.replans == 0
    assert run.time[-1] < 1.0


def test_a_kick_that_misses():
    """The robot faces +x with the ball at its feet, the target 9.75 m ahead, beyond the kick's reach (about 6 m):
    the ball rests short of it, and the run ends when the ball rests."""
    aside = Scenario(robot=(0.0, 0.0, 0.0), ball=(0.25, 0.0), target=(10.0, 0.0))
    run = execute(aside, handmade(aside, [("kick", aside.robot, aside.target)]))
    assert run.outcome == "missed" and not run.kicked_to_target and math.isfinite(run.time_to_kick)
    assert run.ball[-1, 0] > 3.0 and np.min(np.linalg.norm(run.ball - aside.target, axis=1)) > 1.0
    assert np.linalg.norm(run.ball[-1] - run.ball[-2]) / 0.02 < 0.01  # at rest


def test_a_kick_that_scores():
    """The same kick, the target ahead: scored as soon as the ball's path comes within the target's radius."""
    ahead = Scenario(robot=(0.0, 0.0, 0.0), ball=(0.25, 0.0), target=(4.25, 0.0))
    run = execute(ahead, handmade(ahead, [("kick", ahead.robot, ahead.target)]))
    assert run.outcome == "scored" and run.kicked_to_target and run.replans == 0
    assert np.linalg.norm(run.ball[-1] - ahead.target) <= 1.0 < np.linalg.norm(run.ball[-2] - ahead.target)
