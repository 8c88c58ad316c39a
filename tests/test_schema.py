import itertools

import pytest

import nao_plan
from nao_plan import ANY, PAPER, RELAXED, graphplan, pddl
from nao_plan.schema import ActionSchema, Schema


def test_paper_schema_is_table_one():
    rows = {r.kind: (dict(r.pre), dict(r.eff)) for r in PAPER.rows}
    F, T = False, True
    assert rows["straight"] == ({"HaBall": F, "BallDir": T, "BallTarg": F}, {"HaBall": T, "BallDir": T, "BallTarg": F})
    assert rows["curve"] == ({"HaBall": F, "BallDir": F, "BallTarg": F}, {"HaBall": ANY, "BallDir": T, "BallTarg": F})
    assert rows["turn"] == ({"BallDir": F, "BallTarg": F}, {"BallDir": T, "BallTarg": F})
    assert rows["kick"] == ({"HaBall": T, "BallDir": T, "BallTarg": F}, {"HaBall": F, "BallDir": T, "BallTarg": T})


def test_every_relaxation_is_documented():
    changed = [r.kind for r in RELAXED.rows if r.kind in {p.kind for p in PAPER.rows} and r != PAPER.row(r.kind)]
    assert set(changed) == {"straight", "curve", "turn"}
    for kind in changed + ["side", "backward"]:
        assert any(text.startswith(kind) or f", {kind}" in text.split(":")[0] for text in nao_plan.RELAXATIONS), kind


def test_schema_rows_are_validated():
    with pytest.raises(ValueError, match="unknown proposition"):
        ActionSchema.of("kick", pre={"HasBall": True}, eff={})
    with pytest.raises(ValueError, match=r"schema\[kick\]\.eff\[BallTarg\]"):
        ActionSchema.of("kick", pre={}, eff={"BallTarg": "yes"})
    with pytest.raises(ValueError, match="has no row for kind 'backward'.*used by action 'backward'"):
        nao_plan.Planner(config=nao_plan.PlannerConfig(actions="full", schema="paper"))


def test_planning_graph_levels():
    idx = graphplan.state_index
    for schema in (PAPER, RELAXED):
        levels = graphplan.goal_levels(schema)
        assert levels[idx((True, True, False))] == 1  # kick
        assert levels[idx((False, True, False))] == 2  # walk to the ball, kick
        assert levels[idx((False, False, True))] == 0
    # A schema whose kick can never apply: the graph levels off without the goal.
    no_kick = Schema("stuck", (ActionSchema.of("kick", pre={"HaBall": True, "BallDir": True}, eff={"BallTarg": True}),
                               ActionSchema.of("turn", pre={}, eff={"BallDir": ANY})))
    assert graphplan.goal_levels(no_kick)[idx((False, False, False))] == graphplan.UNREACHABLE


def test_planning_graph_level_is_below_the_shortest_symbolic_plan():
    # Breadth-first search over the 8 symbolic states gives the true shortest plan; the graph must not exceed it.
    for schema in (PAPER, RELAXED):
        ops = graphplan.operators(schema)
        levels = graphplan.goal_levels(schema)
        for values in itertools.product((False, True), repeat=3):
            frontier, seen, depth, shortest = {graphplan.state_facts(values)}, set(), 0, None
            while frontier and shortest is None:
                if any("BallTarg" in s for s in frontier):
                    shortest = depth
                    break
                seen |= frontier
                frontier = {o.apply(s) for s in frontier for o in ops if o.applicable(s)} - seen
                depth += 1
            if shortest is not None:
                assert levels[graphplan.state_index(values)] <= shortest


def _pyperplan(tmp_path, schema, initial):
    parser_mod = pytest.importorskip("pyperplan.pddl.parser")
    from pyperplan import grounding
    from pyperplan.search import breadth_first_search
    (tmp_path / "domain.pddl").write_text(pddl.domain(schema))
    (tmp_path / "problem.pddl").write_text(pddl.problem(schema, initial))
    parser = parser_mod.Parser(str(tmp_path / "domain.pddl"), str(tmp_path / "problem.pddl"))
    task = grounding.ground(parser.parse_problem(parser.parse_domain()))
    return task, breadth_first_search(task)


@pytest.mark.parametrize("schema", [PAPER, RELAXED], ids=lambda s: s.name)
def test_pyperplan_parses_the_export_and_agrees_with_the_planner(tmp_path, schema):
    # One straight walk of 0.6 m puts the ball 0.25 m ahead, in the kick zone: both schemas plan it.
    scenario = nao_plan.Scenario(robot=(-0.85, 0.0, 0.0), ball=(0.0, 0.0), target=(5.0, 0.0))
    plan = nao_plan.plan(scenario, "analytic", schema=schema.name, depth=6, capacity=512)
    assert plan.status == "planned", plan
    start = {k: v for k, v in zip(nao_plan.propositions.NAMES, (False, True, False))}
    task, pyperplan_plan = _pyperplan(tmp_path, schema, tuple(start.values()))
    assert pyperplan_plan is not None
    assert len(pyperplan_plan) == graphplan.goal_levels(schema)[graphplan.state_index(tuple(start.values()))]
    # The planner's geometric plan, read as symbolic operators by the propositions it predicts, is a plan of the
    # exported task: pyperplan's grounded operators accept every step and reach the goal.
    by_name = {op.name.strip("()"): op for op in task.operators}
    state = task.initial_state
    props = start
    for step in plan.steps:
        kind = nao_plan.PRIMITIVES[step.action].kind
        row = schema.row(kind)
        free = [p for p, v in row.eff if v is ANY]
        suffix = "".join(f"__{p}_{str(step.propositions[p]).lower()}" for p in free)
        op = by_name[pddl.action_name(graphplan.Operator(kind + suffix, kind, frozenset(), frozenset(), frozenset()))]
        assert op.applicable(state), (step, props)
        state = op.apply(state)
        props = step.propositions
    assert task.goal_reached(state)
    assert len(plan.steps) >= len(pyperplan_plan)
