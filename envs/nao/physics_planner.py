"""The physics planner: `Planner`'s interface (`plan`, `plan_batch`, `check`), its search tree rolled out in physics.

Where the table planner composes each node's pose with an effect table, this one carries each node's whole
physical state and builds every layer by rolling out the actions from it (`physics_search`), in MuJoCo's C
engine across the cores (`engine="c"`, the choice on a CPU) or in MJX (`engine="mjx"`, for a GPU).  What it proves
is what the physics does: its plans' predicted poses are where the rollouts took the robot, and its goals are kicks
whose ball reached the target in physics.  It costs seconds a plan on a CPU where the table planner costs
milliseconds; see the README for when to use which.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from nao_plan import layered
from nao_plan import schema as schema_lib
from nao_plan.effects import EffectModel, check_primitives, table_for
from nao_plan.envs.nao import physics_search, rollouts
from nao_plan.planner import WIDENING, Plan, PlanBatch, PlannerConfig, log_survival_rates, plan_arrays, search_options
from nao_plan.propositions import Tolerances
from nao_plan.scenario import Scenario, ScenarioBatch, as_batch, validate

# How the physics planner searches unless told otherwise: the full action set (the paper's six read one way),
# 16 nodes per layer and scenario (each costs a rollout of every action: on a 2-core CPU a layer of 16 x 16 one-second
# rollouts takes about 3 s), the kick zone from 0.15 m (a nearer ball touches the feet on the approach, see
# `execute.EXECUTION_CONFIG`), depth 10, one scenario per batch call.
PHYSICS_CONFIG = PlannerConfig(actions="full", capacity=16, pool=0, probe=0, widen_to=None,
                               tolerances=Tolerances(kick_near=0.15), chunk=64)
_plan_arrays = jax.jit(plan_arrays)  # one compile, where its operations one by one compile dozens


class PhysicsPlanner:
    """A configuration, the calibrated effect table (for the primitives' names, kinds and the bound's premises) and
    a rollout engine, checked once."""

    def __init__(self, config: PlannerConfig = PHYSICS_CONFIG, engine: str | rollouts.CEngine | rollouts.MjxEngine
                 = "c", effects: EffectModel | None = None):
        """`engine`: 'c' (MuJoCo's C engine on every core), 'mjx', or an engine of `rollouts`; `effects`: the table
        whose walking primitives' spread bounds what a primitive can do (default: the shipped calibration)."""
        # None: the default, which for this planner is none shared and no probe.
        if config.pool is not None and 0 < config.pool < config.capacity:
            raise ValueError(f"pool: must be 0 (none shared), None or >= capacity ({config.capacity}) for the physics "
                             f"planner, which gives every scenario room for its capacity (got {config.pool})")
        if config.probe is not None and 0 < config.probe < config.capacity:
            raise ValueError(f"probe: must be 0 (none), or at or above the capacity ({config.capacity}), for the "
                             f"physics planner, whose one beam search has no probe before it (got {config.probe})")
        if config.widen_to is not None and config.widen_to > config.capacity:
            raise ValueError(f"widen_to: must be None or <= capacity ({config.capacity}) for the physics planner, "
                             f"whose beam truncates every answer (widening would roll out each layer again "
                             f"{WIDENING}x as wide) (got {config.widen_to})")
        self.effects = table_for(effects, config.action_names())
        check_primitives(self.effects.names, "actions")  # the motion controller runs what `primitive` knows
        if isinstance(engine, str) and engine not in ("c", "mjx"):
            raise ValueError(f"engine: must be 'c', 'mjx' or a rollout engine (got {engine!r})")
        self.config = config
        self.chunk = config.chunk if config.chunk is not None else PHYSICS_CONFIG.chunk  # None: the default's
        self.schema = schema_lib.get(config.schema)
        # Its capacities cut deep into every layer: a beam, guided by the estimate of the actions still needed.
        self.options = dataclasses.replace(search_options(config), beam=True)
        self.reach = physics_search.physics_reach(self.effects)
        self.model = physics_search.PhysicsModel(layered.make_rules(self.effects, self.schema, self.reach))
        # A kick whose ball misses the target is followed to rest only where the schema lets a kick miss.
        kick_targ = dict(self.schema.row("kick").eff).get("BallTarg")
        self._follow_misses = kick_targ is not True
        self._log_survival = log_survival_rates(self.effects)
        if engine == "c":
            engine = rollouts.CEngine()
        elif engine == "mjx":
            engine = rollouts.MjxEngine()
        self.engine = engine

    def check(self, scenarios) -> ScenarioBatch:
        batch = as_batch(scenarios)
        tol = self.config.tolerances
        validate(batch, self.config.field, tol.target_radius, tol.robot_radius)
        return batch

    def plan(self, scenario, progress=None):
        """A `Plan` for a `Scenario`; a `PlanBatch` for a batch or a list of them."""
        if isinstance(scenario, Scenario):
            return self.plan_batch(scenario, progress)[0]
        return self.plan_batch(scenario, progress)

    def plan_batch(self, scenarios, progress=None) -> PlanBatch:
        """Plan every scenario, each from its robot standing at its pose (as `execute` starts it), in calls of
        `chunk` scenarios; `progress(physics_search.LayerCost)` after each layer of each call."""
        batch = self.check(scenarios)
        parts = []
        for start in range(0, len(batch), self.chunk):
            part = batch.slice(start, start + self.chunk)
            robots = self.engine.standing(part.robot, part.ball)
            parts.append(self._search(part, robots, progress))
        return PlanBatch.concatenate(parts)

    def plan_from(self, scenario: Scenario, robots: rollouts.Robots, progress=None) -> Plan:
        """A `Plan` from a robot's state in physics (`robots`, one row: the world as it is, its ball where
        `scenario` says), e.g. to re-plan while a plan executes; `scenario.robot` is the robot's measured pose."""
        return self._search(self.check(scenario), robots, progress)[0]

    def _search(self, batch: ScenarioBatch, robots: rollouts.Robots, progress) -> PlanBatch:
        problems = layered.Problem(robot=jnp.asarray(batch.robot), ball=jnp.asarray(batch.ball),
                                   target=jnp.asarray(batch.target), obstacles=jnp.asarray(batch.obstacles))
        searched = physics_search.search(
            self.engine, self.model, problems, robots, self.effects.names, self.effects.kinds, self.reach,
            depth=self.config.depth, capacity=self.config.capacity, options=self.options,
            follow_misses=self._follow_misses, progress=progress)
        arrays = jax.device_get(_plan_arrays(searched.result, self._log_survival))
        return PlanBatch(self.effects.names, start=batch.robot, falls=searched.falls.astype(np.int32),
                         feet=searched.feet, **{k: np.asarray(v) for k, v in arrays.items()})

