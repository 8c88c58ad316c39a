"""What every successor is judged by, whichever model made it: the schema's preconditions and effects per action,
which actions kick, which way each turns (`towards_side`), the bound, and the pace of the beam's estimate."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from nao_plan import propositions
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
    # [A] int32: +1 a curve or turn to the left (its mean heading change > 0), -1 to the right, 0 any other action
    turn_side: jax.Array
    bound: Bound
    pace: jax.Array  # [3] the beam's estimate's speeds (`heuristic.pace`)
    # Static: the rows of the two-way expansion (`SearchOptions.turn_towards`), each the action it applies at a node
    # whose side is left and the one at a node whose side is right (`two_way_rows`).  At any node one action of a
    # mirrored pair applies, so the pair as one row is judged and selected over as one action (its successors are
    # computed for both, then picked): 6 rows for the paper set's 10.
    two_way_rows: tuple = dataclasses.field(default=(), metadata=dict(static=True))


def make_rules(effects: EffectModel, schema: Schema, reach: Reach | None = None, cost: CostToGo | None = None
               ) -> Rules:
    """The rules of `effects`' actions under `schema`; the bound from `reach` (default: the table's own means) and
    `cost` (see `make_bound`)."""
    compiled = schema.compile(effects)  # raises on a schema without a row for one of the kinds
    return Rules(pre_mask=jnp.asarray(compiled.pre_mask), pre_value=jnp.asarray(compiled.pre_value),
                 eff_code=jnp.asarray(compiled.eff_code), is_kick=jnp.asarray([k == "kick" for k in effects.kinds]),
                 turn_side=jnp.asarray(effects.turn_sides()),
                 bound=make_bound(Reach.of_table(effects) if reach is None else reach, schema, effects.kinds, cost),
                 pace=jnp.asarray(heuristic.pace(effects)),
                 two_way_rows=two_way_rows(effects.names, effects.turn_sides()))


def two_way_rows(names, sides) -> tuple[tuple[int, int], ...]:
    """`Rules.two_way_rows` of actions `names` turning to `sides` ([A], `EffectModel.turn_sides`): each left-turning
    action with the right-turning one of the mirrored name ('right' for 'left'), every other action alone, in the
    order of each row's lower action; every action alone where that order would change a node's order of actions (a
    tie between successors goes to the lower action)."""
    index = {name: a for a, name in enumerate(names)}
    mirror = {a: index[name.replace("left", "right")] for a, name in enumerate(names)
              if sides[a] == 1 and sides[index.get(name.replace("left", "right"), a)] == -1}
    paired = set(mirror) | set(mirror.values())
    rows = sorted([(a, b) for a, b in mirror.items()] + [(a, a) for a in range(len(names)) if a not in paired],
                  key=min)
    if any(np.any(np.diff([row[side] for row in rows]) <= 0) for side in (0, 1)):
        return tuple((a, a) for a in range(len(names)))
    return tuple(rows)


def towards_side(x, y, c, s, bx, by, ux, uy, tol):
    """The side (+1 left, -1 right; scalars) the geometry asks a robot at (x, y) heading (c, s) to turn to, the ball at
    (bx, by), (ux, uy) the direction from it to the target: towards the centre of the disc of kick poses
    (`Tolerances.kick_disc`) while outside it, towards the kick's direction inside it (left where straight ahead)."""
    kx, ky = bx - tol.kick_centre * ux - x, by - tol.kick_centre * uy - y
    outside = kx * kx + ky * ky > tol.kick_disc ** 2
    cross = jnp.where(outside, c * ky - s * kx, c * uy - s * ux)
    return jnp.where(cross >= 0, 1, -1).astype(jnp.int32)


def side_of(x, y, c, s, bx, by, tx, ty, tol):
    """`towards_side` of robots at (x, y) heading (c, s), their balls at (bx, by) and targets at (tx, ty)."""
    _, ux, uy = propositions.ball_to_target(bx, by, tx, ty)
    return towards_side(x, y, c, s, bx, by, ux, uy, tol)


def turns_towards(turn_side, side):
    """What the two-way reading allows (broadcast): an action of `turn_side` (`Rules.turn_side`) at a node of `side`:
    every action that does not turn, and those that turn towards the side."""
    return (turn_side == 0) | (turn_side == side)


def turns_allowed(rules: Rules, side) -> jax.Array:
    """[A, N] bool: `turns_towards` of every action at nodes of `side` [N]."""
    return turns_towards(rules.turn_side[:, None], side[None, :])


def applicable(rules: Rules, props) -> jax.Array:
    """[A, N] bool: whether each action's preconditions hold at each node (`props` [N, P])."""
    holds = ~rules.pre_mask[:, None, :] | (props[None, :, :] == rules.pre_value[:, None, :])
    return jnp.all(holds, axis=-1)
