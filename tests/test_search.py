"""The vectorised search against the plain recursive reference (`nao_plan.Reference`) on random scenarios, for
both schemas, both action sets and both tables, and on tiny tasks: start is goal, unsolvable within the depth, the
depth cap, capacity overflow, obstacles."""

import collections
import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import nao_plan
from nao_plan import PlannerConfig, Reference, Scenario
from nao_plan.planner import probe_and_pool
from nao_plan.envs.nao.execute import EXECUTION_CONFIG
from nao_plan.layered import Problem
from conftest import BATCH, ORACLE_DEPTH, exact_planner, kick_ready, near_ball_scenarios, near_kick_scenarios


def behind_ball_scenarios(seed: int, n: int) -> nao_plan.ScenarioBatch:
    """Robots roughly behind the ball on the kick line: Table I taken literally plans only such scenarios."""
    rng = np.random.default_rng(seed)
    ball = rng.uniform([-2, -0.5], [2, 0.5], (n, 2))
    direction = rng.uniform(-np.pi, np.pi, n)
    target = ball + rng.uniform(2, 6, (n, 1)) * np.stack([np.cos(direction), np.sin(direction)], 1)
    back = rng.uniform(0.1, 2.5, (n, 1)) * np.stack([np.cos(direction), np.sin(direction)], 1)
    robot_xy = ball - back + rng.normal(0, 0.25, (n, 2))
    heading = direction + rng.normal(0, 0.6, n)
    return nao_plan.ScenarioBatch(np.column_stack([robot_xy, heading]), ball, target, np.zeros((n, 0, 3)))


@pytest.mark.parametrize("schema,scenarios", [("relaxed", near_ball_scenarios(11, 2 * BATCH)),
                                              ("paper", behind_ball_scenarios(12, 2 * BATCH))])
def test_vectorised_search_agrees_with_the_recursive_reference(schema, scenarios):
    """Same optimal depth, best duration and plan as the paper's Fig. 2 search, on random scenarios."""
    _assert_agrees(exact_planner(schema), scenarios, ORACLE_DEPTH, min_each=10)


@pytest.mark.parametrize("actions,table,tolerances,depth,previous", [
    ("paper", "calibrated", nao_plan.Tolerances(), ORACLE_DEPTH, None),
    ("full", "analytic", nao_plan.Tolerances(), 3, None),
    ("full", "calibrated", EXECUTION_CONFIG.tolerances, 3, None),
    ("full", "calibrated", EXECUTION_CONFIG.tolerances, 3, "curve_left_0.5")],
    ids=["paper-calibrated", "full-analytic", "full-calibrated-execution", "full-calibrated-walking"])
def test_other_action_sets_and_tables_agree_with_the_reference(actions, table, tolerances, depth, previous):
    """The full set (both turning directions, side and backward steps, half quanta) and the physics-calibrated table
    (turns and steps of every length after every predecessor, a kick with its approach's duration and a direction
    offset), with the execution's tolerances, from standing and from walking a curve: near the kick poses, where
    plans are short enough for the reference."""
    chosen = exact_planner(actions=actions, table=table, tolerances=tolerances, depth=depth)
    _assert_agrees(chosen, near_kick_scenarios(14, BATCH, tolerances), depth, min_each=8, previous=previous)


def test_the_two_way_reading_turns_towards_the_kick_poses_then_the_kick_direction():
    """The paper set's rule (`rules.towards_side`): far from the kick poses towards them, among them towards the kick
    direction; the search applies six of the ten primitives at each node, and agrees with the reference (above)."""
    from nao_plan.layered.rules import towards_side

    tol = nao_plan.Tolerances()
    side = lambda robot, ball=(0.0, 0.0), direction=(1.0, 0.0): int(towards_side(
        robot[0], robot[1], math.cos(robot[2]), math.sin(robot[2]), *ball, *direction, tol))
    assert side((-1.7, -1.11, 0.0)) == 1 and side((-1.7, 1.11, 0.0)) == -1  # the paper's experience 1, and mirrored
    assert side((-tol.kick_centre, 0.0, 0.3)) == -1 and side((-tol.kick_centre, 0.0, -0.3)) == 1  # align
    assert side((2.0, 0.0, 0.0)) == 1  # straight ahead of the ball, facing away: left
    chosen = exact_planner()
    assert chosen.options.turn_towards and chosen.effects.num_actions == 10
    tree = chosen.explore(Scenario(robot=(-1.0, -0.6, 0.0), ball=(0.0, 0.0), target=(7.0, 0.0))).tree
    sides = np.asarray(chosen.model.rules.turn_side)
    children, turned = collections.Counter(), collections.defaultdict(set)
    for d in range(1, tree.action.shape[0]):
        for parent, action, valid in zip(tree.parent[d], tree.action[d], tree.valid[d]):
            if valid:
                children[d, int(parent)] += 1
                turned[d, int(parent)] |= {int(sides[action])} - {0}
    assert children and max(children.values()) <= 6
    assert all(len(s) <= 1 for s in turned.values()) and any(turned.values())  # one way at each node


@pytest.mark.slow
def test_agreement_with_the_reference_at_depth_eight():
    _assert_agrees(exact_planner(depth=8, capacity=8192), near_ball_scenarios(13, 40), 8, min_each=5)


def _assert_agrees(chosen, scenarios, depth: int, min_each: int, previous=None):
    plans = chosen.plan(scenarios, previous=previous)
    reference = Reference(chosen.effects, chosen.schema, chosen.config.tolerances, chosen.options.turn_towards)
    outcomes = {"planned": 0, "no_plan": 0}
    for i in range(len(scenarios)):
        got, want = plans[i], reference.plan(scenarios[i], depth, previous=previous)
        assert got.status != "truncated", i  # the capacity holds every node here: the comparison is exact
        assert got.found == want.found, (i, got, want)
        outcomes[got.status] += 1
        if want.found:
            assert got.depth == want.depth, (i, got.actions, want.actions)
            assert math.isclose(got.duration, want.duration, abs_tol=1e-4), i
            # And the same plan among equally good ones (the tie-break at TIE_SECONDS and TIE_METRES, then the
            # order of the action sequences), although one computes in float32 and the other in float64.
            assert got.actions == want.actions, (i, got.actions, want.actions)
            # The vectorised plan is a plan of the reference model: replaying it in float64 scores.
            states = reference.replay(scenarios[i], got.actions, previous=previous)
            assert states is not None and states[-1].props["BallTarg"], (i, got.actions)
    # Both outcomes occur, so the agreement is not vacuous.
    assert outcomes["planned"] >= min_each and outcomes["no_plan"] >= min_each, outcomes


def test_kick_ready_start_plans_one_kick():
    plan = exact_planner().plan(kick_ready())
    assert plan.status == "planned" and plan.actions == ("kick",) and plan.duration == 1.0
    assert plan.steps[-1].propositions["BallTarg"]


def test_start_is_goal_plans_nothing():
    """The search itself: a ball already in the target is a plan of zero actions (the API refuses such input)."""
    chosen = exact_planner()
    problem = Problem(robot=jnp.zeros((1, 3)), ball=jnp.array([[1.0, 0.0]]), target=jnp.array([[1.2, 0.0]]),
                      obstacles=jnp.zeros((1, 0, 3)))
    result = chosen._tree(chosen.model, problem, pool=chosen.config.capacity)
    assert bool(result.found[0]) and int(result.depth[0]) == 0 and bool(result.exact[0])
    assert (np.asarray(result.actions[0]) == -1).all() and int(result.nodes_expanded[0]) == 0


def test_unsolvable_within_depth_is_a_result():
    far = Scenario(robot=(-9.0, -6.0, 0.0), ball=(8.0, 5.0), target=(10.0, 5.0))
    plan = exact_planner().plan(far)
    assert plan.status == "no_plan" and not plan.found and plan.actions == () and plan.duration == math.inf


def test_depth_cap():
    """Pyperplan's tiny tasks: the plan of the depth limit's length is found; one action less, none."""
    scenario = Scenario(robot=(-2.05, 0.0, 0.0), ball=(0.0, 0.0), target=(5.0, 0.0))
    assert exact_planner(depth=4).plan(scenario).depth == 4  # straight x3 + kick
    assert exact_planner(depth=3).plan(scenario).status == "no_plan"
    with pytest.raises(ValueError, match=r"depth: must be an integer in \[1, 24\]"):
        PlannerConfig(depth=0)


def test_a_problem_limit_keeps_longer_plans_out():
    """`Problem.limit`: a scenario's most actions, below the depth; within it the plan, and no plan is proven."""
    chosen = exact_planner()
    problems = chosen.problems(chosen.check(Scenario(robot=(-2.05, 0.0, 0.0), ball=(0.0, 0.0), target=(5.0, 0.0))))
    # (straight x3 + kick)
    for limit, found in ((3, False), (4, True), (ORACLE_DEPTH, True)):
        limited = dataclasses.replace(problems, limit=np.array([limit], np.int32))
        result = chosen._tree(chosen.model, limited, pool=chosen.config.capacity)
        assert (bool(result.found[0]), bool(result.exact[0])) == (found, True), limit
        assert int(result.depth[0]) == 4 if found else int(result.depth[0]) <= limit


def test_a_problem_limit_seconds_keeps_slower_plans_of_the_limits_length_out():
    """`Problem.limit_seconds`: at `limit` actions a plan only as fast as it (to the tie's resolution), and no plan
    proven where none is; a shorter plan whatever its time."""
    chosen = exact_planner()
    problems = chosen.problems(chosen.check(Scenario(robot=(-2.05, 0.0, 0.0), ball=(0.0, 0.0), target=(5.0, 0.0))))
    search = lambda limit, seconds: chosen._tree(chosen.model, dataclasses.replace(
        problems, limit=np.array([limit], np.int32), limit_seconds=np.array([seconds], np.float32)),
        pool=chosen.config.capacity)
    best = search(ORACLE_DEPTH, np.inf)
    depth = int(best.depth[0])
    seconds = float(best.elapsed[0, depth])
    assert bool(best.found[0]) and depth == 4  # straight x3 + kick
    for limit, most, found in ((depth, seconds, True), (depth, seconds - 0.01, False),
                               (depth + 1, seconds - 0.01, True)):
        result = search(limit, most)
        assert (bool(result.found[0]), bool(result.exact[0])) == (found, True), (limit, most)
        if found:
            np.testing.assert_array_equal(result.actions[0], best.actions[0])
            assert float(result.elapsed[0, depth]) == seconds
    # Random scenarios searched again with their plans' lengths and times: the same plans, fewer nodes.
    scenarios = chosen.problems(chosen.check(near_ball_scenarios(5, BATCH)))
    run = lambda p: jax.device_get(chosen._tree(chosen.model, p, pool=BATCH * chosen.config.capacity))
    free = run(scenarios)
    found = free.found & free.exact
    assert found.sum() >= 10
    known = run(dataclasses.replace(scenarios, limit=np.where(found, free.depth, ORACLE_DEPTH).astype(np.int32),
                                    limit_seconds=np.where(found, free.elapsed[np.arange(BATCH), free.depth],
                                                           np.inf).astype(np.float32)))
    assert known.exact.all()
    for field in ("found", "depth", "actions", "elapsed"):
        np.testing.assert_array_equal(getattr(known, field)[found], getattr(free, field)[found], err_msg=field)
    assert known.nodes_generated[found].sum() < free.nodes_generated[found].sum()


def test_capacity_overflow_is_reported_not_silent():
    scenarios = near_ball_scenarios(31, BATCH)
    small = exact_planner(capacity=2, widen_to=None).plan(scenarios)
    large = exact_planner().plan(scenarios)
    assert (small.status == small.TRUNCATED).any()
    exact = small.status != small.TRUNCATED
    # Where the small search still proves its answer, it is the large search's answer.
    np.testing.assert_array_equal(small.found[exact], large.found[exact])
    np.testing.assert_array_equal(small.depth[exact & large.found], large.depth[exact & large.found])
    # And where it is truncated, the large search has a plan at least as short (a truncated answer is no better).
    cut = ~exact & large.found & small.found
    assert (small.depth[cut] >= large.depth[cut]).all()


def test_a_truncated_answer_is_searched_again_wider_until_proven():
    """`widen_to`: what capacity 2 truncates is searched again with 8, then 32 (`WIDENING` 4); each answer is that
    of the first capacity of the ladder that proves it alone (or of the widest), a single plan's is the batch's, and
    the progress counts each scenario once."""
    scenarios = near_ball_scenarios(31, BATCH)
    ladder = (2, 8, 32)
    alone = {c: exact_planner(capacity=c, widen_to=None).plan(scenarios) for c in ladder}
    widened = exact_planner(capacity=2, widen_to=32)
    assert widened.capacities == ladder
    counted = []
    plans = widened.plan_batch(scenarios, progress=counted.append)
    assert sum(counted) == BATCH
    truncated = lambda p: p.status == p.TRUNCATED
    assert truncated(plans).sum() < truncated(alone[2]).sum()
    settled = np.zeros(BATCH, bool)
    for c in ladder:
        now = ~settled & (~truncated(alone[c]) | (c == ladder[-1]))
        for field in ("status", "depth", "duration", "actions"):
            np.testing.assert_array_equal(getattr(plans, field)[now], getattr(alone[c], field)[now], err_msg=f"{c}")
        settled |= now
    for i in np.flatnonzero(truncated(alone[2]))[:3]:
        one = widened.plan(scenarios[i])
        assert (one.status, one.actions, one.duration) == (plans[i].status, plans[i].actions, plans[i].duration), i
    with pytest.raises(ValueError, match=r"widen_to: must be an integer in \[1, 65536\] \(got 0\)"):
        PlannerConfig(widen_to=0)
    assert exact_planner(capacity=64, widen_to=32, probe=0).capacities == (64,)  # at or above it: not widened


def test_a_time_budget_skips_the_passes_it_leaves_no_time_for():
    """`time_budget`: the first pass always runs, a later one only where the budget leaves time for it: none at 0
    (every answer the first pass's, truncated unless proven), all with an ample budget (the answers without one);
    the progress counts every scenario either way; a bad budget is refused before anything runs."""
    scenarios = near_ball_scenarios(31, BATCH)
    first = exact_planner(capacity=2, widen_to=None).plan(scenarios)
    widened = exact_planner(capacity=2, widen_to=32)
    unbudgeted = widened.plan(scenarios)
    truncated = np.flatnonzero(first.status == first.TRUNCATED)
    assert truncated.size and (unbudgeted.status[truncated] != first.TRUNCATED).any()
    for budget, expected in ((0.0, first), (1e6, unbudgeted)):
        counted = []
        plans = widened.plan_batch(scenarios, progress=counted.append, time_budget=budget)
        assert sum(counted) == BATCH, budget
        for field in ("status", "depth", "duration", "actions"):
            np.testing.assert_array_equal(getattr(plans, field), getattr(expected, field), err_msg=f"{budget} {field}")
    one, alone = widened.plan(scenarios[truncated[0]], time_budget=0), first[truncated[0]]
    assert (one.status, one.actions, one.duration) == ("truncated", alone.actions, alone.duration)
    for bad in (-0.001, float("nan"), "1"):
        with pytest.raises(ValueError, match=r"time_budget: must be a finite number >= 0"):
            widened.plan(scenarios[0], time_budget=bad)


def test_the_probe_changes_no_answer_and_bounds_the_searches_after_it():
    """`probe`: every scenario of a batch is first searched keeping 16 nodes a layer; its plans' lengths limit the
    searches after it.  The answers are those of the planner without it (the tie-break
    too), with fewer nodes."""
    scenarios = near_ball_scenarios(57, BATCH)
    with_probe, without = exact_planner(capacity=256, chunk=16, probe=16), exact_planner(capacity=256, chunk=16,
                                                                                            probe=0)
    assert with_probe.capacities[0] == 16 and without.capacities[0] == 256
    assert [p.probe for p in with_probe.passes(BATCH)][:2] == [True, False]
    # A batch of one call probes too; one plan never (a second call would cost one plan more than its nodes).
    assert with_probe.passes(16)[0].probe and not any(p.probe for p in with_probe.passes(1))
    a, b = with_probe.plan(scenarios), without.plan(scenarios)
    assert (a.status == a.PLANNED).sum() >= 10 and (a.status == a.NO_PLAN).sum() >= 10
    for field in ("status", "found", "depth", "duration", "actions"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    # Each answer's nodes are those of its last search, a subset of the one search without the probe; what the probe
    # left truncated was searched again within its plan's length, with fewer.
    assert (a.nodes_generated <= b.nodes_generated).all() and (a.nodes_generated < b.nodes_generated).any()
    for i in range(0, BATCH, 16):  # a single plan (no probe) is the batch's
        one = with_probe.plan(scenarios[i])
        assert (one.status, one.actions, one.duration) == (a[i].status, a[i].actions, a[i].duration), i
    with pytest.raises(ValueError, match=r"probe: must be an integer in \[0, 65536\] \(got -1\)"):
        PlannerConfig(probe=-1)


def test_the_probe_and_the_pool_default_by_platform():
    """None: a CPU probes with 16 nodes and shares 64 slots, an accelerator neither probes nor shares fewer than 128;
    a value given is kept, and one at or above the capacity is none."""
    resolved = lambda platform, **kw: probe_and_pool(PlannerConfig(**kw), platform)
    assert resolved("cpu") == (16, 64) and resolved("gpu") == (0, 128) and resolved("tpu") == (0, 128)
    assert resolved("gpu", probe=8, pool=32) == (8, 32) and resolved("cpu", probe=0, pool=0) == (0, 0)
    assert resolved("cpu", capacity=64) == (16, 0) and resolved("gpu", capacity=128) == (0, 0)
    planner = exact_planner(capacity=256, chunk=16)  # this process's devices are a CPU's
    assert (planner.probe, planner.pools, planner.capacities[0]) == (16, (64, 256), 16)


def test_obstacles_are_avoided_and_checked_against_the_reference():
    clear = Scenario(robot=(-2.05, 0.0, 0.0), ball=(0.0, 0.0), target=(5.0, 0.0))
    blocked = Scenario(robot=(-2.05, 0.0, 0.0), ball=(0.0, 0.0), target=(5.0, 0.0), obstacles=((-0.9, 0.1, 0.1),))
    chosen = exact_planner(actions="full", depth=7)
    free, around = chosen.plan(clear), chosen.plan(blocked)
    assert free.actions == ("straight", "straight", "straight", "kick")
    assert around.status == "planned" and around.depth > free.depth
    reference = Reference(chosen.effects, chosen.schema, turn_towards=chosen.options.turn_towards)
    assert reference.replay(blocked, free.actions) is None  # the straight line is blocked
    assert reference.replay(blocked, around.actions)[-1].props["BallTarg"]
    # An obstacle in the ball's path: the kick must pass beside it, and still reach the target.
    wall = Scenario(robot=(-0.25, 0.0, 0.0), ball=(0.0, 0.0), target=(5.0, 0.0), obstacles=((2.5, 0.0, 0.3),))
    plan = chosen.plan(wall)
    assert plan.status == "planned" and plan.actions != ("kick",)
    states = reference.replay(wall, plan.actions)
    assert states is not None and states[-1].props["BallTarg"]
    kicked_from, kicked_to = np.array(states[-2].ball), np.array(states[-1].ball)
    direction = (kicked_to - kicked_from) / np.linalg.norm(kicked_to - kicked_from)
    offset = np.array([2.5, 0.0]) - kicked_from
    assert abs(direction[0] * offset[1] - direction[1] * offset[0]) > 0.3 + 0.042  # the path clears the obstacle


def test_the_same_seed_gives_the_same_scenarios_and_plans_and_another_seed_others():
    """Determinism from the seed to the plans: random scenarios from one key are equal, so are their plans from two
    planners of one configuration; another key gives other scenarios."""
    one, again, other = (nao_plan.random_scenarios(jax.random.key(k), BATCH) for k in (41, 41, 42))
    np.testing.assert_array_equal(one.robot, again.robot)
    assert not np.allclose(one.robot, other.robot)
    a = exact_planner().plan(one)
    b = nao_plan.Planner("analytic", exact_planner().config).plan(again)
    for field in ("status", "depth", "actions", "poses", "duration"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))


def test_predicted_poses_follow_the_effect_table():
    plan = exact_planner().plan(Scenario(robot=(-2.05, 0.0, 0.0), ball=(0.0, 0.0), target=(5.0, 0.0)))
    xs = [plan.start[0]] + [s.pose[0] for s in plan.steps]
    np.testing.assert_allclose(np.diff(xs)[:3], 0.6, atol=1e-5)
    # The paper's Table II layout: each row the pose and time before its action.
    rows = plan.table().splitlines()
    assert rows[2].startswith("| 1 | straight | -2.050 | 0.000 |") and rows[3].startswith("| 2 | straight | -1.450 |")
    assert rows[-1].startswith(f"| end | | {plan.steps[-1].pose[0]:.3f} |") and "| 4.00 |" in rows[-1]


def test_the_fast_arctangent_keeps_the_bound_admissible():
    """Its error, float32 rounding included, stays below the documented bound and inside the bound's slack."""
    from nao_plan import geometry, layered

    angle = np.linspace(-np.pi, np.pi, 100_001)
    for radius in (1e-3, 1.0, 30.0):
        y, x = (radius * np.sin(angle)).astype(np.float32), (radius * np.cos(angle)).astype(np.float32)
        error = np.abs(np.asarray(geometry.atan2_fast(jnp.asarray(y), jnp.asarray(x))) - np.arctan2(y, x))
        assert np.minimum(error, 2 * np.pi - error).max() < geometry.ATAN2_ERROR
    assert geometry.ATAN2_ERROR < layered.bound._EPS_RAD / 10



def _closest_walk_to_ball(plan, effects) -> float:
    """The least distance of the ball from the robot's centre along the walks of `plan` (the analytic table's paths,
    each walk's segments from its start through its path's points), less the clearance its start allowed."""
    from nao_plan.layered.table import path_poses

    worst = math.inf
    pose = plan.start
    for step in plan.steps:
        a = effects.index(step.action)
        if effects.kinds[a] != "kick":
            c, s = math.cos(pose[2]), math.sin(pose[2])
            points = [(pose[0], pose[1])] + [(pose[0] + c * p[0] - s * p[1], pose[1] + s * p[0] + c * p[1])
                                              for p in path_poses(effects.mean[a])]
            ball = np.asarray(step.ball)
            for p, q in zip(points, points[1:]):
                d = np.subtract(q, p)
                t = np.clip(np.dot(ball - p, d) / max(np.dot(d, d), 1e-12), 0, 1)
                gap = np.hypot(*(np.add(p, t * d) - ball))
                worst = min(worst, gap - min(0.15, np.hypot(*(ball - pose[:2]))))
        pose = step.pose
    return worst


def test_walks_keep_off_the_ball_with_a_clearance():
    """With `Tolerances.ball_clearance` no walk of a plan passes nearer the ball than it (or than it started); without
    it, some plans walk through the ball (the table model does not push it)."""
    # The robot on the target's side of the ball, facing it: the short way to the kick poses behind the ball runs
    # through it.
    rng = np.random.default_rng(15)
    ball = rng.uniform(-2, 2, (BATCH, 2))
    direction = rng.uniform(-np.pi, np.pi, BATCH)
    u = np.stack([np.cos(direction), np.sin(direction)], 1)
    robot = ball + rng.uniform(0.5, 1.0, (BATCH, 1)) * u + rng.normal(0, 0.05, (BATCH, 2))
    heading = direction + np.pi + rng.normal(0, 0.1, BATCH)
    scenarios = nao_plan.ScenarioBatch(np.column_stack([robot, heading]), ball, ball + 3 * u, np.zeros((BATCH, 0, 3)))
    kept = exact_planner(actions="full", tolerances=nao_plan.Tolerances(ball_clearance=0.15)).plan(scenarios)
    free = exact_planner(actions="full").plan(scenarios)
    effects = exact_planner(actions="full").effects
    gaps = [_closest_walk_to_ball(kept[i], effects) for i in range(len(scenarios)) if kept.found[i]]
    assert len(gaps) >= 5 and min(gaps) >= -1e-4, min(gaps)
    loose = [_closest_walk_to_ball(free[i], effects) for i in range(len(scenarios)) if free.found[i]]
    assert min(loose) < -0.05
