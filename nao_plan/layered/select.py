"""Selection and compaction: from a layer's successors ([R, N], a row per action or mirrored pair of actions,
`expand`) to the next layer's `pool` slots.

Per scenario: its best goal (shortest elapsed time, then the ball nearest the target, both at the resolution of
`TIE_SECONDS` and `TIE_METRES`, then pool order); at most `capacity` successors, smallest depth-plus-bound first,
then (for a model with the tabulated bound) smallest bound on the plan's seconds (to `SECONDS_BUCKET`), then pool
order; and at most `pool` for the whole batch.  What is dropped is recorded by its least depth-plus-bound and,
among those of that bound, its least seconds: an answer is proven when nothing dropped could have been shorter or
faster.  "Pool order" is node-major (slot, then row: a row's actions are in the order of the rows at every node),
which keeps each scenario's successors together, as its slots are.  The work on all M = N * R successors is a few
elementwise passes: what is reduced per scenario is reduced over each slot's rows first, ranks in pool order come
from a prefix sum over the slots, and the rare cases (a scenario over its capacity, the pool overflowing) run in
`lax.cond` branches only when they occur.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from nao_plan.layered.expand import Expansion
from nao_plan.layered.types import BIG, NO_ACTION, NO_PARENT, NO_SCENARIO, TIE_METRES, TIE_SECONDS, Layer, \
    SearchOptions


# Successors of a scenario's threshold priority are kept by their bound on the plan's seconds, counted in buckets of
# this width from the fastest of them (the fastest first): the dropped ones are then the slow ones, which a found
# plan may prove irrelevant.
SECONDS_BUCKET = 0.05  # s
_BUCKETS = 64  # the last holds every bound from 3.15 s beyond the fastest on


class Dropped(NamedTuple):
    """What a selection dropped, per scenario [B]: the least depth-plus-bound (BIG if none) and the least bound on
    the seconds of a plan among the dropped of that depth-plus-bound (inf if none)."""

    priority: jax.Array
    seconds: jax.Array

    @classmethod
    def none(cls, batch: int) -> "Dropped":
        return cls(jnp.full(batch, BIG, jnp.int32), jnp.full(batch, jnp.inf, jnp.float32))

    def merge(self, other: "Dropped") -> "Dropped":
        """Both drops together."""
        seconds = jnp.where(self.priority < other.priority, self.seconds, jnp.where(
            other.priority < self.priority, other.seconds, jnp.minimum(self.seconds, other.seconds)))
        return Dropped(jnp.minimum(self.priority, other.priority), seconds)


class Selection(NamedTuple):
    """The next layer, where its slots came from, and what the selection found and dropped per scenario."""

    layer: Layer
    source_node: jax.Array  # [pool] int32: the slot of the layer above each slot's node came from
    source_action: jax.Array  # [pool] int32: by this action (both 0 where the slot is empty)
    found: jax.Array  # [B] bool: the scenario's first goal is in this layer
    goal_slot: jax.Array  # [B] int32: its best goal's slot in the next layer (0 where none)
    dropped: Dropped  # dropped for the capacity or the pool
    pool_dropped: Dropped  # dropped for lack of pool room alone
    expanded: jax.Array  # [B] int32: nodes expanded
    generated: jax.Array  # [B] int32: successors the rules allowed
    alive: jax.Array  # [B] bool: the scenario has a node in the next layer


def _prefix_sum(mask):
    """Inclusive prefix sum (int32) of a 1-D mask.  A scan of adds: XLA's cumsum (a reduce-window) costs
    about three times as much on a CPU."""
    return jax.lax.associative_scan(jnp.add, mask.astype(jnp.int32))


def _fill(counts, limit):
    """For each row of `counts` [S, L] (items per priority level) and its `limit` ([S] or one for all): the level at
    which the limit runs out (every item below it fits; L if all fit) and the room left for that level, both [S]."""
    cum = jnp.cumsum(counts, axis=1)  # [S, L], L small
    limit = jnp.broadcast_to(limit, counts.shape[:1])
    threshold = jnp.sum(cum <= limit[:, None], axis=1)
    used = jnp.where(threshold > 0, jnp.take_along_axis(cum, jnp.maximum(threshold - 1, 0)[:, None], 1)[:, 0], 0)
    return threshold, limit - used


def _duplicates(options: SearchOptions, expansion: Expansion, flat, owner, elapsed, keep):
    """[M] bool (flat, node-major, as `flat` [R, N] -> [M] orders them): kept successors of which another of the
    same scenario, in the same grid cell with the same propositions and ball cell, is faster, or as fast and
    earlier.

    By hashing the cells into a table of >= 2M slots.  A slot's winner (its
    fastest, then earliest, successor) settles its own cell exactly; the
    successors of other cells in that slot are hashed again, with another
    seed, until none is left.  Every round settles at least the winner's cell,
    so the loop ends, and the answer does not depend on what else is in the
    table (it would if a collision simply kept both, as a single round must).
    """
    cell_xy, cell_th = options.pruning.dedup_cell
    n = elapsed.shape[0]
    e = expansion
    cells = [owner] + [flat(jnp.floor(v / cell).astype(jnp.int32)) for v, cell in (
        (e.x, cell_xy), (e.y, cell_xy), (e.theta, cell_th), (e.ball_x, cell_xy), (e.ball_y, cell_xy))]
    cells.append(flat(e.ha.astype(jnp.int32) + 2 * e.dr.astype(jnp.int32) + 4 * e.tg.astype(jnp.int32)))
    size = 1 << max(1, (2 * n - 1).bit_length())
    index = jnp.arange(n, dtype=jnp.int32)

    def digest(seed):
        h = jnp.full(n, seed, jnp.uint32) * jnp.uint32(0x9E3779B9)
        for cell in cells:  # boost::hash_combine, then murmur3's finaliser
            h = h ^ (cell.astype(jnp.uint32) + jnp.uint32(0x9E3779B9) + (h << 6) + (h >> 2))
        h = (h ^ (h >> 16)) * jnp.uint32(0x85EBCA6B)
        h = (h ^ (h >> 13)) * jnp.uint32(0xC2B2AE35)
        return h ^ (h >> 16)

    def one_round(carry):
        seed, pending, duplicate = carry
        slot = jnp.where(pending, (digest(seed) & jnp.uint32(size - 1)).astype(jnp.int32), size)
        at = jnp.minimum(slot, size - 1)
        fastest = jnp.full(size, jnp.inf).at[slot].min(elapsed, mode="drop")
        tied = pending & (elapsed == fastest[at])
        winner = jnp.full(size, n, jnp.int32).at[jnp.where(tied, slot, size)].min(index, mode="drop")[at]
        w = jnp.minimum(winner, n - 1)
        settled = pending & functools.reduce(jnp.logical_and, [cell[w] == cell for cell in cells])
        return seed + 1, pending & ~settled, duplicate | (settled & (winner != index))

    _, _, duplicate = jax.lax.while_loop(lambda c: jnp.any(c[1]), one_round, (jnp.uint32(1), keep, jnp.zeros(n, bool)))
    return duplicate


def _rank_in_pool_order(mask):
    """[R, N] int32: each True entry's 1-based rank among the True entries of `mask` [R, N] in pool order
    (node-major: slot, then row).  A prefix sum over the N slots and a running sum over the R rows,
    not a prefix sum over all N * R successors."""
    rows = [mask[0].astype(jnp.int32)]
    for a in range(1, mask.shape[0]):
        rows.append(rows[-1] + mask[a])
    within = jnp.stack(rows)  # [R, N]: up to and including this row, in this slot
    return (_prefix_sum(within[-1]) - within[-1])[None, :] + within


def _slot_min(value, mask):
    """[N]: the least `value` [R, N] over each slot's rows where `mask`; BIG where none."""
    return functools.reduce(jnp.minimum, [jnp.where(mask[a], value[a], BIG) for a in range(value.shape[0])])


def _dropped(priority, seconds, dropped, slot_owner, batch: int) -> Dropped:
    """`Dropped` of the successors `dropped` [R, N]; without `seconds` (None) a dropped plan may be of any
    duration (-inf)."""
    least = jnp.full(batch, BIG, jnp.int32).at[slot_owner].min(_slot_min(priority, dropped), mode="drop")
    if seconds is None:
        return Dropped(least, jnp.where(least < BIG, -jnp.inf, jnp.inf).astype(jnp.float32))
    at_least = dropped & (priority == jnp.append(least, BIG)[slot_owner][None, :])
    slot_seconds = functools.reduce(jnp.minimum, [jnp.where(at_least[a], seconds[a], jnp.inf)
                                                  for a in range(seconds.shape[0])])
    return Dropped(least, jnp.full(batch, jnp.inf, jnp.float32).at[slot_owner].min(slot_seconds, mode="drop"))


def _buckets(seconds, fastest):
    """Each successor's bucket of `seconds` [R, N] from `fastest` ([] or [1, N])."""
    return jnp.clip(jnp.floor((seconds - fastest) * (1 / SECONDS_BUCKET)), 0, _BUCKETS - 1).astype(jnp.int32)


def _cap_per_scenario(priority, seconds, keep, slot_owner, limit, levels: int):
    """At most `limit[b]` of scenario b's kept successors, smallest priority first, then smallest `seconds` bucket,
    then in pool order.

    [R, N] arrays, `slot_owner` [N]: each slot's scenario (the batch size where none); the slots are grouped
    by scenario.  Returns the chosen ones and what was dropped.  What depends on the scenario is gathered per
    slot ([N]), not per successor.
    """
    batch = limit.shape[0]
    of = jnp.minimum(slot_owner, batch - 1)

    def fill(level, mask, limit, size):
        """Per scenario, the `level` [R, N] at which `limit` runs out among `mask` ([1, N]), the room left at it
        ([B]), the successors at it, and how many of those earlier scenarios hold ([1, N])."""
        owners = jnp.where(mask, slot_owner[None, :], batch)
        counts = jnp.zeros(batch * size, jnp.int32).at[owners * size + level].add(1, mode="drop").reshape(batch, size)
        threshold, room = _fill(counts, limit)  # [B]
        at_counts = jnp.where(threshold < size, jnp.take_along_axis(
            counts, jnp.minimum(threshold, size - 1)[:, None], 1)[:, 0], 0)
        slot_threshold = threshold[of][None, :]  # [1, N]
        before = (jnp.cumsum(at_counts) - at_counts)[of][None, :]  # at-threshold successors of earlier scenarios
        at = mask & (level == slot_threshold)
        return slot_threshold, room, at, before

    threshold, room, at, before = fill(priority, keep, limit, levels)
    if seconds is None:  # pool order at the threshold
        chosen = keep & ((priority < threshold) | (at & (_rank_in_pool_order(at) - before <= room[of][None, :])))
        return chosen, _dropped(priority, seconds, keep & ~chosen, slot_owner, batch)
    slot_fastest = functools.reduce(jnp.minimum, [jnp.where(at[a], seconds[a], jnp.inf) for a in range(at.shape[0])])
    fastest = jnp.full(batch, jnp.inf, jnp.float32).at[slot_owner].min(slot_fastest, mode="drop")
    bucket = _buckets(seconds, fastest[of][None, :])
    seconds_threshold, seconds_room, at_seconds, before = fill(bucket, at, room, _BUCKETS)
    rank = _rank_in_pool_order(at_seconds) - before  # 1-based, within the scenario
    chosen = keep & ((priority < threshold) | (at & (bucket < seconds_threshold))
                     | (at_seconds & (rank <= seconds_room[of][None, :])))
    return chosen, _dropped(priority, seconds, keep & ~chosen, slot_owner, batch)


def _cap_by_estimate(priority, seconds, estimate, keep, slot_owner, limit):
    """At most `limit[b]` of scenario b's kept successors, smallest `estimate` first (then in row-major order):
    the beam of `SearchOptions.beam`.  [R, N] arrays; returns the chosen ones and what was dropped."""
    batch = limit.shape[0]
    owner = jnp.where(keep, slot_owner[None, :], batch)  # [R, N]; the others after every scenario
    order = jnp.lexsort((jnp.where(keep, estimate, 0.0).reshape(-1), owner.reshape(-1)))
    position = jnp.zeros(order.shape[0], jnp.int32).at[order].set(jnp.arange(order.shape[0], dtype=jnp.int32))
    kept = jnp.zeros(batch + 1, jnp.int32).at[owner].add(1)[:batch]
    before = jnp.append(jnp.cumsum(kept) - kept, 0)  # kept successors of earlier scenarios
    within = position.reshape(keep.shape) - before[owner]  # 0-based, within the scenario
    chosen = keep & (within < jnp.append(limit, 0)[owner])
    return chosen, _dropped(priority, seconds, keep & ~chosen, slot_owner, batch)


def _cap_pool(priority, seconds, chosen, slot_owner, limit, batch: int, levels: int):
    """At most `limit` of all chosen successors, smallest priority first, then in pool order (earlier scenarios
    first: a scenario the pool cut is searched again with its whole capacity, see `search`).  [R, N] arrays;
    returns the selected ones and what was dropped."""
    # A sum per level, not a scatter-add: on a GPU the scatter's A * N atomic adds into `levels` counters serialise
    # (81 % of the operations' own time in a call of 65 536 scenarios on an H200, XLA's profiler).
    counts = jnp.sum(chosen[..., None] & (priority[..., None] == jnp.arange(levels)), (0, 1), dtype=jnp.int32)
    threshold, room = _fill(counts[None], limit)
    at = chosen & (priority == threshold[0])
    selected = chosen & ((priority < threshold[0]) | (at & (_rank_in_pool_order(at) <= room[0])))
    return selected, _dropped(priority, seconds, chosen & ~selected, slot_owner, batch)


def select(options: SearchOptions, layer: Layer, expanding, expansion: Expansion, target, limit=None,
           limit_seconds=None, *, depth: int, capacity, pool: int) -> Selection:
    """The next layer of every scenario of a batch (`pool` slots) from `expansion`, the successors of `layer`'s
    N slots; `expanding` [N]: the slots that were expanded; `target` [B, 2] the scenarios' targets; `limit` [B] their
    most actions (`Problem.limit`; None: `depth`) and `limit_seconds` [B] the most time a plan of that many may take
    (`Problem.limit_seconds`; None: any); `capacity`: an int or an int32 scalar array, the nodes a scenario keeps."""
    batch = target.shape[0]
    num_rows, slots = expansion.x.shape
    levels = depth + 2  # selection priorities 0 ... depth + 1 (see `priority` below)
    slot_owner = jnp.where(layer.valid, layer.scenario, batch)  # [N]; batch: no scenario
    of = jnp.minimum(slot_owner, batch - 1)
    most = depth if limit is None else limit[of][None, :]
    keep_all = expansion.priority <= most
    if limit_seconds is not None and expansion.seconds is not None:
        # A successor whose plans are at best as long as the known plan and slower than it beyond the tie's resolution
        # cannot beat it (the known plan's own nodes are no slower than it: their bound is a lower bound).
        keep_all &= (expansion.priority < most) | (expansion.seconds <= limit_seconds[of][None, :] + TIE_SECONDS)
    rows = range(num_rows)
    # Each node's best goal: shortest elapsed time, then the ball nearest the target (both at the resolution of
    # TIE_SECONDS and TIE_METRES), then the lowest action (the lowest row).
    is_goal = keep_all & expansion.tg
    elapsed = layer.elapsed[None, :] + expansion.per_successor("duration")  # [R, N]
    goal_time = jnp.where(is_goal, jnp.round(elapsed * (1 / TIE_SECONDS)), jnp.inf)
    node_time = functools.reduce(jnp.minimum, [goal_time[a] for a in rows])
    goal_miss = jnp.where(goal_time == node_time[None, :], jnp.round(jnp.sqrt(
        jnp.square(expansion.ball_x - target[of][None, :, 0]) + jnp.square(expansion.ball_y - target[of][None, :, 1]))
        * (1 / TIE_METRES)), jnp.inf)
    node_miss = functools.reduce(jnp.minimum, [goal_miss[a] for a in rows])
    node_row = jnp.zeros(slots, jnp.int32)
    for r in reversed(rows):  # the lowest row that attains both
        node_row = jnp.where(goal_miss[r] == node_miss, r, node_row)
    node_kept = functools.reduce(jnp.add, [keep_all[a].astype(jnp.int32) for a in rows])
    node_generated = functools.reduce(jnp.add, [expansion.allowed[a].astype(jnp.int32) for a in rows])
    keep = keep_all
    if options.pruning.dedup_cell is not None:
        flat = lambda v: v.T.reshape(-1)  # [R, N] -> [M], node-major
        owner = jnp.broadcast_to(slot_owner[None, :], keep.shape)  # [R, N]
        duplicate = _duplicates(options, expansion, flat, flat(owner), flat(elapsed), flat(keep))
        # Goals are never expanded, so only the others need it (and the best goal above stays the best).
        keep = keep & ~(duplicate.reshape(slots, num_rows).T & ~expansion.tg)

    # Each scenario's best goal: its nodes' best goals reduced by time, then miss, then pool order.
    has_goal = node_time < jnp.inf
    per_scenario_min = lambda mask, value, fill: jnp.full(batch, fill, value.dtype).at[
        jnp.where(mask, slot_owner, batch)].min(value, mode="drop")
    timely = has_goal & (node_time == per_scenario_min(has_goal, node_time, jnp.inf)[of])
    nearest = timely & (node_miss == per_scenario_min(timely, node_miss, jnp.inf)[of])
    best_node = per_scenario_min(nearest, jnp.arange(slots, dtype=jnp.int32), slots)  # [B]
    found = best_node < slots
    best_row = node_row[jnp.minimum(best_node, slots - 1)]  # [B]; its slot: best_node (`slots`: none)

    # Priorities: depth plus bound; in a scenario's goal layer its other successors come last (kept for the
    # explored tree if room is left: nothing past a goal layer is searched) and its best goal is added after the
    # selection, in a slot held back for it.
    in_goal_layer = jnp.append(found, False)[slot_owner]  # [N]
    priority = jnp.where(keep, jnp.where(in_goal_layer[None, :], levels - 1, expansion.priority), 0)
    kept = jnp.zeros(batch, jnp.int32).at[slot_owner].add(node_kept, mode="drop")  # before duplicates: a bound
    limit = capacity - found.astype(jnp.int32)  # [B]
    room = pool - jnp.sum(found)
    no_drops = Dropped.none(batch)
    seconds = expansion.seconds
    chosen, dropped = jax.lax.cond(
        jnp.any(kept > limit), lambda: (
            _cap_per_scenario(priority, seconds, keep, slot_owner, limit, levels) if expansion.rank is None
            else _cap_by_estimate(priority, seconds, expansion.rank, keep, slot_owner, limit)),
        lambda: (keep, no_drops))
    selected, pool_dropped = jax.lax.cond(
        jnp.sum(jnp.minimum(kept, limit)) > room,
        lambda: _cap_pool(priority, seconds, chosen, slot_owner, room, batch, levels), lambda: (chosen, no_drops))
    selected = selected.at[best_row, best_node].set(True, mode="drop")

    # Compaction: slot j of the next layer takes the (j + 1)-th selected successor in pool order.
    position = _rank_in_pool_order(selected)  # [R, N]
    index = (jnp.arange(slots, dtype=jnp.int32)[None, :] * num_rows
             + jnp.arange(num_rows, dtype=jnp.int32)[:, None])  # [R, N]: the node-major flat index
    source = jnp.zeros(pool, jnp.int32).at[jnp.where(selected, position - 1, pool)].set(index, mode="drop")
    filled = jnp.arange(pool) < jnp.sum(selected)
    src_row, src_node = source % num_rows, source // num_rows
    gather = lambda fields, fill: jnp.where(filled[:, None], jnp.stack([f[src_row, src_node] for f in fields], -1),
                                            fill)
    e = expansion
    src_action = src_row if e.action is None else e.action[src_row, src_node]
    # The successors' heading: the parent's rotated by the heading change.
    turn_c, turn_s = e.per_successor("turn_cos", src_node, src_row), e.per_successor("turn_sin", src_node, src_row)
    parent_c, parent_s = layer.heading[src_node, 0], layer.heading[src_node, 1]
    heading = jnp.where(filled[:, None], jnp.stack([parent_c * turn_c - parent_s * turn_s,
                                                    parent_s * turn_c + parent_c * turn_s], -1), jnp.array([1.0, 0.0]))
    next_layer = Layer(scenario=jnp.where(filled, slot_owner[src_node], NO_SCENARIO),
                       pose=gather((e.x, e.y, e.theta), 0.0), heading=heading,
                       ball=gather((e.ball_x, e.ball_y), 0.0), props=gather((e.ha, e.dr, e.tg), False),
                       elapsed=jnp.where(filled, elapsed[src_row, src_node], 0.0),
                       parent=jnp.where(filled, src_node, NO_PARENT), action=jnp.where(filled, src_action, NO_ACTION),
                       valid=filled)
    goal_slot = jnp.where(found, position[best_row, jnp.minimum(best_node, slots - 1)] - 1, 0)
    # Dropping nodes of a goal layer loses nothing: the answer's depth is this layer's.
    dropped = jax.tree.map(lambda v, none: jnp.where(found, none, v), dropped, no_drops)
    pool_dropped = jax.tree.map(lambda v, none: jnp.where(found, none, v), pool_dropped, no_drops)
    count = lambda mask, owners, weight=1: jnp.zeros(batch, jnp.int32).at[jnp.where(mask, owners, batch)].add(
        weight, mode="drop")
    return Selection(layer=next_layer, source_node=src_node, source_action=src_action, found=found, goal_slot=goal_slot,
                     dropped=dropped, pool_dropped=pool_dropped, expanded=count(expanding, slot_owner),
                     generated=count(expanding, slot_owner, node_generated),
                     alive=count(filled, next_layer.scenario) > 0)
