"""Layer-by-layer vectorised iterative deepening (the paper's Fig. 2 and Fig. 7).

Layer d of the tree is a fixed-capacity array of nodes.  Layer d+1 is built in
one vectorised step: every action is applied to every node of layer d
(`_expand`, written for one node and one action, vmapped over both), the
successors that the schema or an obstacle forbids are masked, and the rest are
written into the next layer.  The first layer that holds a goal is the optimal
depth, exactly as iterative deepening finds it; among the goals of that layer
the shortest elapsed time wins, then the smallest predicted distance of the
ball from the target, then the first in layer order.

Pruning that keeps optimality:

- preconditions and effects of the schema (the model's semantics);
- an admissible bound on the actions still needed (`_actions_to_go`): the
  distance to the kick zone over the longest primitive step, the heading error
  beyond the tolerance over the largest primitive turn, and the planning-graph
  level of the node's propositions; a node whose depth plus bound exceeds the
  depth limit cannot lead to a plan within it;
- duplicates: successors in one layer whose pose falls in the same grid cell
  (default 1 mm x 1 mrad: the same pose reached by commuting actions, up to
  rounding) with the same propositions and ball cell; the earliest is kept.

Capacity: a layer keeps at most `capacity` nodes, those with the smallest
depth-plus-bound first.  Dropping a node can lose a plan only if its bound
admits a plan no longer than the one returned; the search records the smallest
bound it dropped and `SearchResult.exact` says whether the answer is still
provably optimal.

`search` plans one scenario; vmap it for a batch.  It is a pure function: jit
it (with `depth`, `capacity` and `options` static) where you call it.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np

from nao_plan import geometry, graphplan, propositions
from nao_plan.effects import EffectModel, displacement_twist, twist_displacement
from nao_plan.propositions import BALL_TARG, Tolerances
from nao_plan.schema import FREE, KEEP, SET_TRUE, Schema

NO_PARENT = -1
NO_ACTION = -1
MAX_DEPTH = 24  # the layers are static arrays: [depth + 1, capacity] per scenario
BIG = np.iinfo(np.int32).max // 2  # a bound that admits no plan

_PATH_SAMPLES = 4  # points along each primitive's path checked against obstacles
_EPS_M, _EPS_RAD = 1e-4, 1e-4  # slack that keeps the float32 bound below the float64 truth


def _dataclass(cls):
    return jax.tree_util.register_dataclass(dataclasses.dataclass(frozen=True)(cls))


@dataclasses.dataclass(frozen=True)
class SearchOptions:
    """Static choices of the search (hashable: part of the compiled function's key)."""

    tolerances: Tolerances = Tolerances()
    time_bound: bool = True  # prune by distance and heading over top speed and turn rate
    graphplan_bound: bool = True  # prune by the planning-graph level of the propositions
    dedup_cell: tuple[float, float] | None = (1e-3, 1e-3)  # m, rad; None: no duplicate pruning


@_dataclass
class SearchModel:
    """The effect table and schema as device arrays, A actions."""

    delta: jax.Array  # [A, 3] mean displacement in the robot frame
    duration: jax.Array  # [A]
    kick: jax.Array  # [A, 2] ball travel (m), direction offset (rad)
    is_kick: jax.Array  # [A] bool
    path: jax.Array  # [A, S, 3] poses along the primitive, in the robot frame at its start
    pre_mask: jax.Array  # [A, P] bool
    pre_value: jax.Array  # [A, P] bool
    eff_code: jax.Array  # [A, P] int32
    goal_level: jax.Array  # [8] int32, planning-graph level by `graphplan.state_index`
    step_dual: jax.Array  # [V, 2] vertices of the dual of the step LP (see `_step_lp_vertices`)
    can_move: jax.Array  # [] bool: some primitive that is not a kick translates
    turn_sign: jax.Array  # [] float: +1 or -1 if every primitive turns one way only, else 0
    kick_needs_ball: jax.Array  # [] bool: the schema's kick requires HaBall
    kick_needs_heading: jax.Array  # [] bool: the schema's kick requires BallDir


def make_model(effects: EffectModel, schema: Schema) -> SearchModel:
    """Device arrays for `search`, built once per effect table and schema."""
    compiled = schema.compile(effects)
    fractions = np.arange(1, _PATH_SAMPLES + 1) / _PATH_SAMPLES
    # Intermediate poses: the constant twist that produces the mean displacement, held for part of the time.
    path = np.stack([[twist_displacement(*displacement_twist(d), f) for f in fractions] for d in effects.mean])
    walking = np.array([k != "kick" for k in effects.kinds])
    step = np.hypot(effects.mean[walking, 0], effects.mean[walking, 1])
    turns = effects.mean[walking, 2]
    turn_sign = 0.0  # both ways (or none)
    if np.all(turns >= 0) and np.any(turns > 0):
        turn_sign = 1.0
    elif np.all(turns <= 0) and np.any(turns < 0):
        turn_sign = -1.0
    # The distance and heading bounds hold only if every kick needs the ball in the zone and the heading aligned.
    kick_rows = [schema.row(k) for k in set(effects.kinds) if k == "kick"]
    kick_needs = {p: all(dict(r.pre).get(p) is True for r in kick_rows) for p in ("HaBall", "BallDir")}
    f32 = lambda a: jnp.asarray(a, jnp.float32)
    return SearchModel(
        delta=f32(effects.mean), duration=f32(effects.duration), kick=f32(effects.kick),
        is_kick=jnp.asarray(~walking), path=f32(path), pre_mask=jnp.asarray(compiled.pre_mask),
        pre_value=jnp.asarray(compiled.pre_value), eff_code=jnp.asarray(compiled.eff_code),
        goal_level=jnp.asarray(graphplan.goal_levels(schema, set(effects.kinds)), jnp.int32),
        step_dual=f32(_step_lp_vertices(step, np.abs(turns))), can_move=jnp.asarray(bool(np.any(step > 0))),
        turn_sign=f32(turn_sign), kick_needs_ball=jnp.asarray(kick_needs["HaBall"]),
        kick_needs_heading=jnp.asarray(kick_needs["BallDir"]))


def _step_lp_vertices(step: np.ndarray, turn: np.ndarray) -> np.ndarray:
    """[V, 2]: vertices (y1, y2) of {y >= 0 : y1 * step_a + y2 * turn_a <= 1 for every primitive a}.

    Reaching a pose at distance D with heading change T takes n_a primitives a with
    sum n_a step_a >= D and sum n_a turn_a >= T (triangle inequality).  The least
    sum n_a of that linear programme bounds the number of primitives from below; by
    duality it is the largest y1 D + y2 T over these vertices, which do not depend
    on D and T and are found here once.
    """
    lines = [(s, t) for s, t in zip(step, turn) if s > 0 or t > 0]
    candidates = [(0.0, 0.0)]
    for s, t in lines:
        candidates += [(1 / s, 0.0)] if s > 0 else []
        candidates += [(0.0, 1 / t)] if t > 0 else []
    for (s1, t1), (s2, t2) in itertools.combinations(lines, 2):
        det = s1 * t2 - s2 * t1
        if abs(det) > 1e-12:
            candidates.append(((t2 - t1) / det, (s1 - s2) / det))
    feasible = [(y1, y2) for y1, y2 in candidates
                if y1 >= 0 and y2 >= 0 and all(y1 * s + y2 * t <= 1 + 1e-9 for s, t in lines)]
    # Shrink by a hair so that float32 rounding cannot lift the bound above the truth.
    return np.array(feasible) * (1 - 1e-6)


@_dataclass
class Problem:
    """One scenario as arrays."""

    robot: jax.Array  # [3]
    ball: jax.Array  # [2]
    target: jax.Array  # [2]
    obstacles: jax.Array  # [K, 3] x, y, radius; radius 0: none


@_dataclass
class Tree:
    """The explored tree, one row per layer.  Slots past a layer's count are invalid."""

    pose: jax.Array  # [D+1, C, 3]
    ball: jax.Array  # [D+1, C, 2]
    props: jax.Array  # [D+1, C, P] bool
    elapsed: jax.Array  # [D+1, C]
    parent: jax.Array  # [D+1, C] int32, slot in the layer above; NO_PARENT at the root
    action: jax.Array  # [D+1, C] int32; NO_ACTION at the root
    valid: jax.Array  # [D+1, C] bool


@_dataclass
class SearchResult:
    tree: Tree
    found: jax.Array  # [] bool
    exact: jax.Array  # [] bool: nothing dropped for capacity could have given a shorter or faster plan
    depth: jax.Array  # [] int32: actions in the plan; the deepest layer searched if none
    actions: jax.Array  # [D] int32, NO_ACTION past the plan
    poses: jax.Array  # [D+1, 3] predicted pose after each action (index 0: the start)
    ball: jax.Array  # [D+1, 2]
    props: jax.Array  # [D+1, P] bool
    elapsed: jax.Array  # [D+1]
    min_dropped_bound: jax.Array  # [] int32: smallest depth-plus-bound dropped for capacity; BIG if none
    nodes_expanded: jax.Array  # [] int32: nodes whose successors were generated
    nodes_generated: jax.Array  # [] int32: successors that passed preconditions, effects and obstacles


def _actions_to_go(model: SearchModel, options: SearchOptions, pose, ball, props, target):
    """Admissible lower bound [] int32 on the actions (kick included) from this node to a goal."""
    tol = options.tolerances
    h = jnp.int32(0)
    if options.time_bound:
        to_target = target - ball
        direction = jnp.arctan2(to_target[1], to_target[0])
        # Every kick pose lies in a disc of radius `kick_disc` around `centre`, behind the ball.
        centre = ball - tol.kick_centre * jnp.stack([jnp.cos(direction), jnp.sin(direction)])
        gap = centre - pose[:2]
        distance = jnp.maximum(jnp.hypot(gap[0], gap[1]) - tol.kick_disc - _EPS_M, 0.0) * model.kick_needs_ball
        error = geometry.wrap_angle(direction - pose[2])  # the turn that aligns, counter-clockwise
        # One-way primitives must turn the long way round when the short way is the other way.
        one_way = jnp.mod(model.turn_sign * error, 2 * jnp.pi)
        turn = jnp.where(model.turn_sign == 0, jnp.abs(error), jnp.where(one_way > 2 * jnp.pi - tol.heading, 0.0,
                                                                          one_way))
        turn = jnp.maximum(turn - tol.heading - _EPS_RAD, 0.0) * model.kick_needs_heading
        lp = jnp.max(model.step_dual[:, 0] * distance + model.step_dual[:, 1] * turn)
        stuck = ((distance > 0) & ~model.can_move) | ((turn > 0) & ~jnp.any(model.step_dual[:, 1] > 0))
        h = jnp.where(stuck, BIG, jnp.ceil(lp).astype(jnp.int32) + 1)  # + 1: the kick
    if options.graphplan_bound:
        index = jnp.sum(props.astype(jnp.int32) * jnp.array([1, 2, 4]))
        h = jnp.maximum(h, model.goal_level[index])
    return jnp.where(props[BALL_TARG], 0, h)


def _expand(model: SearchModel, options: SearchOptions, problem: Problem, pose, ball, props, valid, a):
    """Apply action `a` to one node: the successor and whether the model allows it."""
    tol = options.tolerances
    new_pose = geometry.compose(pose, model.delta[a])
    direction = pose[2] + model.kick[a, 1]
    kicked = propositions.kicked_ball(ball, direction, model.kick[a, 0], problem.target, tol)
    new_ball = jnp.where(model.is_kick[a], kicked, ball)
    new_props = propositions.evaluate(new_pose, new_ball, problem.target, tol)

    applicable = valid & jnp.all(~model.pre_mask[a] | (props == model.pre_value[a]))
    code = model.eff_code[a]
    # KEEP: unchanged; SET_*: the guaranteed value; FREE: the geometry decides.
    wanted = jnp.where(code == KEEP, props, code == SET_TRUE)
    consistent = jnp.all((code == FREE) | (new_props == wanted))

    obstacle_xy, radius = problem.obstacles[:, :2], problem.obstacles[:, 2]
    active = radius > 0  # radius 0 pads a batch to a common obstacle count
    points = jax.vmap(lambda d: geometry.compose(pose, d)[:2])(model.path[a])  # [S, 2]
    gaps = jnp.hypot(points[:, None, 0] - obstacle_xy[None, :, 0], points[:, None, 1] - obstacle_xy[None, :, 1])
    robot_clear = jnp.all(~active[None, :] | (gaps > radius[None, :] + tol.robot_radius))
    ball_gaps = jax.vmap(lambda o: geometry.segment_distance(ball, new_ball, o))(obstacle_xy)
    ball_clear = ~model.is_kick[a] | jnp.all(~active | (ball_gaps > radius + tol.ball_radius))
    allowed = applicable & consistent & robot_clear & ball_clear
    return new_pose, new_ball, new_props, allowed


def _root_layer(problem: Problem, options: SearchOptions, capacity: int):
    pose = problem.robot.at[2].set(geometry.wrap_angle(problem.robot[2]))
    props = propositions.evaluate(pose, problem.ball, problem.target, options.tolerances)
    first = jnp.arange(capacity) == 0
    return dict(
        pose=jnp.zeros((capacity, 3)).at[0].set(pose), ball=jnp.zeros((capacity, 2)).at[0].set(problem.ball),
        props=jnp.zeros((capacity, props.shape[0]), bool).at[0].set(props), elapsed=jnp.zeros(capacity),
        parent=jnp.full(capacity, NO_PARENT, jnp.int32), action=jnp.full(capacity, NO_ACTION, jnp.int32),
        valid=first)


def _duplicates(options: SearchOptions, pose, ball, props, elapsed, keep):
    """[N] bool: successors that an earlier-or-faster one in the same grid cell makes redundant."""
    cell_xy, cell_th = options.dedup_cell
    n = pose.shape[0]
    cells = jnp.concatenate([
        jnp.floor(pose[:, :2] / cell_xy), jnp.floor(pose[:, 2:] / cell_th), jnp.floor(ball / cell_xy),
        props.astype(jnp.float32)], axis=1).astype(jnp.int32)  # [N, 8]
    size = 1 << max(1, (2 * n - 1).bit_length())  # a power of two >= 2N: few collisions
    primes = jnp.array([73856093, 19349663, 83492791, 49979687, 97623451, 1, 2, 4], jnp.uint32)
    mixed = cells.astype(jnp.uint32) * primes  # wraps modulo 2**32
    digest = mixed[:, 0]
    for column in range(1, mixed.shape[1]):
        digest = digest ^ mixed[:, column]
    slot = (digest % size).astype(jnp.int32)
    slot = jnp.where(keep, slot, size)  # masked successors take no part
    fastest = jnp.full(size + 1, jnp.inf).at[slot].min(elapsed)
    tied = keep & (elapsed == fastest[slot])
    winner = jnp.full(size + 1, n, jnp.int32).at[jnp.where(tied, slot, size)].min(jnp.arange(n, dtype=jnp.int32))
    w = winner[slot]
    same_cell = jnp.all(cells[jnp.minimum(w, n - 1)] == cells, axis=1)
    # A hash collision between different cells keeps both: never prune what is not a duplicate.
    return keep & (w != jnp.arange(n)) & (w < n) & same_cell


def _select(priority, keep, capacity: int, levels: int):
    """Slots in the next layer (layer order) for the kept successors of smallest priority; `capacity`: dropped.

    Priorities are small integers in [0, levels).  All successors below a
    threshold priority fit; those at the threshold fill the rest in layer order.
    """
    per_level = jnp.sum(keep[:, None] & (priority[:, None] == jnp.arange(levels)[None, :]), axis=0)
    fits = jnp.cumsum(per_level) <= capacity  # [levels], tiny
    threshold = jnp.sum(fits)  # every priority below it fits whole
    below = keep & (priority < threshold)
    room = capacity - jnp.sum(below)
    at = keep & (priority == threshold)
    selected = below | (at & (jnp.cumsum(at) <= room))
    dropped_priority = jnp.min(jnp.where(keep & ~selected, priority, BIG))
    return jnp.where(selected, jnp.cumsum(selected) - 1, capacity), dropped_priority


def _next_layer(model: SearchModel, options: SearchOptions, problem: Problem, layer: dict, d, *, depth: int,
                capacity: int):
    """Layer d+1 of one scenario from its layer d (d is shared by the batch, so it is not vmapped)."""
    num_actions = model.delta.shape[0]
    actions = jnp.arange(num_actions)
    parents = jnp.repeat(jnp.arange(capacity, dtype=jnp.int32), num_actions)
    action_of = jnp.tile(actions.astype(jnp.int32), capacity)
    expand = jax.vmap(jax.vmap(functools.partial(_expand, model, options, problem),
                               in_axes=(None, None, None, None, 0)), in_axes=(0, 0, 0, 0, None))
    new_pose, new_ball, new_props, allowed = expand(layer["pose"], layer["ball"], layer["props"], layer["valid"],
                                                    actions)
    new_pose, new_ball, new_props = (x.reshape((-1,) + x.shape[2:]) for x in (new_pose, new_ball, new_props))
    allowed = allowed.reshape(-1)
    elapsed = layer["elapsed"][parents] + model.duration[action_of]
    bound = d + 1 + jax.vmap(lambda p, b, q: _actions_to_go(model, options, p, b, q, problem.target))(
        new_pose, new_ball, new_props)
    keep = allowed & (bound <= depth)
    if options.dedup_cell is not None:
        keep = keep & ~_duplicates(options, new_pose, new_ball, new_props, elapsed, keep)
    is_goal = keep & new_props[:, BALL_TARG]
    # Best goal: shortest elapsed time, then ball nearest the target, then layer order.
    miss = jnp.hypot(*(new_ball - problem.target).T)
    best_time = jnp.where(is_goal, elapsed, jnp.inf).min()
    best = jnp.argmin(jnp.where(is_goal & (elapsed == best_time), miss, jnp.inf))
    found = is_goal.any()
    # In a goal layer the best goal comes first and the other goals next, so that the plan is always stored.
    order = jnp.where(jnp.arange(bound.shape[0]) == best, 0, jnp.where(is_goal, 1, bound + 1))
    slots, dropped_bound = _select(jnp.where(found, order, bound), keep, capacity, depth + 2)
    new_layer = dict(pose=new_pose, ball=new_ball, props=new_props, elapsed=elapsed, parent=parents,
                     action=action_of, valid=keep)
    written = {k: jnp.zeros((capacity,) + v.shape[1:], v.dtype).at[slots].set(v, mode="drop")
               for k, v in new_layer.items()}
    written["parent"] = jnp.where(written["valid"], written["parent"], NO_PARENT)
    written["action"] = jnp.where(written["valid"], written["action"], NO_ACTION)
    # Dropping non-goal nodes of a goal layer loses nothing: the answer's depth is this layer's.
    dropped_bound = jnp.where(found, BIG, dropped_bound)
    return written, found, slots[best], dropped_bound, layer["valid"].sum(), allowed.sum()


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


def search(model: SearchModel, problems: Problem, *, depth: int, capacity: int,
           options: SearchOptions = SearchOptions()) -> SearchResult:
    """Plan a batch of scenarios (every array of `problems` has a leading axis B).

    `depth`, `capacity` and `options` are static.  Each scenario's layer step is
    written for one scenario and vmapped; the loop over layers runs outside that
    vmap, so the layer index is one scalar for the batch and every layer is
    written into the tree in place (a per-scenario loop under vmap would turn
    each write into a scatter over the whole tree).  A scenario whose goal layer
    is found stops changing; the loop ends when none is still searching.
    """
    if not 1 <= depth <= MAX_DEPTH:
        raise ValueError(f"depth: must be in [1, {MAX_DEPTH}] (got {depth})")
    if capacity < 1:
        raise ValueError(f"capacity: must be >= 1 (got {capacity})")
    root = jax.vmap(lambda p: _root_layer(p, options, capacity))(problems)
    batch = problems.robot.shape[0]
    tree = {k: jnp.zeros((batch, depth + 1) + v.shape[1:], v.dtype).at[:, 0].set(v) for k, v in root.items()}
    tree["parent"] = tree["parent"].at[:, 1:].set(NO_PARENT)
    tree["action"] = tree["action"].at[:, 1:].set(NO_ACTION)
    next_layer = jax.vmap(functools.partial(_next_layer, model, options, depth=depth, capacity=capacity),
                          in_axes=(0, 0, None))

    def step(carry):
        d, tree, searching, found, found_at, goal_slot, dropped, expanded, generated = carry
        layer = {k: v[:, d] for k, v in tree.items()}
        written, layer_found, layer_goal, layer_dropped, layer_expanded, layer_generated = next_layer(
            problems, layer, d)
        # Scenarios that are done keep an empty layer; their counts stop.
        mask = lambda x: jnp.where(searching.reshape((-1,) + (1,) * (x.ndim - 1)), x, jnp.zeros_like(x))
        written = {k: mask(v) for k, v in written.items()}
        written["parent"] = jnp.where(written["valid"], written["parent"], NO_PARENT)
        written["action"] = jnp.where(written["valid"], written["action"], NO_ACTION)
        tree = {k: jax.lax.dynamic_update_index_in_dim(tree[k], written[k], d + 1, 1) for k in tree}
        newly = searching & layer_found
        found = found | newly
        found_at = jnp.where(newly, d + 1, found_at)
        goal_slot = jnp.where(newly, layer_goal, goal_slot)
        dropped = jnp.where(searching, jnp.minimum(dropped, layer_dropped), dropped)
        expanded = expanded + mask(layer_expanded)
        generated = generated + mask(layer_generated)
        searching = searching & ~layer_found & written["valid"].any(axis=1) & (d + 1 < depth)
        return d + 1, tree, searching, found, found_at, goal_slot, dropped, expanded, generated

    root_goal = root["props"][:, 0, BALL_TARG]
    zeros = jnp.zeros(batch, jnp.int32)
    init = (jnp.int32(0), tree, ~root_goal, root_goal, zeros, zeros, jnp.full(batch, BIG, jnp.int32), zeros, zeros)
    d, tree, _, found, found_at, goal_slot, dropped, expanded, generated = jax.lax.while_loop(
        lambda c: (c[0] < depth) & c[2].any(), step, init)
    tree = Tree(**tree)
    # The deepest layer that holds a node, for scenarios without a plan.
    deepest = jnp.max(jnp.where(tree.valid.any(axis=2), jnp.arange(depth + 1)[None, :], 0), axis=1)
    result_depth = jnp.where(found, found_at, deepest)
    acts, rows = jax.vmap(functools.partial(_read_plan, max_depth=depth))(tree, found, result_depth, goal_slot)
    exact = jnp.where(found, dropped > result_depth, dropped > depth)
    return SearchResult(tree=tree, found=found, exact=exact, depth=result_depth.astype(jnp.int32), actions=acts,
                        poses=rows["pose"], ball=rows["ball"], props=rows["props"], elapsed=rows["elapsed"],
                        min_dropped_bound=dropped, nodes_expanded=expanded, nodes_generated=generated)
