import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import nao_plan
from nao_plan import PlannerConfig, Reference, Scenario
from nao_plan.envs.nao.execute import EXECUTION_CONFIG
from nao_plan.layered import Problem
from conftest import kick_ready, near_ball_scenarios, near_kick_scenarios, planner

ORACLE_DEPTH = 6
BATCH = 64  # every batch test plans this many: one compiled shape per configuration


def _planner(schema="relaxed", actions="paper", table="analytic", **kw):
    """A planner whose capacity holds every node of these tests' searches, so that the reference comparisons are
    exact; shared by the tests of one configuration (see `conftest.planner`)."""
    return planner(table, schema=schema, actions=actions, depth=kw.pop("depth", ORACLE_DEPTH),
                   capacity=kw.pop("capacity", 4096), **kw)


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
    _assert_agrees(_planner(schema), scenarios, ORACLE_DEPTH, min_each=10)


@pytest.mark.parametrize("actions,table,tolerances,depth", [
    ("paper", "calibrated", nao_plan.Tolerances(), ORACLE_DEPTH),
    ("full", "analytic", nao_plan.Tolerances(), 3),
    ("full", "calibrated", EXECUTION_CONFIG.tolerances, 3)], ids=["paper-calibrated", "full-analytic",
                                                                 "full-calibrated-execution"])
def test_other_action_sets_and_tables_agree_with_the_reference(actions, table, tolerances, depth):
    """The full set (both turning directions, side and backward steps, half quanta) and the physics-calibrated table
    (turns and steps of every length, a kick with its approach's duration and a direction offset), with the
    execution's tolerances: near the kick poses, where plans are short enough for the reference."""
    chosen = _planner(actions=actions, table=table, tolerances=tolerances, depth=depth)
    _assert_agrees(chosen, near_kick_scenarios(14, BATCH, tolerances), depth, min_each=8)


@pytest.mark.slow
def test_agreement_with_the_reference_at_depth_eight():
    _assert_agrees(_planner(depth=8, capacity=8192), near_ball_scenarios(13, 40), 8, min_each=5)


def _assert_agrees(chosen, scenarios, depth: int, min_each: int):
    plans = chosen.plan(scenarios)
    reference = Reference(chosen.effects, chosen.schema, chosen.config.tolerances)
    outcomes = {"planned": 0, "no_plan": 0}
    for i in range(len(scenarios)):
        got, want = plans[i], reference.plan(scenarios[i], depth)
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
            states = reference.replay(scenarios[i], got.actions)
            assert states is not None and states[-1].props["BallTarg"], (i, got.actions)
    # Both outcomes occur, so the agreement is not vacuous.
    assert outcomes["planned"] >= min_each and outcomes["no_plan"] >= min_each, outcomes


def test_pruning_keeps_the_optimum():
    """Each pruning switched off alone (and duplicate pruning on) gives the same answers; the bounds prune."""
    scenarios = near_ball_scenarios(21, BATCH)
    default = _planner(pool=None).plan(scenarios)  # one pass each: one compile per configuration
    for change in (dict(cone_bound=False), dict(time_bound=False), dict(graphplan_bound=False),
                   dict(dedup_cell=(1e-3, 1e-3))):
        other = _planner(pool=None, **change).plan(scenarios)
        np.testing.assert_array_equal(other.found, default.found, err_msg=str(change))
        np.testing.assert_array_equal(np.where(default.found, other.depth, 0), np.where(default.found, default.depth, 0))
        np.testing.assert_allclose(np.where(default.found, other.duration, 0),
                                   np.where(default.found, default.duration, 0))
        if "dedup_cell" in change:
            assert other.nodes_generated.sum() <= default.nodes_generated.sum()
        else:
            assert other.nodes_generated.sum() > default.nodes_generated.sum(), change


def test_a_beam_keeps_what_its_estimate_prefers_and_says_it_was_cut():
    """`SearchOptions.beam`: a capacity of 4 chosen by the estimate rather than the bound; every plan it finds is a
    plan of the model, it is as short as the exhaustive search's or longer, and an answer it calls exact is the
    exhaustive search's."""
    from nao_plan import layered

    chosen = _planner()
    scenarios = near_ball_scenarios(22, BATCH)
    options = dataclasses.replace(chosen.options, beam=True)
    beam = jax.device_get(jax.jit(functools.partial(layered.search, depth=ORACLE_DEPTH, capacity=4, options=options))(
        chosen.model, chosen.problems(scenarios)))
    full = _planner().plan(scenarios)
    reference = Reference(chosen.effects, chosen.schema)
    assert not beam.exact.all() and beam.found.any()
    for i in np.flatnonzero(beam.found):
        actions = tuple(chosen.effects.names[a] for a in beam.actions[i, :beam.depth[i]])
        states = reference.replay(scenarios[i], actions)
        assert states is not None and states[-1].props["BallTarg"], i
        assert beam.depth[i] >= full.depth[i]
    exact = beam.exact
    np.testing.assert_array_equal(beam.found[exact], full.found[exact])
    np.testing.assert_array_equal(np.where(full.found, beam.depth, 0)[exact], np.where(full.found, full.depth, 0)[exact])


def test_kick_ready_start_plans_one_kick():
    plan = _planner().plan(kick_ready())
    assert plan.status == "planned" and plan.actions == ("kick",) and plan.duration == 1.0
    assert plan.steps[-1].propositions["BallTarg"]


def test_start_is_goal_plans_nothing():
    """The search itself: a ball already in the target is a plan of zero actions (the API refuses such input)."""
    chosen = _planner()
    problem = Problem(robot=jnp.zeros((1, 3)), ball=jnp.array([[1.0, 0.0]]), target=jnp.array([[1.2, 0.0]]),
                      obstacles=jnp.zeros((1, 0, 3)))
    result = chosen._tree(chosen.model, problem, pool=chosen.config.capacity)
    assert bool(result.found[0]) and int(result.depth[0]) == 0 and bool(result.exact[0])
    assert (np.asarray(result.actions[0]) == -1).all() and int(result.nodes_expanded[0]) == 0


def test_unsolvable_within_depth_is_a_result():
    far = Scenario(robot=(-9.0, -6.0, 0.0), ball=(8.0, 5.0), target=(10.0, 5.0))
    plan = _planner().plan(far)
    assert plan.status == "no_plan" and not plan.found and plan.actions == () and plan.duration == math.inf


def test_depth_cap():
    """Pyperplan's tiny tasks: the plan of the depth limit's length is found; one action less, none."""
    scenario = Scenario(robot=(-2.05, 0.0, 0.0), ball=(0.0, 0.0), target=(5.0, 0.0))
    assert _planner(depth=4).plan(scenario).depth == 4  # straight x3 + kick
    assert _planner(depth=3).plan(scenario).status == "no_plan"
    with pytest.raises(ValueError, match=r"depth: must be an integer in \[1, 24\]"):
        PlannerConfig(depth=0)


def test_capacity_overflow_is_reported_not_silent():
    scenarios = near_ball_scenarios(31, BATCH)
    small = _planner(capacity=2).plan(scenarios)
    large = _planner().plan(scenarios)
    assert (small.status == small.TRUNCATED).any()
    exact = small.status != small.TRUNCATED
    # Where the small search still proves its answer, it is the large search's answer.
    np.testing.assert_array_equal(small.found[exact], large.found[exact])
    np.testing.assert_array_equal(small.depth[exact & large.found], large.depth[exact & large.found])
    # And where it is truncated, the large search has a plan at least as short (a truncated answer is no better).
    cut = ~exact & large.found & small.found
    assert (small.depth[cut] >= large.depth[cut]).all()


def test_obstacles_are_avoided_and_checked_against_the_reference():
    clear = Scenario(robot=(-2.05, 0.0, 0.0), ball=(0.0, 0.0), target=(5.0, 0.0))
    blocked = Scenario(robot=(-2.05, 0.0, 0.0), ball=(0.0, 0.0), target=(5.0, 0.0), obstacles=((-0.9, 0.1, 0.1),))
    chosen = _planner(actions="full", depth=7)
    free, around = chosen.plan(clear), chosen.plan(blocked)
    assert free.actions == ("straight", "straight", "straight", "kick")
    assert around.status == "planned" and around.depth > free.depth
    reference = Reference(chosen.effects, chosen.schema)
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
    a = _planner().plan(one)
    b = nao_plan.Planner(config=_planner().config).plan(again)
    for field in ("status", "depth", "actions", "poses", "duration"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))


def test_batch_chunks_give_the_same_plans():
    scenarios = near_ball_scenarios(51, BATCH)
    whole = _planner().plan(scenarios)
    chunked = _planner(chunk=16).plan(scenarios)
    np.testing.assert_array_equal(whole.actions, chunked.actions)
    np.testing.assert_array_equal(whole.status, chunked.status)


def test_predicted_poses_follow_the_effect_table():
    plan = _planner().plan(Scenario(robot=(-2.05, 0.0, 0.0), ball=(0.0, 0.0), target=(5.0, 0.0)))
    xs = [plan.start[0]] + [s.pose[0] for s in plan.steps]
    np.testing.assert_allclose(np.diff(xs)[:3], 0.6, atol=1e-5)
    # The paper's Table II layout: each row the pose and time before its action.
    rows = plan.table().splitlines()
    assert rows[2].startswith("| 1 | straight | -2.050 | 0.000 |") and rows[3].startswith("| 2 | straight | -1.450 |")
    assert rows[-1].startswith(f"| end | | {plan.steps[-1].pose[0]:.3f} |") and "| 4.00 |" in rows[-1]


# A tiny pool and capacity, so that both limits bind in a batch of random scenarios (depth 10).
TIGHT = dict(depth=10, capacity=16, pool=2)


def _tight_search(scenarios):
    """The whole search of `TIGHT` for a batch, tree included."""
    chosen = planner(**TIGHT)
    return jax.device_get(chosen._tree(chosen.model, chosen.problems(scenarios), pool=TIGHT["pool"] * len(scenarios)))


def test_a_small_shared_pool_changes_no_answer():
    """Two slots per scenario shared by the batch, then room for the capacity where that cut: the statuses, depths,
    durations and plans of the capacity alone."""
    scenarios = nao_plan.random_scenarios(jax.random.key(61), BATCH)
    alone = planner(**dict(TIGHT, pool=None)).plan(scenarios)
    first = _tight_search(scenarios)
    assert not bool(first.pool_exact.all())  # the small pool alone cannot prove everything
    again = planner(**TIGHT).plan(scenarios)
    for field in ("status", "depth", "duration", "actions"):
        np.testing.assert_array_equal(getattr(again, field), getattr(alone, field), err_msg=field)


@pytest.mark.parametrize("dedup_cell", [None, (1e-3, 1e-3)])
def test_a_plan_does_not_depend_on_its_batch(dedup_cell):
    """Not on the pool it shares, nor on the duplicate pruning's hash table, which the batch fills."""
    scenarios = nao_plan.random_scenarios(jax.random.key(62), BATCH)
    chosen = planner(**TIGHT, dedup_cell=dedup_cell)
    batch = chosen.plan(scenarios)
    for i in range(0, BATCH, 8):
        one = chosen.plan(scenarios[i])
        assert (one.status, one.actions, one.duration) == (batch[i].status, batch[i].actions, batch[i].duration), i


def test_warm_up_compiles_every_pass():
    # A configuration of its own, three actions (it compiles faster).
    fresh = nao_plan.Planner(config=PlannerConfig(depth=4, pool=8, capacity=64, actions=("straight", "turn_left",
                                                                                          "kick")))
    compiled = lambda: {**{c: f._cache_size() for c, f in fresh._batched.items()}, "single": fresh._single._cache_size()}
    for size in (1, 4):
        fresh.warm_up(size)
        sizes = compiled()
        scenarios = near_ball_scenarios(71, size)
        fresh.plan(scenarios[0] if size == 1 else scenarios)  # whichever passes it takes, nothing new compiles
        assert compiled() == sizes, size
    # Batches of 4 take the shared pass (8 slots each) and maybe the wide one; a single scenario its own.
    assert compiled() == {8: 1, 64: 1, "single": 1}
    # A second planner of the configuration compiles nothing, whatever its effect table.
    twin = nao_plan.Planner(nao_plan.analytic_effects(), fresh.config)
    twin.plan(near_ball_scenarios(72, 4))
    assert compiled() == {8: 1, 64: 1, "single": 1}


_TWO_DEVICES = """
import sys
import numpy as np
import nao_plan
sys.path.insert(0, sys.argv[2])
from conftest import near_ball_scenarios
nao_plan.use_cpu_cores(2)
planner = nao_plan.Planner(config=nao_plan.PlannerConfig(depth=6, capacity=4096, chunk=32))
assert len(planner.devices) == 2, planner.devices
plans = planner.plan(near_ball_scenarios(81, 128))
np.savez(sys.argv[1], status=plans.status, actions=plans.actions, duration=plans.duration, poses=plans.poses)
"""


def test_a_batch_spread_over_two_cpu_devices_gives_the_same_plans(tmp_path):
    """Each call of a batch runs a chunk on every device (`use_cpu_cores`); the plans are those of one device.
    In a fresh process, as JAX fixes its devices when it starts."""
    import subprocess
    import sys
    from pathlib import Path

    out = tmp_path / "plans.npz"
    subprocess.run([sys.executable, "-c", _TWO_DEVICES, str(out), str(Path(__file__).parent)], check=True,
                   timeout=600)
    spread = np.load(out)
    plans = _planner().plan(near_ball_scenarios(81, 2 * BATCH))
    assert (plans.status == plans.TRUNCATED).sum() < 2 * BATCH and plans.found.any()
    for field in ("status", "actions", "duration", "poses"):
        np.testing.assert_array_equal(spread[field], getattr(plans, field), err_msg=field)


def test_use_cpu_cores_refuses_once_jax_has_started():
    jax.devices()
    with pytest.raises(RuntimeError, match="use_cpu_cores: JAX has started"):
        nao_plan.use_cpu_cores(2)
    with pytest.raises(ValueError, match="count"):
        nao_plan.use_cpu_cores(0)


def test_the_fast_arctangent_keeps_the_bound_admissible():
    """Its error, float32 rounding included, stays below the documented bound and inside the bound's slack."""
    from nao_plan import geometry, layered

    angle = np.linspace(-np.pi, np.pi, 100_001)
    for radius in (1e-3, 1.0, 30.0):
        y, x = (radius * np.sin(angle)).astype(np.float32), (radius * np.cos(angle)).astype(np.float32)
        error = np.abs(np.asarray(geometry.atan2_fast(jnp.asarray(y), jnp.asarray(x))) - np.arctan2(y, x))
        assert np.minimum(error, 2 * np.pi - error).max() < geometry.ATAN2_ERROR
    assert geometry.ATAN2_ERROR < layered.bound._EPS_RAD / 10


def test_the_pooled_tree_is_well_formed():
    """Each layer: valid slots first, grouped by scenario in order, none over its capacity; every node's parent is a
    node of the same scenario one layer up, and its pose that parent's moved by its action."""
    from nao_plan import layered

    batch = BATCH
    result = _tight_search(nao_plan.random_scenarios(jax.random.key(5), batch))
    tree = result.tree
    assert not result.pool_exact.all() and not result.exact.all()  # both limits bind somewhere
    delta = np.asarray(planner(**TIGHT).effects.mean)
    for d in range(tree.valid.shape[0]):
        valid, owner = tree.valid[d], tree.scenario[d]
        n = int(valid.sum())
        assert valid[:n].all() and not valid[n:].any(), d
        assert (owner[n:] == layered.NO_SCENARIO).all() and (tree.parent[d, n:] == layered.NO_PARENT).all()
        assert ((owner[:n] >= 0) & (owner[:n] < batch)).all() and (np.diff(owner[:n]) >= 0).all(), d
        assert np.bincount(owner[:n], minlength=batch).max() <= TIGHT["capacity"], d
        if d == 0 or not n:
            continue
        parent = tree.parent[d, :n]
        assert tree.valid[d - 1, parent].all() and (tree.scenario[d - 1, parent] == owner[:n]).all(), d
        x, y, th = tree.pose[d - 1, parent].T
        move = delta[tree.action[d, :n]]
        expected = np.stack([x + np.cos(th) * move[:, 0] - np.sin(th) * move[:, 1],
                             y + np.sin(th) * move[:, 0] + np.cos(th) * move[:, 1]], 1)
        np.testing.assert_allclose(tree.pose[d, :n, :2], expected, atol=1e-4)
