"""The compiled recursive search (`nao_plan.compiled_iddfs`, the benchmark's peer) against the Python reference,
node for node without a bound, and against the vectorised planner with each bound; tiny tasks and bad input."""

import math

import numpy as np
import pytest

import nao_plan
from nao_plan import Reference, Scenario
from nao_plan.compiled_iddfs import BOUNDS, CompiledIDDFS, NoCompiler
from nao_plan.envs.nao.execute import EXECUTION_CONFIG
from conftest import exact_planner, near_ball_scenarios, near_kick_scenarios, planner

try:
    from nao_plan.compiled_iddfs import library

    library()
except NoCompiler as err:  # the peer needs a C compiler; the rest of the project does not
    pytest.skip(str(err), allow_module_level=True)

N = 24


def _agree(peer_plans, i, effects, ref) -> bool:
    actions = tuple(effects.names[a] for a in peer_plans.actions[i] if a >= 0)
    return (ref.found == bool(peer_plans.found[i]) and ref.depth == int(peer_plans.depth[i])
            and actions == ref.actions and (not ref.found or math.isclose(ref.duration, peer_plans.duration[i],
                                                                          abs_tol=1e-9)))


@pytest.mark.parametrize("actions,table,tolerances,depth,previous", [
    ("paper", "analytic", nao_plan.Tolerances(), 5, None),
    ("paper_left", "calibrated", nao_plan.Tolerances(), 5, None),
    ("paper", "calibrated", EXECUTION_CONFIG.tolerances, 4, "curve_left_0.5"),
    ("full", "calibrated", nao_plan.Tolerances(), 3, None)],
    ids=["paper-analytic", "paper_left-calibrated", "paper-calibrated-execution-walking", "full-calibrated"])
def test_every_bound_gives_the_references_plans_and_no_bound_its_nodes(actions, table, tolerances, depth, previous):
    """The same plan, depth and duration as `Reference` on scenarios around the kick poses (the two-way and the
    one-way reading, sequels, aimed kicks, the execution's tolerances with a ball clearance, from walking); without a
    bound the very nodes it visits, and each bound visits no more."""
    chosen = exact_planner(actions=actions, table=table, tolerances=tolerances, depth=depth)
    reference = Reference(chosen.effects, chosen.schema, tolerances, chosen.options.turn_towards)
    scenarios = near_kick_scenarios(21, N, tolerances)
    plans = {b: CompiledIDDFS.of_planner(chosen, b).plan(scenarios, depth, previous) for b in BOUNDS}
    found = 0
    for i in range(N):
        ref = reference.plan(scenarios[i], depth, previous)
        found += ref.found
        for b, p in plans.items():
            assert _agree(p, i, chosen.effects, ref), (b, i, ref, p.actions[i])
        assert plans["none"].nodes[i] == ref.nodes
        assert plans["project"].nodes[i] <= plans["simple"].nodes[i] <= plans["none"].nodes[i]
    assert 4 <= found < N  # plans and no plans both


@pytest.mark.parametrize("actions", ["paper", "full"])
def test_with_the_projects_bound_it_proves_the_planners_answers_at_depth_ten(actions):
    """On random scenarios within 2.5 m of the ball: where the planner proves its answer, the compiled
    search with its bounds finds the same depth and duration (float32 against float64: 1 ms) and, mostly, the same
    actions (float32 may break a tie of equal times differently)."""
    chosen = planner("calibrated", actions=actions)
    scenarios = near_ball_scenarios(5, 96)
    vec = chosen.plan(scenarios)
    peer = CompiledIDDFS.of_planner(chosen, "project").plan(scenarios, chosen.config.depth, threads=2)
    proven = vec.status != vec.TRUNCATED
    assert proven.sum() >= 40 and vec.found[proven].sum() >= 32
    np.testing.assert_array_equal(peer.found[proven], vec.found[proven])
    both = proven & vec.found
    np.testing.assert_array_equal(peer.depth[both], vec.depth[both])
    np.testing.assert_allclose(peer.duration[both], vec.duration[both], atol=1e-3)
    same = [np.array_equal(peer.actions[i][:vec.depth[i]], vec.actions[i][:vec.depth[i]]) for i in np.flatnonzero(both)]
    assert np.mean(same) >= 0.9


def test_threads_and_obstacles_change_nothing_but_the_time():
    """A batch split over threads gives the single thread's answers; an obstacle on the straight line is walked
    round, as the reference does."""
    chosen = exact_planner(actions="full", depth=7)
    peer = CompiledIDDFS.of_planner(chosen, "project")
    scenarios = near_kick_scenarios(3, 64)
    one, three = peer.plan(scenarios, 4), peer.plan(scenarios, 4, threads=3)
    for field in ("found", "depth", "duration", "actions", "nodes"):
        np.testing.assert_array_equal(getattr(one, field), getattr(three, field))
    blocked = Scenario(robot=(-2.05, 0.0, 0.0), ball=(0.0, 0.0), target=(5.0, 0.0), obstacles=((-0.9, 0.1, 0.1),))
    reference = Reference(chosen.effects, chosen.schema, turn_towards=chosen.options.turn_towards)
    around = peer.plan(blocked, 7)
    assert bool(around.found[0]) and _agree(around, 0, chosen.effects, reference.plan(blocked, 7))


def test_tiny_tasks_start_is_goal_unsolvable_and_depth_cap():
    chosen = exact_planner()
    peer = CompiledIDDFS.of_planner(chosen, "simple")
    home = peer.plan(Scenario(robot=(0.0, 0.0, 0.0), ball=(1.0, 0.0), target=(1.2, 0.0)), 5)
    assert bool(home.found[0]) and home.depth[0] == 0 and home.duration[0] == 0 and (home.actions[0] == -1).all()
    far = peer.plan(Scenario(robot=(-9.0, -6.0, 0.0), ball=(8.0, 5.0), target=(10.0, 5.0)), 6)
    assert not far.found[0] and far.depth[0] == 6 and far.duration[0] == math.inf
    line = Scenario(robot=(-2.05, 0.0, 0.0), ball=(0.0, 0.0), target=(5.0, 0.0))
    assert peer.plan(line, 4).depth[0] == 4 and not peer.plan(line, 3).found[0]  # straight x3 + kick


def test_bad_arguments_are_refused():
    chosen = exact_planner()
    with pytest.raises(ValueError, match=r"bound: must be one of \('none', 'simple', 'project'\)"):
        CompiledIDDFS.of_planner(chosen, "tight")
    peer = CompiledIDDFS.of_planner(chosen)
    with pytest.raises(ValueError, match=r"max_depth: must be an integer in \[0, 32\]"):
        peer.plan(Scenario(robot=(0.0, 0.0, 0.0), ball=(1.0, 0.0), target=(4.0, 0.0)), 33)
    with pytest.raises(ValueError, match="threads: must be an integer >= 1"):
        peer.plan(Scenario(robot=(0.0, 0.0, 0.0), ball=(1.0, 0.0), target=(4.0, 0.0)), threads=0)
    with pytest.raises(ValueError, match="options.tolerances"):
        CompiledIDDFS(chosen.effects, chosen.schema, nao_plan.Tolerances(heading=0.2), options=chosen.options)
