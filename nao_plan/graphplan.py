"""The schema as a STRIPS task, and GraphPlan's planning graph over it.

Each proposition becomes two facts, ``P`` and ``not_P``, so that negative
preconditions are plain facts (pyperplan and GraphPlan both want STRIPS).  An
effect left to the geometry (`schema.ANY`) becomes one operator per value it may
take: every transition the geometric search can make is then an operator here.

The planning graph (Blum & Furst; the paper's ref. [9]) alternates fact and
action levels with mutual exclusions.  The first level at which the goal fact
appears is a lower bound on the length of every plan from that state, in this
task and therefore in the geometric search; `goal_levels` tabulates it for the
eight truth assignments of the three propositions.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np

from nao_plan import propositions
from nao_plan.schema import ANY, Schema

GOAL = frozenset({"BallTarg"})
UNREACHABLE = np.iinfo(np.int32).max // 2  # level of a goal the graph never reaches


def fact(prop: str, value: bool) -> str:
    return prop if value else f"not_{prop}"


def state_facts(values) -> frozenset[str]:
    """The facts of a truth assignment [HaBall, BallDir, BallTarg]."""
    return frozenset(fact(p, bool(v)) for p, v in zip(propositions.NAMES, values))


@dataclasses.dataclass(frozen=True)
class Operator:
    name: str
    kind: str
    pre: frozenset[str]
    add: frozenset[str]
    delete: frozenset[str]

    def applicable(self, facts: frozenset[str]) -> bool:
        return self.pre <= facts

    def apply(self, facts: frozenset[str]) -> frozenset[str]:
        return (facts - self.delete) | self.add


def operators(schema: Schema, kinds=None) -> tuple[Operator, ...]:
    """The STRIPS operators of the schema's rows (only the given kinds, if any)."""
    ops = []
    for row in schema.rows:
        if kinds is not None and row.kind not in kinds:
            continue
        fixed = [(p, v) for p, v in row.eff if v is not ANY]
        free = [p for p, v in row.eff if v is ANY]
        for values in itertools.product((True, False), repeat=len(free)):
            eff = fixed + list(zip(free, values))
            suffix = "".join(f"__{p}_{str(v).lower()}" for p, v in zip(free, values))
            ops.append(Operator(
                name=row.kind + suffix, kind=row.kind,
                pre=frozenset(fact(p, v) for p, v in row.pre),
                add=frozenset(fact(p, v) for p, v in eff),
                delete=frozenset(fact(p, not v) for p, v in eff)))
    return tuple(ops)


def _noop(f: str) -> Operator:
    return Operator(f"noop_{f}", "noop", frozenset({f}), frozenset({f}), frozenset())


def goal_level(ops, init: frozenset[str], goal: frozenset[str] = GOAL, max_levels: int = 64) -> int:
    """First level of the planning graph from `init` at which the goal facts appear pairwise non-mutex."""
    facts, fact_mutex = set(init), set()
    for level in range(max_levels + 1):
        if goal <= facts and not any(frozenset(p) in fact_mutex for p in itertools.combinations(goal, 2)):
            return level
        acts = [o for o in ops if o.pre <= facts
                and not any(frozenset(p) in fact_mutex for p in itertools.combinations(o.pre, 2))]
        acts += [_noop(f) for f in sorted(facts)]

        def mutex(a: Operator, b: Operator) -> bool:
            if a.delete & (b.add | b.pre) or b.delete & (a.add | a.pre):
                return True  # inconsistent effects or interference
            return any(frozenset((p, q)) in fact_mutex for p in a.pre for q in b.pre if p != q)  # competing needs

        act_mutex = {frozenset((a.name, b.name)) for a, b in itertools.combinations(acts, 2) if mutex(a, b)}
        achievers: dict[str, list[Operator]] = {}
        for a in acts:
            for f in a.add:
                achievers.setdefault(f, []).append(a)
        new_facts = set(achievers)
        new_mutex = set()
        for p, q in itertools.combinations(sorted(new_facts), 2):
            if all(a.name != b.name and frozenset((a.name, b.name)) in act_mutex
                   for a in achievers[p] for b in achievers[q]):
                new_mutex.add(frozenset((p, q)))
        if new_facts == facts and new_mutex == fact_mutex:
            return UNREACHABLE  # the graph has levelled off without the goal
        facts, fact_mutex = new_facts, new_mutex
    return UNREACHABLE


def state_index(values) -> int:
    """Index of a truth assignment [HaBall, BallDir, BallTarg] in `goal_levels`' table."""
    return sum(int(bool(v)) << i for i, v in enumerate(values))


def goal_levels(schema: Schema, kinds=None) -> np.ndarray:
    """[8] int32: the planning-graph goal level from each truth assignment (index: `state_index`)."""
    ops = operators(schema, kinds)
    table = np.empty(8, np.int32)
    for values in itertools.product((False, True), repeat=3):
        table[state_index(values)] = goal_level(ops, state_facts(values))
    return table
