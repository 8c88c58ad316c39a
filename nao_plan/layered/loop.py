"""The loop over layers: the root, one layer at a time until every scenario has its goal layer or the depth limit,
and the plans read back through the parents.

`search` runs the whole loop as one `lax.while_loop`, for a successor model that JAX can trace (the table
model).  A model that rolls its layers out elsewhere (MuJoCo's C engine on the host, say) drives the same
stages itself, a layer at a time: `root`, `expand_and_select`, `advance` and `result` (see `nao_plan.envs`).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from nao_plan import geometry, propositions
from nao_plan.layered.expand import expand
from nao_plan.layered.select import Dropped, Selection, select
from nao_plan.layered.types import MAX_DEPTH, NO_ACTION, NO_PARENT, NO_SCENARIO, TREE_FIELDS, Layer, Problem, \
    SearchOptions, SearchResult, TIE_SECONDS, Tree
from nao_plan.propositions import BALL_TARG

_SHRINK = 4  # a layer whose nodes fit into 1 / _SHRINK of the pool is expanded from that part alone


class Carry(NamedTuple):
    """The loop's state after `d` layers."""

    d: jax.Array  # [] int32: layers searched
    tree: Tree  # [D+1, N] the layers so far (the rest invalid)
    layer: Layer  # [N] layer d
    searching: jax.Array  # [B] bool: no goal yet, nodes left and d below the depth limit
    found: jax.Array  # [B] bool
    found_at: jax.Array  # [B] int32: the goal layer
    goal_slot: jax.Array  # [B] int32: the best goal's slot in it
    dropped: Dropped  # [B] what was dropped (capacity or pool)
    pool_dropped: Dropped  # [B] what was dropped for lack of pool room alone
    expanded: jax.Array  # [B] int32
    generated: jax.Array  # [B] int32
    deepest: jax.Array  # [B] int32: the deepest layer holding a node of the scenario


def _check(batch: int, depth: int, capacity, pool: int) -> None:
    if not 1 <= depth <= MAX_DEPTH:
        raise ValueError(f"depth: must be in [1, {MAX_DEPTH}] (got {depth})")
    if not isinstance(capacity, jax.Array) and capacity < 1:  # a traced capacity is the caller's to check
        raise ValueError(f"capacity: must be >= 1 (got {capacity})")
    if pool < batch:
        raise ValueError(f"pool: must be >= the batch size {batch}, one slot per scenario's start (got {pool})")


def _root_layer(problems: Problem, options: SearchOptions, pool: int) -> Layer:
    """Layer 0: scenario b's start in slot b."""
    batch = problems.robot.shape[0]

    def one(problem):
        x, y, th = problem.robot[0], problem.robot[1], geometry.wrap_angle(problem.robot[2])
        props = propositions.evaluate(x, y, jnp.cos(th), jnp.sin(th), problem.ball[0], problem.ball[1],
                                      problem.target[0], problem.target[1], options.tolerances)
        return jnp.stack([x, y, th]), jnp.stack(props)

    pose, props = jax.vmap(one)(problems)
    pad = lambda v, fill: jnp.concatenate([v, jnp.full((pool - batch,) + v.shape[1:], fill, v.dtype)])
    pose = pad(pose, 0)
    return Layer(scenario=pad(jnp.arange(batch, dtype=jnp.int32), NO_SCENARIO), pose=pose,
                 heading=jnp.stack([jnp.cos(pose[:, 2]), jnp.sin(pose[:, 2])], -1), ball=pad(problems.ball, 0),
                 props=pad(props, False),
                 elapsed=jnp.zeros(pool), parent=jnp.full(pool, NO_PARENT, jnp.int32),
                 action=jnp.full(pool, NO_ACTION, jnp.int32), valid=jnp.arange(pool) < batch)


def root(problems: Problem, options: SearchOptions, *, depth: int, capacity, pool: int) -> Carry:
    """The loop's state before the first layer: each scenario's start, and the tree's empty layers."""
    batch = problems.robot.shape[0]
    _check(batch, depth, capacity, pool)
    first = _root_layer(problems, options, pool)
    empty = dict(scenario=NO_SCENARIO, parent=NO_PARENT, action=NO_ACTION)
    tree = Tree(**{k: jnp.concatenate([getattr(first, k)[None], jnp.full(
        (depth,) + getattr(first, k).shape, empty.get(k, 0), getattr(first, k).dtype)]) for k in TREE_FIELDS})
    at_goal = first.props[:batch, BALL_TARG]
    zeros = jnp.zeros(batch, jnp.int32)
    return Carry(d=jnp.int32(0), tree=tree, layer=first, searching=~at_goal, found=at_goal, found_at=zeros,
                 goal_slot=jnp.arange(batch, dtype=jnp.int32), dropped=Dropped.none(batch),
                 pool_dropped=Dropped.none(batch), expanded=zeros,
                 generated=zeros, deepest=zeros)


def expand_and_select(model, options: SearchOptions, problems: Problem, layer: Layer, searching, d, inputs, *,
                      depth: int, capacity, pool: int) -> Selection:
    """Layer d + 1 (`pool` slots) from layer d: every action of `model` applied to every node of a scenario still
    `searching` ([B]), then the selection; `inputs`: the model's per-action inputs (leading axis A)."""
    batch = problems.robot.shape[0]
    expanding = layer.valid & jnp.append(searching, False)[jnp.where(layer.valid, layer.scenario, batch)]
    expansion = expand(model, options, problems, layer, expanding, d, inputs)
    return select(options, layer, expanding, expansion, problems.target, problems.limit, problems.limit_seconds,
                  depth=depth, capacity=capacity, pool=pool)


def advance(carry: Carry, selection: Selection, depth: int) -> Carry:
    """The loop's state after the layer `selection` made."""
    d = carry.d + 1
    tree = Tree(**{k: jax.lax.dynamic_update_index_in_dim(getattr(carry.tree, k), getattr(selection.layer, k), d, 0)
                   for k in TREE_FIELDS})
    return Carry(d=d, tree=tree, layer=selection.layer,
                 searching=carry.searching & ~selection.found & selection.alive & (d < depth),
                 found=carry.found | selection.found,
                 found_at=jnp.where(selection.found, d, carry.found_at),  # only a searching scenario finds a goal
                 goal_slot=jnp.where(selection.found, selection.goal_slot, carry.goal_slot),
                 dropped=carry.dropped.merge(selection.dropped),
                 pool_dropped=carry.pool_dropped.merge(selection.pool_dropped),
                 expanded=carry.expanded + selection.expanded, generated=carry.generated + selection.generated,
                 deepest=jnp.where(selection.alive, d, carry.deepest))


def _read_plan(tree: Tree, found, depth_found, goal_slot, max_depth: int):
    """The plan of one scenario read back through the parents from its goal's slot."""

    def back(i, carry):
        slot, acts, rows = carry
        layer = jnp.maximum(depth_found - i, 0)
        on_plan = found & (i <= depth_found)
        node = {k: getattr(tree, k)[layer, slot] for k in ("pose", "ball", "props", "elapsed")}
        rows = {k: rows[k].at[layer].set(jnp.where(on_plan, node[k], rows[k][layer])) for k in rows}
        acts = acts.at[jnp.maximum(layer - 1, 0)].set(
            jnp.where(on_plan & (layer >= 1), tree.action[layer, slot], acts[jnp.maximum(layer - 1, 0)]))
        slot = jnp.where(on_plan & (layer >= 1), tree.parent[layer, slot], slot)
        return slot, acts, rows

    rows = {k: jnp.zeros((max_depth + 1,) + getattr(tree, k).shape[2:], getattr(tree, k).dtype)
            for k in ("pose", "ball", "props", "elapsed")}
    _, acts, rows = jax.lax.fori_loop(0, max_depth + 1, back,
                                      (goal_slot, jnp.full(max_depth, NO_ACTION, jnp.int32), rows))
    return acts, rows


def result(carry: Carry, depth: int, limit=None) -> SearchResult:
    """The answers of the loop's final state, each plan read back through its tree; `limit`: `Problem.limit`."""
    result_depth = jnp.where(carry.found, carry.found_at, carry.deepest)
    acts, rows = jax.vmap(functools.partial(_read_plan, max_depth=depth), in_axes=(None, 0, 0, 0))(
        carry.tree, carry.found, result_depth, carry.goal_slot)
    dropped = carry.dropped.merge(carry.pool_dropped)
    seconds = jnp.take_along_axis(rows["elapsed"], result_depth[:, None], 1)[:, 0]

    def proven(drop: Dropped):
        # A found plan is optimal if nothing dropped could give a shorter one, or one as short and faster (by more
        # than half the tie's resolution).  One as short and as fast may have been dropped: the tie-break among
        # equals (the ball nearer the target) is then among those kept.
        shortest = (drop.priority > result_depth) | (
            (drop.priority == result_depth) & (drop.seconds >= seconds - TIE_SECONDS / 2))
        return jnp.where(carry.found, shortest, drop.priority > (depth if limit is None else limit))

    return SearchResult(tree=carry.tree, found=carry.found, exact=proven(dropped),
                        pool_exact=proven(carry.pool_dropped),
                        depth=result_depth.astype(jnp.int32), actions=acts, poses=rows["pose"], ball=rows["ball"],
                        props=rows["props"], elapsed=rows["elapsed"], min_dropped_bound=dropped.priority,
                        min_dropped_seconds=dropped.seconds,
                        nodes_expanded=carry.expanded, nodes_generated=carry.generated)


def search(model, problems: Problem, *, depth: int, capacity: int | jax.Array, pool: int | None = None,
           options: SearchOptions = SearchOptions()) -> SearchResult:
    """Plan a batch of scenarios (every array of `problems` has a leading axis B) with a traceable successor model
    (`model.action_inputs()` and `model.successors`, e.g. the table model of `nao_plan.layered.make_model`).

    `depth`, `pool` and `options` are static.  Each layer keeps at most
    `capacity` nodes of a scenario and `pool` nodes of the whole batch (default
    B * capacity: the capacity alone limits).  `capacity` is no shape: an int,
    or an int32 scalar array that may be traced, so one compiled search serves
    every capacity its pool holds (then `pool` is required).  The batch shares one pool
    because searches differ in width: a layer's work is the pool's, so a shared
    pool of a few dozen slots per scenario does the work of the nodes that exist,
    where a fixed `capacity` per scenario would pay for its widest search in
    every scenario (MJX's scan groups a tree by depth the same way).  A scenario
    whose answer the pool may have cut has `pool_exact` false; searching it again
    with more pool gives the answer of the capacity alone.

    The loop over layers is one `while_loop` for the batch; a scenario stops at
    its goal layer and the loop when none is still searching.
    """
    batch = problems.robot.shape[0]
    if pool is None and isinstance(capacity, jax.Array):
        raise ValueError("pool: must be given where capacity is an array (the pool is the search's shape)")
    pool = batch * capacity if pool is None else pool
    inputs = model.action_inputs()
    layer_step = functools.partial(expand_and_select, model, options, problems, inputs=inputs, depth=depth,
                                   capacity=capacity, pool=pool)
    # A layer whose nodes fit into its first quarter is expanded from that quarter alone: the same successors
    # and answer, a quarter of the work (the first and last layers of a batch's search are nearly empty).
    part = pool // _SHRINK if pool // _SHRINK >= batch else pool

    def step(carry: Carry) -> Carry:
        if part == pool:
            selection = layer_step(carry.layer, carry.searching, carry.d)
        else:
            selection = jax.lax.cond(
                jnp.sum(carry.layer.valid) <= part,
                lambda: layer_step(jax.tree.map(lambda v: v[:part], carry.layer), carry.searching, carry.d),
                lambda: layer_step(carry.layer, carry.searching, carry.d))
        return advance(carry, selection, depth)

    final = jax.lax.while_loop(lambda c: (c.d < depth) & c.searching.any(), step,
                               root(problems, options, depth=depth, capacity=capacity, pool=pool))
    return result(final, depth, problems.limit)
