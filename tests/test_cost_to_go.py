"""The tabulated bound (`nao_plan.layered.cost_to_go`) holds for every pose, not only the cells' centres: a kick pose
needs one action and at most the kick after its row, one walk lowers the table by at most one action and its
duration, and on scenarios the recursive reference solves neither table exceeds what the reference finds."""

import os
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import nao_plan
from nao_plan import Reference, Tolerances, propositions
from nao_plan.layered import cost_to_go, seconds_to_go
from nao_plan.layered.rules import side_of, turns_towards
from nao_plan.schema import ANY, RELAXED, ActionSchema, Schema
from nao_plan.envs.nao.execute import EXECUTION_CONFIG
from conftest import near_kick_scenarios, planner

CASES = [("paper", "analytic", Tolerances()), ("full", "calibrated", EXECUTION_CONFIG.tolerances)]


def _lookup(table, robot, ball, target, row=None):
    """The table's (actions, seconds) for [N] states of one row (None: standing), in float32 as the search computes
    them."""
    row = table.steps.shape[0] - 1 if row is None else row
    steps, seconds = _lookup_rows(table, jnp.int32(row), *(jnp.asarray(a, jnp.float32) for a in (robot, ball, target)))
    return np.asarray(steps), np.asarray(seconds)


@jax.jit
def _lookup_rows(table, row, robot, ball, target):
    def one(r, b, t):
        _, ux, uy = propositions.ball_to_target(b[0], b[1], t[0], t[1])
        return cost_to_go.lookup(table, r[0], r[1], jnp.cos(r[2]), jnp.sin(r[2]), b[0], b[1], ux, uy, row)

    return jax.vmap(one)(robot, ball, target)


def _propositions(robot, ball, target, tolerances) -> np.ndarray:
    """[N, P] the propositions of [N] states, in float32 as the search evaluates them."""
    r, b, t = (jnp.asarray(a, jnp.float32) for a in (robot, ball, target))
    values = propositions.evaluate(r[:, 0], r[:, 1], jnp.cos(r[:, 2]), jnp.sin(r[:, 2]), b[:, 0], b[:, 1], t[:, 0],
                                   t[:, 1], tolerances)
    return np.stack([np.asarray(v) for v in values], 1)


def _meets(props, codes) -> np.ndarray:
    """[N] whether each state's propositions [N, P] have the values `codes` [P] asks (-1: any)."""
    return np.all((codes < 0) | (props == (codes == 1)), 1)


@pytest.mark.parametrize("actions,table,tolerances", CASES, ids=[f"{a}-{t}" for a, t, _ in CASES])
def test_one_walk_lowers_the_table_by_at_most_one_action_and_its_duration(actions, table, tolerances):
    """At random continuous poses (near the ball, where the table is finest) and their successors by every walking
    primitive after every predecessor (each a row of the table) that the reading applies there (the paper set's
    two-way reading: a turn only towards the pose's side) and the schema lets start there, its successor keeping
    what the walk guarantees: the consistency that value iteration over widened cells guarantees, and admissibility
    rests on."""
    chosen = planner(table, actions=actions, tolerances=tolerances)
    cost = chosen.model.rules.bound.cost
    rng = np.random.default_rng(7)
    n = 40_000
    ball = np.zeros((n, 2))
    target = np.tile([3.0, 0.0], (n, 1))
    robot = np.concatenate([rng.uniform(-2.5, 2.5, (n, 2)), rng.uniform(-np.pi, np.pi, (n, 1))], 1)
    effects = chosen.effects
    to_row = np.asarray(cost.row_of_action)
    unit = float(cost.seconds_unit)
    rows = {r: _lookup(cost, robot, ball, target, r) for r in range(cost.steps.shape[0])}
    side = np.asarray(side_of(*(jnp.asarray(v, jnp.float32) for v in (
        robot[:, 0], robot[:, 1], np.cos(robot[:, 2]), np.sin(robot[:, 2]), ball[:, 0], ball[:, 1], target[:, 0],
        target[:, 1])), tolerances))
    sides = effects.turn_sides()
    pre, guaranteed = cost_to_go.schema_codes(chosen.schema.compile(effects))
    before = _propositions(robot, ball, target, tolerances)
    checked = 0
    for a, kind in enumerate(effects.kinds):
        if kind == "kick":
            continue
        # Every displacement the walk may make: after each predecessor, where the table has sequels.
        for row, (dx, dy, dth) in enumerate(effects.means()[a]):
            steps, seconds = rows[row]
            c, s = np.cos(robot[:, 2]), np.sin(robot[:, 2])
            after = np.stack([robot[:, 0] + c * dx - s * dy, robot[:, 1] + s * dx + c * dy, robot[:, 2] + dth], 1)
            next_steps, next_seconds = _lookup(cost, after, ball, target, int(to_row[a]))
            on_grid = np.all(np.abs(after[:, :2]) < 2.9, 1)
            # Where the schema lets the walk start and its successor keeps what the walk guarantees.
            on_grid &= _meets(before, pre[a]) & _meets(_propositions(after, ball, target, tolerances), guaranteed[a])
            if chosen.options.turn_towards:
                on_grid &= np.asarray(turns_towards(sides[a], side))
            assert np.all(steps[on_grid] <= next_steps[on_grid] + 1), (effects.names[a], row)
            # Within one unit of the stored seconds: each is its iterate rounded down to it (`cost_to_go.pack`).
            assert np.all(seconds[on_grid] <= next_seconds[on_grid] + effects.duration[a] + unit + 1e-5), (
                effects.names[a], row)
            checked += on_grid.sum()
    assert checked > n
    # A kick pose (the ball anywhere in the kick zone, the heading within the tolerance) needs the kick alone.
    ahead = rng.uniform(tolerances.kick_near, tolerances.kick_far, n)
    left = rng.uniform(-tolerances.kick_half_width, tolerances.kick_half_width, n)
    phi = rng.uniform(-tolerances.heading, tolerances.heading, n)
    kick_pose = np.stack([-(np.cos(phi) * ahead - np.sin(phi) * left), -(np.sin(phi) * ahead + np.cos(phi) * left),
                          phi], 1)
    # Its seconds: at most the kick after the node's row (with sequels a kick's approach depends on the walk before
    # it), which the table counts: above the shortest kick from the row of the slowest.
    kicking = np.array([k == "kick" for k in effects.kinds])
    kick_after = (effects.duration[kicking].min(keepdims=True) if effects.after is None
                  else effects.after.duration[:, kicking].min(1))
    for row in rows:
        steps, seconds = _lookup(cost, kick_pose, ball, target, row)
        assert np.all(steps == 1)
        assert np.all(seconds <= kick_after[row] + 1e-5), (row, seconds.max(), kick_after[row])
    if effects.after is not None:
        slowest = int(np.argmax(kick_after))
        assert _lookup(cost, kick_pose, ball, target, slowest)[1].max() > float(cost.kick_seconds) + 0.1


@pytest.mark.parametrize("actions,table,tolerances,depth", [c + (d,) for c, d in zip(CASES, (5, 3))],
                         ids=[f"{a}-{t}" for a, t, _ in CASES])
def test_neither_table_exceeds_the_reference(actions, table, tolerances, depth):
    chosen = planner(table, actions=actions, tolerances=tolerances, depth=depth)
    cost = chosen.model.rules.bound.cost
    scenarios = near_kick_scenarios(31, 120, tolerances)
    steps, _ = _lookup(cost, scenarios.robot, scenarios.ball, scenarios.target)

    def seconds(r, b, t):
        _, ux, uy = propositions.ball_to_target(b[0], b[1], t[0], t[1])
        return seconds_to_go(chosen.model.rules.bound, chosen.options, r[0], r[1], jnp.cos(r[2]), jnp.sin(r[2]),
                             b[0], b[1], ux, uy, False)

    to_go = np.asarray(jax.vmap(seconds)(*(jnp.asarray(a, jnp.float32) for a in (
        scenarios.robot, scenarios.ball, scenarios.target))))
    reference = Reference(chosen.effects, chosen.schema, tolerances, chosen.options.turn_towards)
    solved = tight = 0
    for i in range(len(scenarios)):
        want = reference.plan(scenarios[i], depth)
        if want.found and want.duration > 0:
            solved += 1
            assert steps[i] <= want.depth, (i, steps[i], want.actions)
            assert to_go[i] <= want.duration + 1e-5, (i, to_go[i], want.duration, want.actions)
            tight += steps[i] == want.depth
    assert solved >= 10 and tight >= 5, (solved, tight)


def test_the_two_way_reading_tightens_the_table_where_a_turn_would_turn_away():
    """The paper set read two-way counts a curve or turn only from cells where some pose may be asked to turn that
    way: its table is nowhere below the one that lets every walk turn anywhere, and above it somewhere."""
    chosen = planner("analytic", actions="paper")
    assert chosen.options.turn_towards
    two_way = chosen.model.rules.bound.cost
    anywhere = cost_to_go.of_table(chosen.effects, chosen.config.tolerances, schema=chosen.schema)
    assert (np.asarray(two_way.steps) >= np.asarray(anywhere.steps)).all()
    assert (np.asarray(two_way.seconds) >= np.asarray(anywhere.seconds) - 1e-6).all()
    assert (np.asarray(two_way.steps) > np.asarray(anywhere.steps)).any()


def test_the_schema_tightens_the_table_where_a_walk_may_not_start():
    """The relaxed schema walks straight only aligned with the kick direction and curves only off it: its table is
    nowhere below that of a schema whose walks may start anywhere, and above it somewhere (the kick's rules the
    same)."""
    chosen = planner("analytic", actions="paper")
    ruled = chosen.model.rules.bound.cost
    free = Schema("walks anywhere", tuple(
        row if row.kind == "kick" else ActionSchema.of(row.kind, pre={}, eff={
            p: ANY for p in propositions.NAMES}) for row in chosen.schema.rows))
    anywhere = cost_to_go.of_table(chosen.effects, chosen.config.tolerances, turn_towards=chosen.options.turn_towards,
                                   schema=free)
    assert (np.asarray(ruled.steps) >= np.asarray(anywhere.steps)).all()
    assert (np.asarray(ruled.seconds) >= np.asarray(anywhere.seconds) - 1e-6).all()
    assert (np.asarray(ruled.steps) > np.asarray(anywhere.steps)).mean() > 0.1


def test_packed_seconds_round_down_within_one_unit_and_keep_the_actions():
    """`cost_to_go.pack`: each cell's seconds come back at most one unit lower, never higher (the bound stays a
    lower bound), an unreachable cell's inf as the top code (still at most inf), and the actions exactly."""
    rng = np.random.default_rng(3)
    steps = rng.integers(0, 26, 1000)
    seconds = np.concatenate([rng.uniform(0, 9.1, 999), [np.inf]])
    words, unit = cost_to_go.pack(steps, seconds)
    table = cost_to_go.CostToGo(words=jnp.asarray(words), seconds_unit=jnp.float32(unit), kick_seconds=jnp.float32(0),
                                row_of_action=jnp.zeros(0, jnp.int32), extent=3.0, tolerances=None)
    back = np.asarray(table.seconds, np.float64)
    assert unit == 2.0 ** -12  # the least power of two that codes 9.1 s below the top code
    assert np.all(back[:-1] <= seconds[:-1]) and np.all(seconds[:-1] - back[:-1] < unit)
    assert back[-1] == 65535 * unit and np.array_equal(np.asarray(table.steps), steps)


_BUILD_ONCE = """
import sys, time
from pathlib import Path
import numpy as np
import nao_plan
from nao_plan.layered import cost_to_go
folder = Path(sys.argv[1])
built = []
real_build = cost_to_go.build
def slow_build(*args, **kwargs):  # long enough for the other process to come for the same table meanwhile
    built.append(True)
    time.sleep(2.0)
    return real_build(*args, **kwargs)
cost_to_go.build = slow_build
(folder / f"ready_{sys.argv[2]}").touch()
while not (folder / "go").exists():
    time.sleep(0.01)
table = cost_to_go.of_table(nao_plan.analytic_effects(nao_plan.ACTION_SETS["paper_left"]), nao_plan.Tolerances(),
                            cost_to_go.Grid(cells=24, headings=12), schema=nao_plan.schema.RELAXED)
print(len(built), np.asarray(table.words).tobytes().hex()[:64], int(np.asarray(table.words).sum()))
"""


def test_processes_that_need_the_same_table_at_once_build_it_once(tmp_path):
    """Two processes asking for the same table at the same moment: one builds it (under the cache's lock), the
    other waits and reads what the first wrote; both get the same words."""
    cache = tmp_path / "cache"
    env = dict(os.environ, NAO_PLAN_CACHE=str(cache), JAX_PLATFORMS="cpu")
    procs = [subprocess.Popen([sys.executable, "-c", _BUILD_ONCE, str(tmp_path), str(i)], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in range(2)]
    deadline = time.monotonic() + 300
    while not all((tmp_path / f"ready_{i}").exists() for i in range(2)):
        assert time.monotonic() < deadline and all(p.poll() is None for p in procs), \
            [p.communicate()[1][-2000:] for p in procs if p.poll() is not None]
        time.sleep(0.05)
    (tmp_path / "go").touch()
    outputs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [o[1][-2000:] for o in outputs]
    built, words, total = zip(*(o[0].split() for o in outputs))
    assert sorted(built) == ["0", "1"] and len(set(words)) == 1 and len(set(total)) == 1
    assert len(list(cache.glob("cost_to_go_*.npz"))) == 1


def test_a_saved_table_is_read_back_and_an_unreadable_one_built_again(tmp_path, monkeypatch):
    """The cache's file gives the words of the build; a file that cannot be read is built again and rewritten."""
    monkeypatch.setenv("NAO_PLAN_CACHE", str(tmp_path))
    effects = nao_plan.analytic_effects(nao_plan.ACTION_SETS["paper_left"])
    table = lambda: cost_to_go.of_table(effects, Tolerances(), cost_to_go.Grid(cells=24, headings=12),
                                        schema=RELAXED)
    cost_to_go._cached.cache_clear()
    built = np.asarray(table().words)
    [saved] = tmp_path.glob("cost_to_go_*.npz")
    cost_to_go._cached.cache_clear()
    real_build = cost_to_go.build
    monkeypatch.setattr(cost_to_go, "build", lambda *a, **k: pytest.fail("built again, where the file was there"))
    np.testing.assert_array_equal(np.asarray(table().words), built)
    saved.write_bytes(b"not a table")
    cost_to_go._cached.cache_clear()
    monkeypatch.setattr(cost_to_go, "build", real_build)
    np.testing.assert_array_equal(np.asarray(table().words), built)
    with np.load(saved) as rewritten:
        np.testing.assert_array_equal(rewritten["words"], built)
    cost_to_go._cached.cache_clear()
