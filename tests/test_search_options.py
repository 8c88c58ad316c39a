"""The search's options and its batching change no answer: each pruning off alone, the beam, chunks, a small shared
pool, the batch a scenario is planned in, two CPU devices; compiles happen once per configuration; the pooled tree
is well formed."""

import dataclasses
import functools

import jax
import numpy as np
import pytest

import nao_plan
from nao_plan import PlannerConfig, Reference
from conftest import BATCH, ORACLE_DEPTH, exact_planner, near_ball_scenarios, planner


@pytest.mark.parametrize("actions,changes", [
    ("paper", (dict(time_bound=False), dict(graphplan_bound=False), dict(dedup_cell=(1e-3, 1e-3)))),
    ("paper_left", (dict(cone_bound=False),))])  # the cone bound: where every primitive turns one way
def test_pruning_keeps_the_optimum(actions, changes):
    """Each pruning switched off alone (and duplicate pruning on) gives the same answers; the bounds prune."""
    scenarios = near_ball_scenarios(21, BATCH)
    default = exact_planner(pool=0, actions=actions).plan(scenarios)  # one pass each: one compile per configuration
    for change in changes:
        other = exact_planner(pool=0, actions=actions, pruning=nao_plan.Pruning(**change)).plan(scenarios)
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

    chosen = exact_planner()
    scenarios = near_ball_scenarios(22, BATCH)
    options = dataclasses.replace(chosen.options, beam=True)
    beam = jax.device_get(jax.jit(functools.partial(layered.search, depth=ORACLE_DEPTH, capacity=4, options=options))(
        chosen.model, chosen.problems(scenarios)))
    full = exact_planner().plan(scenarios)
    reference = Reference(chosen.effects, chosen.schema, turn_towards=chosen.options.turn_towards)
    assert not beam.exact.all() and beam.found.any()
    for i in np.flatnonzero(beam.found):
        actions = tuple(chosen.effects.names[a] for a in beam.actions[i, :beam.depth[i]])
        states = reference.replay(scenarios[i], actions)
        assert states is not None and states[-1].props["BallTarg"], i
        assert beam.depth[i] >= full.depth[i]
    exact = beam.exact
    np.testing.assert_array_equal(beam.found[exact], full.found[exact])
    np.testing.assert_array_equal(np.where(full.found, beam.depth, 0)[exact], np.where(full.found, full.depth, 0)[exact])


def test_batch_chunks_give_the_same_plans():
    scenarios = near_ball_scenarios(51, BATCH)
    whole = exact_planner().plan(scenarios)
    chunked = exact_planner(chunk=16).plan(scenarios)
    np.testing.assert_array_equal(whole.actions, chunked.actions)
    np.testing.assert_array_equal(whole.status, chunked.status)


# A tiny pool and capacity, so that both limits bind in a batch of random scenarios (depth 10); not widened.
TIGHT = dict(depth=10, capacity=16, pool=2, widen_to=None)


def _tight_search(scenarios):
    """The whole search of `TIGHT` for a batch, tree included."""
    chosen = planner(**TIGHT)
    return jax.device_get(chosen._tree(chosen.model, chosen.problems(scenarios), pool=TIGHT["pool"] * len(scenarios)))


def test_a_small_shared_pool_changes_no_answer():
    """Two slots per scenario shared by the batch, then room for the capacity where that cut: the statuses, depths,
    durations and plans of the capacity alone."""
    scenarios = nao_plan.random_scenarios(jax.random.key(61), BATCH)
    alone = planner(**dict(TIGHT, pool=0)).plan(scenarios)
    first = _tight_search(scenarios)
    assert not bool(first.pool_exact.all())  # the small pool alone cannot prove everything
    again = planner(**TIGHT).plan(scenarios)
    for field in ("status", "depth", "duration", "actions"):
        np.testing.assert_array_equal(getattr(again, field), getattr(alone, field), err_msg=field)


def test_the_second_pass_calls_hold_a_first_pass_calls_slots():
    """The passes after the first (room for the capacity) run as many scenarios a call as fill a quarter of the node
    slots of a first-pass call, a power of two, at least `SECOND_PASS_CHUNK` and at most the chunk; the test above
    shows its answers."""
    tight = planner(**TIGHT)  # 2 slots a scenario first, then 16
    assert tight.config.chunk is None and tight.chunk == nao_plan.planner.CPU_CHUNK  # the default on a CPU
    assert nao_plan.planner.SECOND_PASS_CHUNK == 64 and nao_plan.planner.ROOM_SHARE == 1 / 4
    # 1024 * 2 / 16 / 4 = 32 scenarios: the floor
    assert tight.chunk_size(10_000) == 1024 and tight.chunk_size(10_000, second=True) == 64
    assert tight.chunk_size(3) == 4 and tight.chunk_size(3, second=True) == 64  # whatever the batch: one shape
    wide = dataclasses.replace(tight.config, chunk=1 << 16, pool=32, capacity=256)
    assert nao_plan.Planner(tight.effects, wide).chunk_size(10 ** 6, second=True) == 2048
    few = dataclasses.replace(tight.config, chunk=48)
    assert nao_plan.Planner(tight.effects, few).chunk_size(100, second=True) == 48  # the floor, within the chunk


def test_the_default_chunk_fills_an_accelerator_within_its_memory():
    """An accelerator's calls hold `ACCELERATOR_CHUNK` scenarios, halved until one fits its memory's share; a CPU's
    `CPU_CHUNK`, whatever its memory."""
    default_chunk, big = nao_plan.planner.default_chunk, nao_plan.planner.ACCELERATOR_CHUNK
    per_scenario = lambda chunk: chunk * 10_000  # bytes a call of `chunk` scenarios takes
    assert default_chunk("gpu", 80 << 30, per_scenario) == big
    assert default_chunk("gpu", None, per_scenario) == big
    assert default_chunk("gpu", 100_000_000, per_scenario) == 4096  # 4 096 * 10 000 <= 0.8e8 < 8 192 * 10 000
    assert default_chunk("tpu", 1, per_scenario) == 1
    assert default_chunk("cpu", 1, per_scenario) == nao_plan.planner.CPU_CHUNK


@pytest.mark.parametrize("dedup_cell", [None, (1e-3, 1e-3)])
def test_a_plan_does_not_depend_on_its_batch(dedup_cell):
    """Not on the pool it shares, nor on the duplicate pruning's hash table, which the batch fills."""
    scenarios = nao_plan.random_scenarios(jax.random.key(62), BATCH)
    chosen = planner(**TIGHT, pruning=nao_plan.Pruning(dedup_cell=dedup_cell))
    batch = chosen.plan(scenarios)
    for i in range(0, BATCH, 8):
        one = chosen.plan(scenarios[i])
        assert (one.status, one.actions, one.duration) == (batch[i].status, batch[i].actions, batch[i].duration), i


def test_warm_up_compiles_every_pass():
    # A configuration of its own, three actions (it compiles faster).
    fresh = nao_plan.Planner("analytic", PlannerConfig(depth=4, pool=8, capacity=64, widen_to=256, chunk=4, probe=16,
                                                       actions=("straight", "turn_left", "kick")))
    compiled = lambda: {**{c: f._cache_size() for c, f in fresh._batched.items()},
                        **{("single", c): f._cache_size() for c, f in fresh._singles.items()},
                        "probe": fresh._probing._cache_size()}
    for size in (1, 8):  # 8: two calls of 4, the probe's first
        fresh.warm_up(size)
        sizes = compiled()
        scenarios = near_ball_scenarios(71, size)
        fresh.plan(scenarios[0] if size == 1 else scenarios)  # whichever passes it takes, nothing new compiles
        assert compiled() == sizes, size
    # Batches of 8 take the probe (16 nodes each), the shared pass (8 slots each) and maybe the wide one (room for
    # 64, whichever capacity); a single scenario a program for each capacity but the probe's.
    every = {8: 1, 64: 1, ("single", 64): 1, ("single", 256): 1, "probe": 1}
    assert compiled() == every
    # A second planner of the configuration compiles nothing, whatever its effect table's numbers (the nao table's
    # marginal means: a table without sequels, its kicks along the heading, as the analytic one's).
    marginal = dataclasses.replace(nao_plan.effects.named_table("nao"), after=None, kick_aim="heading")
    twin = nao_plan.Planner(marginal, fresh.config)
    twin.plan(near_ball_scenarios(72, 4))
    assert compiled() == every


_TWO_DEVICES = """
import sys
import jax
import numpy as np
import nao_plan
sys.path.insert(0, sys.argv[2])
from conftest import near_ball_scenarios
nao_plan.use_cpu_cores(2)
planner = nao_plan.Planner("analytic", nao_plan.PlannerConfig(depth=6, capacity=4096, chunk=32))
assert len(planner.devices) == 2, planner.devices
plans = planner.plan(near_ball_scenarios(81, 128))
np.savez(sys.argv[1], status=plans.status, actions=plans.actions, duration=plans.duration, poses=plans.poses)
# A tight shared pool (its cuts re-planned in the second pass) and a batch that is no multiple of the chunks: every
# answer, and every count, is the same on one device as on two.
config = nao_plan.PlannerConfig(depth=8, pool=4, chunk=128)
batch = nao_plan.random_scenarios(jax.random.key(5), 100)
both = nao_plan.Planner("nao", config).plan(batch)
one = nao_plan.Planner("nao", config, devices=jax.devices()[:1]).plan(batch)
for field in both._array_fields():
    np.testing.assert_array_equal(getattr(both, field), getattr(one, field), err_msg=field)
print("same on one device and two")
"""


def test_a_batch_spread_over_two_cpu_devices_gives_the_same_plans(tmp_path):
    """Each call of a batch runs a chunk on every device (`use_cpu_cores`); the plans are those of one device, with
    any chunk size, and with the same chunk size every field of every answer is (ties among plans of equal time and
    the shared pool's cuts included).  In a fresh process, as JAX fixes its devices when it starts."""
    import subprocess
    import sys
    from pathlib import Path

    out = tmp_path / "plans.npz"
    run = subprocess.run([sys.executable, "-c", _TWO_DEVICES, str(out), str(Path(__file__).parent)], timeout=600,
                         capture_output=True, text=True)
    assert run.returncode == 0 and "same on one device and two" in run.stdout, run.stderr[-3000:]
    spread = np.load(out)
    plans = exact_planner().plan(near_ball_scenarios(81, 2 * BATCH))
    assert (plans.status == plans.TRUNCATED).sum() < 2 * BATCH and plans.found.any()
    for field in ("status", "actions", "duration", "poses"):
        np.testing.assert_array_equal(spread[field], getattr(plans, field), err_msg=field)


def test_use_cpu_cores_refuses_once_jax_has_started():
    jax.devices()
    with pytest.raises(RuntimeError, match="use_cpu_cores: JAX has started"):
        nao_plan.use_cpu_cores(2)
    with pytest.raises(ValueError, match="count"):
        nao_plan.use_cpu_cores(0)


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



def test_the_two_way_rows_pair_each_turn_with_its_mirror_or_leave_the_order():
    """A left curve or turn shares its row with its right mirror, in the order of the lower one; where the pairing
    would reorder a node's actions (ties go to the lower action), every action keeps its own row."""
    from nao_plan.layered.rules import two_way_rows

    names = ("straight", "curve_left_0.5", "curve_right_0.5", "turn_left", "turn_right", "side_left", "kick")
    assert two_way_rows(names, [0, 1, -1, 1, -1, 0, 0]) == ((0, 0), (1, 2), (3, 4), (5, 5), (6, 6))
    # A calibrated "right" curve that turns left is no mirror.
    assert two_way_rows(names, [0, 1, 1, 1, -1, 0, 0]) == ((0, 0), (1, 1), (2, 2), (3, 4), (5, 5), (6, 6))
    reordering = ("turn_right", "kick", "turn_left")
    assert two_way_rows(reordering, [-1, 0, 1]) == ((0, 0), (1, 1), (2, 2))


@pytest.mark.parametrize("table", ["analytic", "calibrated"])  # calibrated: a pair's rows after each predecessor
def test_the_two_way_rows_give_the_masked_expansions_answers(table):
    """The paper set's two-way expansion with a row per mirrored pair (6 rows) plans exactly as with a row per action
    and the other side masked (10 rows): the same plans, times, statuses and nodes, on random scenarios with a
    capacity and a pool that cut."""
    from nao_plan import layered

    chosen = planner(table, actions="paper")
    assert len(chosen.model.rules.two_way_rows) == 6
    masked = dataclasses.replace(chosen.model, rules=dataclasses.replace(chosen.model.rules, two_way_rows=()))
    problems = chosen.problems(nao_plan.random_scenarios(jax.random.key(23), BATCH))
    run = jax.jit(functools.partial(layered.search, depth=8, capacity=8, pool=4 * BATCH, options=chosen.options))
    paired, plain = jax.device_get(run(chosen.model, problems)), jax.device_get(run(masked, problems))
    assert not paired.exact.all() and paired.found.any()  # the limits bind and plans are found
    for field in ("found", "depth", "actions", "exact", "pool_exact", "nodes_expanded", "nodes_generated"):
        np.testing.assert_array_equal(getattr(paired, field), getattr(plain, field), err_msg=field)
    np.testing.assert_array_equal(paired.elapsed, plain.elapsed)
    for field in ("valid", "scenario", "parent", "action"):  # and the explored trees
        np.testing.assert_array_equal(getattr(paired.tree, field), getattr(plain.tree, field), err_msg=field)
    # XLA fuses a pair's per-node choice into the pose arithmetic: the same poses to within a float32 rounding.
    np.testing.assert_allclose(paired.tree.pose, plain.tree.pose, rtol=0, atol=1e-5)
