"""nao_plan: a JAX-vectorised batch motion planner for a NAO humanoid playing soccer.

It finds the fastest sequence of motion primitives (straight walk, curve walks
of fixed radii, turn in place, kick) that brings the robot to the ball and
kicks the ball to a target, after Shafii et al., "Humanoid Soccer Robot Motion
Planning using GraphPlan".  Each depth layer of the search tree is one
vectorised array; many scenarios are planned in one call.
"""

from nao_plan.compiled_iddfs import CompiledIDDFS
from nao_plan.effects import ACTION_SETS, PRIMITIVES, TABLES, EffectModel, Sequels, action_set, analytic_effects, \
    named_table, primitive, vary
from nao_plan.planner import Plan, PlanBatch, Planner, PlannerConfig, Step, default_effects, plan, use_cpu_cores
from nao_plan.propositions import Tolerances
from nao_plan.reference import Reference
from nao_plan.scenario import Field, Scenario, ScenarioBatch, random_scenarios
from nao_plan.schema import ANY, PAPER, RELAXATIONS, RELAXED, ActionSchema, Schema
from nao_plan.layered import Pruning, SearchOptions, SearchResult, make_model, search

__all__ = [
    "ACTION_SETS", "ANY", "ActionSchema", "CompiledIDDFS", "EffectModel", "Field", "PAPER", "PRIMITIVES", "Plan", "PlanBatch",
    "Planner", "PlannerConfig", "Pruning", "RELAXATIONS", "RELAXED", "Reference", "Scenario", "ScenarioBatch", "Schema",
    "SearchOptions", "SearchResult", "Step", "Tolerances", "action_set", "analytic_effects", "default_effects",
    "make_model", "named_table", "plan", "primitive", "random_scenarios", "search", "Sequels", "TABLES", "use_cpu_cores",
    "vary",
]
