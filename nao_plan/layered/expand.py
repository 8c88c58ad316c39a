"""Expansion: every action applied to every node of a layer, the successors judged by the rules.

The successor model says where each action takes each node (`Successors`); what follows is the same for every
model: the propositions evaluated on the successor's pose and ball, the schema's preconditions and guaranteed
effects, the obstacles along the robot's path and the kicked ball's, and the bound.  The successors come out as
[R, N] arrays, a row per action, written by a loop over the rows, because its outputs are arrays in memory: XLA on
a CPU otherwise fuses each successor's arithmetic into every consumer of its results and recomputes it there
(about four times the work).  With the two-way reading a row holds a mirrored pair of turning actions, each node's
side picking one (`Rules.two_way_rows`; `Expansion.action` says which): the other would be masked.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from nao_plan import geometry, propositions
from nao_plan.layered import heuristic
from nao_plan.layered.bound import actions_to_go, has_table, seconds_to_go
from nao_plan.layered.rules import Rules, side_of, turns_towards
from nao_plan.layered.types import BIG, NO_ACTION, Layer, Nodes, Problem, SearchOptions, Successors
from nao_plan.schema import FREE, KEEP, SET_TRUE


class Expansion(NamedTuple):
    """A layer's successors, [R, N] each (row-major: row r holds its action applied to every slot); [R] where the
    model gives one value per action."""

    x: jax.Array
    y: jax.Array
    theta: jax.Array
    turn_cos: jax.Array  # [R, N] or [R]: the heading change's cosine
    turn_sin: jax.Array  # [R, N] or [R]
    ball_x: jax.Array
    ball_y: jax.Array
    ha: jax.Array  # bool, HaBall
    dr: jax.Array  # bool, BallDir
    tg: jax.Array  # bool, BallTarg
    allowed: jax.Array  # bool: a successor of the model that the rules allow
    priority: jax.Array  # int32: depth plus bound; BIG where not allowed
    # float32: elapsed plus the bound on the seconds to go (`bound.seconds_to_go`), for a model with the tabulated
    # bound; else None (the capacity then keeps in pool order and an answer is proven by its actions alone)
    seconds: jax.Array | None
    duration: jax.Array  # [R, N] or [R] s
    rank: jax.Array | None  # float32: depth plus the beam's estimate (`SearchOptions.beam`), else None
    # int32 [R, N]: the action of each successor where a row holds a mirrored pair (`Rules.two_way_rows`); None where
    # row r is action r
    action: jax.Array | None

    def per_successor(self, field: str, node=None, row=None):
        """`field` [R, N] (broadcast from [R] where per row); at (`row`, `node`) if given."""
        value = getattr(self, field)
        if row is None:
            return value if value.ndim == 2 else jnp.broadcast_to(value[:, None], self.x.shape)
        return value[row, node] if value.ndim == 2 else value[row]


def _action_rules(rules: Rules) -> dict:
    """The rules per action, [A] each, split by proposition so that every array of the scan's step is [N]."""
    rows = dict(is_kick=rules.is_kick, turn_side=rules.turn_side,
                index=jnp.arange(rules.is_kick.shape[0], dtype=jnp.int32))
    for p in range(rules.pre_mask.shape[1]):
        rows[f"pre_mask{p}"], rows[f"pre_value{p}"] = rules.pre_mask[:, p], rules.pre_value[:, p]
        rows[f"eff_code{p}"] = rules.eff_code[:, p]
    return rows


def _ball_gap(nodes: Nodes, succ: Successors):
    """[N] the least distance of each node's ball from the robot's centre along the walk's path (the segments from
    the node's pose through the path's points)."""
    xs = jnp.concatenate([nodes.x[:, None], succ.path_x], 1)  # [N, S + 1]
    ys = jnp.concatenate([nodes.y[:, None], succ.path_y], 1)
    ball = jnp.stack([nodes.ball_x, nodes.ball_y], -1)  # [N, 2]
    starts, ends = jnp.stack([xs[:, :-1], ys[:, :-1]], -1), jnp.stack([xs[:, 1:], ys[:, 1:]], -1)  # [N, S, 2]
    gaps = jax.vmap(jax.vmap(geometry.segment_distance, (0, 0, None)))(starts, ends, ball)  # [N, S]
    return gaps.min(1)


def _judge(rules: Rules, options: SearchOptions, nodes: Nodes, expanding, obstacles, to_target, succ: Successors,
           act: dict, kick: bool, walks_move_ball: bool, side):
    """The successors of one action ([N] each): propositions, whether the rules allow each, its bounds on the actions
    and the seconds to go and (for `SearchOptions.beam`) its estimate.  `obstacles`: (x, y, radius) [N, K] each, of
    the node's scenario."""
    tol = options.tolerances
    # The successor's heading by rotation: no trigonometric call per node.
    cos = nodes.cos * succ.turn_cos - nodes.sin * succ.turn_sin
    sin = nodes.sin * succ.turn_cos + nodes.cos * succ.turn_sin
    tx, ty = nodes.target_x, nodes.target_y
    if kick or to_target is None:  # the ball may have moved
        to_target = propositions.ball_to_target(succ.ball_x, succ.ball_y, tx, ty)
    new_props = propositions.evaluate(succ.x, succ.y, cos, sin, succ.ball_x, succ.ball_y, tx, ty, tol, to_target)
    allowed = expanding & succ.done
    if side is not None:  # the two-way reading: a turning action only towards the node's side, else masked
        allowed &= turns_towards(act["turn_side"], side)
    for p, (old, new) in enumerate(zip((nodes.ha, nodes.dr, nodes.tg), new_props)):
        allowed &= ~act[f"pre_mask{p}"] | (old == act[f"pre_value{p}"])
        code = act[f"eff_code{p}"]
        # KEEP: unchanged; SET_*: the guaranteed value; FREE: the geometry decides.
        allowed &= (code == FREE) | (new == jnp.where(code == KEEP, old, code == SET_TRUE))

    ox, oy, radius = obstacles
    active = radius > 0  # radius 0 pads a batch to a common obstacle count
    gaps_sq = (jnp.square(succ.path_x[:, :, None] - ox[:, None, :])
               + jnp.square(succ.path_y[:, :, None] - oy[:, None, :]))  # [N, S, K]
    allowed &= jnp.all(~active[:, None, :] | (gaps_sq > jnp.square(radius[:, None, :] + tol.robot_radius)), (1, 2))
    if not kick and tol.ball_clearance > 0 and not walks_move_ball:  # a walk must not run into the ball
        allowed &= _ball_gap(nodes, succ) >= jnp.minimum(tol.ball_clearance, geometry.norm(
            nodes.ball_x - nodes.x, nodes.ball_y - nodes.y))
    if kick:  # and the ball's path
        start = jnp.stack([nodes.ball_x, nodes.ball_y], -1)
        end = jnp.stack([succ.ball_x, succ.ball_y], -1)
        ball_gaps = jax.vmap(jax.vmap(geometry.segment_distance, (None, None, 0)))(start, end, jnp.stack([ox, oy], -1))
        allowed &= jnp.all(~active | (ball_gaps > radius + tol.ball_radius), 1)
    # The successor's row of the tabulated bound: the action's (with sequels, what its next walk follows); [N] where
    # each node's side picks its action.
    row = rules.bound.cost.row_of_action[act["index"]] if has_table(rules.bound, options) else None
    row_axis = None if row is None or row.ndim == 0 else 0
    bound = jax.vmap(actions_to_go, (None, None) + (0,) * 11 + (row_axis,))(
        rules.bound, options, succ.x, succ.y, cos, sin, succ.ball_x, succ.ball_y, to_target[1],
        to_target[2], *new_props, row)
    seconds = jax.vmap(seconds_to_go, (None, None) + (0,) * 9 + (row_axis,))(
        rules.bound, options, succ.x, succ.y, cos, sin, succ.ball_x, succ.ball_y, to_target[1], to_target[2],
        new_props[2], row) if has_table(rules.bound, options) else None
    estimate = (heuristic.actions_estimate(rules.pace, options, succ.x, succ.y, cos, sin, succ.ball_x, succ.ball_y,
                                           to_target[1], to_target[2], new_props[2]) if options.beam else None)
    return new_props, allowed, bound, seconds, estimate


def expand(model, options: SearchOptions, problems: Problem, layer: Layer, expanding, d, inputs) -> Expansion:
    """The successors of every slot of `layer` at depth `d` by every action of `model` ([R, N] arrays).

    `expanding` [N]: the slots whose successors are wanted (valid, of a scenario still searching); `inputs`: the
    model's per-action inputs, a pytree with a leading [A] axis (`model.action_inputs()` for the table model).
    """
    batch = problems.robot.shape[0]
    of = jnp.minimum(jnp.where(layer.valid, layer.scenario, batch), batch - 1)  # a gather index for every slot
    previous = (jnp.full(layer.valid.shape, NO_ACTION, jnp.int32) if problems.previous is None
                else problems.previous[of])
    nodes = Nodes.of(layer, problems.target[of], previous)
    obstacles = tuple(problems.obstacles[of][..., i] for i in range(3))  # [N, K] each
    # A model whose walks leave the ball where it is: their successors reuse the node's ball terms.
    to_target = None if model.walks_move_ball else propositions.ball_to_target(
        nodes.ball_x, nodes.ball_y, nodes.target_x, nodes.target_y)
    side = side_of(nodes.x, nodes.y, nodes.cos, nodes.sin, nodes.ball_x, nodes.ball_y, nodes.target_x,
                   nodes.target_y, options.tolerances) if options.turn_towards else None
    pairs = model.rules.two_way_rows if options.turn_towards else ()
    paired = any(a != b for a, b in pairs)  # else a row per action
    on_left = None if side is None else side > 0
    per_node = lambda v: jnp.broadcast_to(v, nodes.x.shape)

    def judged(succ, act, kick: bool):
        props, allowed, bound, to_go, estimate = _judge(model.rules, options, nodes, expanding, obstacles, to_target,
                                                        succ, act, kick, model.walks_move_ball, side)
        # Where rows hold pairs, every branch's per-row values are per node, as a pair's are.
        widen = per_node if paired else (lambda v: v)
        # Depth plus bound; BIG where the rules forbid the successor.  The scan's only output that needs the bound: a
        # second one (whether it is kept) would have XLA compute the bound twice.
        return Expansion(x=succ.x, y=succ.y, theta=succ.theta, turn_cos=widen(succ.turn_cos),
                         turn_sin=widen(succ.turn_sin), ball_x=succ.ball_x, ball_y=succ.ball_y, ha=props[0],
                         dr=props[1], tg=props[2], allowed=allowed, priority=jnp.where(allowed, d + 1 + bound, BIG),
                         seconds=None if to_go is None else layer.elapsed + succ.duration + to_go,
                         duration=widen(succ.duration), rank=None if estimate is None else d + 1 + estimate,
                         action=per_node(act["index"]) if paired else None)

    def row_of(xs):
        (act, model_inputs), (mirror_act, mirror_inputs), is_pair = xs
        single = lambda kick: judged(model.successors(nodes, model_inputs, kick, options), act, kick)

        def pair():  # a left-turning action and its mirror: each node's side picks one, a walk of either
            def pick(left, right):  # per node: [N] from scalars, [N, ...] from [N, ...]
                trailing = max(jnp.ndim(left), jnp.ndim(right), 1) - 1
                return jnp.where(on_left.reshape(on_left.shape + (1,) * trailing), left, right)

            succ = jax.tree.map(pick, model.successors(nodes, model_inputs, False, options),
                                model.successors(nodes, mirror_inputs, False, options))
            return judged(succ, jax.tree.map(pick, act, mirror_act), False)

        # One branch runs per row: a walk's skips the kicked ball's arithmetic, a single action its mirror's.
        branches = [lambda: single(False), lambda: single(True)] + ([pair] if paired else [])
        return jax.lax.switch(jnp.where(is_pair, 2, act["is_kick"].astype(jnp.int32)), branches)

    per_action = (_action_rules(model.rules), inputs)
    rows = lambda member: jax.tree.map(lambda v: v[jnp.asarray([p[member] for p in pairs])], per_action)
    xs = ((rows(0), rows(1), jnp.asarray([a != b for a, b in pairs])) if paired
          else (per_action, per_action, jnp.zeros(model.rules.is_kick.shape[0], bool)))
    count = len(pairs) if paired else model.rules.is_kick.shape[0]  # rows
    at = lambda r: jax.tree.map(lambda v: v[r], xs)

    def one_row(r, expansion):
        return jax.tree.map(lambda out, v: jax.lax.dynamic_update_index_in_dim(out, v, r, 0), expansion,
                            row_of(at(r)))

    # The rows' arrays start uninitialised (a GPU's allocation, no fill), where a scan's zero-filled outputs cost a
    # GPU a copy of every [R, N] array a layer: 12 % of a batch call on an H100.
    empty = jax.tree.map(lambda s: jax.lax.empty((count,) + s.shape, s.dtype), jax.eval_shape(lambda: row_of(at(0))))
    return jax.lax.fori_loop(0, count, one_row, empty)
