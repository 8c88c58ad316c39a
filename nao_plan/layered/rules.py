"""What every successor is judged by, whichever model made it: the schema's preconditions and effects per action,
which actions kick, the bound, and the pace of the beam's estimate."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from nao_plan.effects import EffectModel
from nao_plan.layered import heuristic
from nao_plan.layered.bound import Bound, Reach, make_bound
from nao_plan.layered.cost_to_go import CostToGo
from nao_plan.layered.types import pytree_dataclass
from nao_plan.schema import Schema


@pytree_dataclass
class Rules:
    """The symbolic model of A actions as device arrays."""

    pre_mask: jax.Array  # [A, P] bool: the precondition constrains this proposition
    pre_value: jax.Array  # [A, P] bool: to this value
    eff_code: jax.Array  # [A, P] int32: schema.KEEP, SET_FALSE, SET_TRUE or FREE
    is_kick: jax.Array  # [A] bool
    bound: Bound
    pace: jax.Array  # [3] the beam's estimate's speeds (`heuristic.pace`)


def make_rules(effects: EffectModel, schema: Schema, reach: Reach | None = None, cost: CostToGo | None = None
               ) -> Rules:
    """The rules of `effects`' actions under `schema`; the bound from `reach` (default: the table's own means) and
    `cost` (see `make_bound`)."""
    compiled = schema.compile(effects)  # raises on a schema without a row for one of the kinds
    return Rules(pre_mask=jnp.asarray(compiled.pre_mask), pre_value=jnp.asarray(compiled.pre_value),
                 eff_code=jnp.asarray(compiled.eff_code), is_kick=jnp.asarray([k == "kick" for k in effects.kinds]),
                 bound=make_bound(Reach.of_table(effects) if reach is None else reach, schema, effects.kinds, cost),
                 pace=jnp.asarray(heuristic.pace(effects)))


def applicable(rules: Rules, props) -> jax.Array:
    """[A, N] bool: whether each action's preconditions hold at each node (`props` [N, P])."""
    holds = ~rules.pre_mask[:, None, :] | (props[None, :, :] == rules.pre_value[:, None, :])
    return jnp.all(holds, axis=-1)
