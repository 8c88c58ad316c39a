"""Export of the symbolic model as STRIPS PDDL (domain) and of a scenario's abstract problem.

The export is the task of `nao_plan.graphplan.operators`: facts ``P`` and
``not-P`` for each proposition, one action per operator.  Any STRIPS planner
reads it (the tests use pyperplan).
"""

from __future__ import annotations

from nao_plan import graphplan, propositions
from nao_plan.schema import Schema


def _name(symbol: str) -> str:
    return symbol.lower().replace("__", "-").replace("_", "-")


def predicate(fact: str) -> str:
    """The PDDL predicate of a fact of `nao_plan.graphplan` (``not_HaBall`` -> ``not-haball``)."""
    return _name(fact)


def action_name(operator: graphplan.Operator) -> str:
    return _name(operator.name)


def domain(schema: Schema, kinds=None) -> str:
    ops = graphplan.operators(schema, kinds)
    facts = [graphplan.fact(p, v) for p in propositions.NAMES for v in (True, False)]
    lines = [f"(define (domain nao-soccer-{_name(schema.name)})", "  (:requirements :strips)",
             "  (:predicates " + " ".join(f"({predicate(f)})" for f in facts) + ")"]
    for op in ops:
        conj = lambda fs: "(and " + " ".join(f"({predicate(f)})" for f in sorted(fs)) + ")"
        effect = " ".join([f"({predicate(f)})" for f in sorted(op.add)]
                          + [f"(not ({predicate(f)}))" for f in sorted(op.delete)])
        lines += [f"  (:action {action_name(op)}", "    :parameters ()", f"    :precondition {conj(op.pre)}",
                  f"    :effect (and {effect}))"]
    lines.append(")")
    return "\n".join(lines) + "\n"


def problem(schema: Schema, initial, name: str = "scenario") -> str:
    """The abstract problem from a truth assignment [HaBall, BallDir, BallTarg] to BallTarg."""
    init = " ".join(f"({predicate(f)})" for f in sorted(graphplan.state_facts(initial)))
    goal = " ".join(f"({predicate(f)})" for f in sorted(graphplan.GOAL))
    return (f"(define (problem {_name(name)}) (:domain nao-soccer-{_name(schema.name)})\n"
            f"  (:init {init})\n  (:goal (and {goal})))\n")
