"""The search tree built from physics (`nao_plan.envs.nao.physics_search`): small cases, behaviour not figures.

A robot one straight walk and a kick from scoring is planned in physics, the plan replayed in the C engine and
executed with the monitor; the two rollout engines give the same successors; no rollout beats the bound's premises;
a robot that falls, or a walk that pushes the ball, gives no successor; bad input is refused before anything runs.
"""

import dataclasses
import math

import numpy as np
import pytest

from nao_plan import Scenario, analytic_effects
from nao_plan.envs import execute, replay
from nao_plan.envs.nao import model as nao_model, physics_search, rollouts
from nao_plan.envs.nao.physics_planner import PHYSICS_CONFIG, PhysicsPlanner

ONE_STEP = Scenario(robot=(-0.75, 0.0, 0.0), ball=(0.0, 0.0), target=(4.5, 0.0))  # straight, then kick
SMALL = dataclasses.replace(PHYSICS_CONFIG, depth=2, capacity=8)


@pytest.fixture(scope="module")
def planner():
    return PhysicsPlanner(SMALL)


@pytest.fixture(scope="module")
def one_step_plan(planner):
    return planner.plan(ONE_STEP)


def test_a_straight_walk_and_a_kick_are_planned_in_physics(one_step_plan):
    plan = one_step_plan
    assert plan.status == "planned" and plan.actions == ("straight", "kick"), plan
    # The prediction is physics: the straight walk covers what the robot walks in a second from standing (about
    # 0.35 m, where the analytic table says 0.6), and the kick's ball ends within the target's radius.
    walked = math.hypot(plan.steps[0].pose[0] - ONE_STEP.robot[0], plan.steps[0].pose[1] - ONE_STEP.robot[1])
    assert 0.25 < walked < 0.5, walked
    assert math.dist(plan.steps[-1].ball, ONE_STEP.target) <= SMALL.tolerances.target_radius
    assert plan.steps[-1].propositions["BallTarg"] and plan.falls == 0
    assert plan.duration > 1.0 + 1.5  # the kick's approach and swing take their time in physics


def test_the_plan_replays_in_the_c_engine_as_predicted(one_step_plan):
    """Open loop, the plan's primitives in order from the same start: the robot ends each step where the search
    said, and the ball reaches the target."""
    replayed = replay(ONE_STEP, one_step_plan)
    assert replayed.outcome == "scored" and replayed.kicked_to_target
    predicted = np.array([s.pose for s in one_step_plan.steps])
    np.testing.assert_allclose(replayed.poses[:, :2], predicted[:, :2], atol=0.03)
    np.testing.assert_allclose(np.remainder(replayed.poses[:, 2] - predicted[:, 2] + np.pi, 2 * np.pi) - np.pi, 0,
                               atol=0.03)


def test_the_plan_names_the_foot_its_kick_was_rolled_out_with(one_step_plan):
    """The ball lies on the robot's axis, where the ball's side of a kick flips with millimetres: the plan names the
    foot its rollout kicked with, and only with that foot does the replay turn as predicted (the feet turn the robot
    about 0.3 rad apart)."""
    walk_step, kick_step = one_step_plan.steps
    assert walk_step.foot is None and kick_step.foot in ("left", "right"), one_step_plan.steps
    other = dataclasses.replace(kick_step, foot="right" if kick_step.foot == "left" else "left")
    swapped = replay(ONE_STEP, dataclasses.replace(one_step_plan, steps=(walk_step, other)))
    turned = abs(math.remainder(swapped.poses[-1, 2] - kick_step.pose[2], 2 * math.pi))
    assert turned > 0.15, turned


def test_execute_plans_and_replans_in_physics(monkeypatch, planner):
    """`execute(..., model="physics")`: the plan comes from the physics planner; the monitor's re-plan too, from the
    robot's physical state as it is (here a ball moved during the walk)."""
    from nao_plan.envs.nao import execute as execute_module

    monkeypatch.setattr(execute_module, "physics_planner", lambda: planner)
    run = execute(ONE_STEP, model="physics", move_ball=(0.5, (0.1, 0.15)))
    assert run.replans >= 1 and run.reasons[0].startswith("the ball lay"), run.reasons
    assert all(p.falls == 0 for p in run.plans) and run.plans[1].steps[-1].action == "kick"
    assert run.outcome == "scored", (run.outcome, run.reasons)
    with pytest.raises(ValueError, match="model: must be one of"):
        execute(ONE_STEP, model="analytic")


def test_both_rollout_engines_give_the_same_successors():
    """MJX and the C engine, from the same walking states: within the MJX-vs-C tolerance of test_soccer_env."""
    c, mjx = rollouts.CEngine(), rollouts.MjxEngine()
    start = c.standing(np.array([[0.0, 0.0, 0.0], [1.0, -1.0, 2.0]]), np.array([[4.0, 4.0], [-3.0, 3.0]]))
    names = ["straight", "turn_left"]
    by_c = physics_search.roll_walks(c, start, names)
    by_mjx = physics_search.roll_walks(mjx, start, names)
    assert by_c.done.all() and by_mjx.done.all()
    np.testing.assert_allclose(by_mjx.torso[:, :2], by_c.torso[:, :2], atol=0.04)
    np.testing.assert_allclose(np.remainder(by_mjx.torso[:, 2] - by_c.torso[:, 2] + np.pi, 2 * np.pi) - np.pi, 0,
                               atol=0.15)
    np.testing.assert_allclose(by_mjx.path, by_c.path, atol=0.04)
    c.close()


def test_no_rollout_beats_the_bound(planner):
    """The bound's premises hold for what the rollouts do: every walking primitive, after each of three
    predecessors (as in a plan), moves and turns within its reach (the calibrated mean and REACH_SIGMAS standard
    deviations)."""
    engine = planner.engine
    walking = [n for n, k in zip(planner.effects.names, planner.effects.kinds) if k != "kick"]
    leads = ("straight", "turn_left", "curve_right_0.5")
    pairs = [(lead, name) for lead in leads for name in walking]
    start = engine.standing(np.zeros((len(pairs), 3)), np.full((len(pairs), 2), 5.0))
    led = physics_search.roll_walks(engine, start, [lead for lead, _ in pairs])
    rolled = physics_search.roll_walks(engine, led.robots, [name for _, name in pairs])
    assert rolled.done.all()
    c, s = np.cos(led.torso[:, 2]), np.sin(led.torso[:, 2])
    dx, dy = rolled.torso[:, 0] - led.torso[:, 0], rolled.torso[:, 1] - led.torso[:, 1]
    turn = np.remainder(rolled.torso[:, 2] - led.torso[:, 2] + np.pi, 2 * np.pi) - np.pi
    chord = np.arctan2(-s * dx + c * dy, c * dx + s * dy)
    for i, (lead, name) in enumerate(pairs):
        w = walking.index(name)
        assert np.hypot(dx[i], dy[i]) <= planner.reach.step[w], (lead, name)
        assert planner.reach.turn[w, 0] <= turn[i] <= planner.reach.turn[w, 1], (lead, name, turn[i])
        low, high = planner.reach.chord[w]
        assert low <= chord[i] <= high or low <= chord[i] + 2 * np.pi <= high or low <= chord[i] - 2 * np.pi <= high, (
            lead, name, chord[i])


def test_a_robot_that_falls_gives_no_successor_and_is_counted():
    weak = nao_model.load_model()
    weak.actuator_gainprm[:, 0] *= 0.02
    weak.actuator_biasprm[:, 1:3] *= 0.02
    falling = PhysicsPlanner(dataclasses.replace(SMALL, depth=1, actions=("straight", "turn_left", "kick")),
                             engine=rollouts.CEngine(weak, threads=1))
    plan = falling.plan(Scenario(robot=(-0.75, 0.0, 0.0), ball=(0.0, 0.0), target=(4.5, 0.0)))
    assert not plan.found and plan.falls == 2  # both walks fell; the kick was not applicable


def test_a_walk_that_pushes_the_ball_gives_no_successor(planner):
    """Walking into the ball pushes it, and so does a kick's approach that overruns it: no successor.  Turning
    beside it, or walking while a ball rolls freely elsewhere, is no push."""
    engine = planner.engine
    start = engine.standing(np.array([[-0.25, 0.0, 0.0], [-0.25, 0.0, 0.0], [0.0, 0.0, 0.0]]),
                            np.array([[0.0, 0.0], [0.0, 0.0], [3.0, 3.0]]))
    start.physics[2, 1 + engine.model.nq + engine.addresses.ball_qvel] = 1.0  # rolling along +x at 1 m/s
    rolled = physics_search.roll_walks(engine, start, ["straight", "turn_left", "straight"])
    assert rolled.pushed.tolist() == [True, False, False] and rolled.done.tolist() == [False, True, True]
    assert rolled.ball[0, 0] > 0.02 and rolled.ball[2, 0] > 3.3  # the pushed ball and the rolling one moved
    # After a straight walk the gait carries the robot on: from 0.25 m behind the ball the kick's approach pushes
    # it (that kick is not done, though it would go on to score), from 0.35 m it stops at the kick spot and kicks.
    walked = physics_search.roll_walks(engine, engine.standing(np.array([[-0.6, 0.0, 0.0], [-0.7, 0.0, 0.0]]),
                                                               np.zeros((2, 2))), ["straight", "straight"])
    kicked = physics_search.roll_kicks(engine, walked.robots, np.array([[4.5, 0.0], [4.5, 0.0]]), 1.0, False)
    assert not walked.pushed.any() and kicked.pushed.tolist() == [True, False], (walked.torso, kicked.ball)
    assert kicked.done.tolist() == [False, True]


def test_bad_input_is_refused_before_anything_runs():
    with pytest.raises(ValueError, match=r"pool: must be 0 \(none shared\), None or >= capacity \(8\)"):
        PhysicsPlanner(dataclasses.replace(SMALL, pool=2))
    with pytest.raises(ValueError, match=r"widen_to: must be None or <= capacity \(8\) for the physics planner"):
        PhysicsPlanner(dataclasses.replace(SMALL, widen_to=32))
    with pytest.raises(ValueError, match=r"probe: must be 0 \(none\), or at or above the capacity \(8\), for the physics"):
        PhysicsPlanner(dataclasses.replace(SMALL, probe=4))
    with pytest.raises(ValueError, match="engine: must be"):
        PhysicsPlanner(SMALL, engine="warp")
    moonwalk = dataclasses.replace(analytic_effects(("straight", "kick")), names=("moonwalk", "kick"))
    with pytest.raises(ValueError, match="actions: primitive: unknown name"):
        PhysicsPlanner(dataclasses.replace(SMALL, actions=None), effects=moonwalk)


_SPREAD = """
import jax, numpy as np
jax.config.update("jax_num_cpu_devices", 2)
from nao_plan.envs.nao import motion, rollouts
both = rollouts.MjxEngine(devices=jax.devices()[:2])
one = rollouts.MjxEngine(devices=jax.devices()[:1])
start = both.standing(np.array([[0.0, 0.0, 0.0], [1.0, -1.0, 2.0], [0.0, 1.0, 1.0]]), np.full((3, 2), 5.0))
actions = np.stack([motion.primitive_action(n) for n in ("straight", "turn_left", "side_left")])
a, trace_a = both.run(start, actions, 5)
b, trace_b = one.run(start, actions, 5)
np.testing.assert_allclose(a.physics, b.physics, atol=1e-6)
np.testing.assert_allclose(trace_a.torso, trace_b.torso, atol=1e-6)
print("same")
"""


@pytest.mark.slow
def test_mjx_rollouts_spread_over_two_devices_are_those_of_one():
    """Each device rolls out its share of the robots (two JAX CPU devices in a fresh process)."""
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", _SPREAD], capture_output=True, text=True, timeout=1200)
    assert done.returncode == 0 and done.stdout.strip().endswith("same"), done.stderr[-2000:]


def test_the_two_way_reading_rolls_out_only_the_turns_towards_each_nodes_side(planner):
    """With the paper set read two-way, a layer rolls out no curve or turn away from its node's side (the rule would
    mask it): from a robot facing past the ball, four rollouts fewer than the same search with every turn allowed."""
    config = dataclasses.replace(SMALL, actions="paper", depth=1)
    two_way = PhysicsPlanner(config, engine=planner.engine)
    every_turn = PhysicsPlanner(config, engine=planner.engine)
    every_turn.options = dataclasses.replace(every_turn.options, turn_towards=False)
    assert two_way.options.turn_towards and len(two_way.effects.names) == 10
    facing_past = Scenario(robot=(-0.75, 0.0, math.pi / 2), ball=(0.0, 0.0), target=(4.5, 0.0))
    rollouts_made = []
    for searcher in (two_way, every_turn):
        costs = []
        searcher.plan(facing_past, progress=costs.append)
        rollouts_made.append(costs[0].rollouts)
    assert rollouts_made[0] == rollouts_made[1] - 4 > 0, rollouts_made  # one of each of the four mirrored pairs
