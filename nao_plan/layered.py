"""Layer-by-layer vectorised iterative deepening (the paper's Fig. 2 and Fig. 7).

Layer d of the tree is a fixed-capacity array of nodes.  Layer d+1 is built in
one vectorised step: every action is applied to every node of layer d
(`_expand`, written for one node and one action, vmapped over the flat
node-by-action axis), the successors that the schema or an obstacle forbids are
masked, and the rest are written into the next layer.  The first layer that holds a goal is the optimal
depth, exactly as iterative deepening finds it; among the goals of that layer
the shortest elapsed time wins, then the smallest predicted distance of the
ball from the target, then the first in layer order.

Pruning that keeps optimality:

- preconditions and effects of the schema (the model's semantics);
- an admissible bound on the actions still needed (`_actions_to_go`): the
  distance to the disc that holds every kick pose and the heading error beyond
  the tolerance (turned the long way round where every primitive turns one way),
  combined through the linear programme of `_step_lp_vertices`, plus the kick;
  and the planning-graph level of the node's propositions.  A node whose depth
  plus bound exceeds the depth limit cannot lead to a plan within it;
- duplicates: successors in one layer whose pose falls in the same grid cell
  (default 1 mm x 1 mrad: the same pose reached by commuting actions, up to
  rounding) with the same propositions and ball cell; the earliest is kept.

Capacity: a layer keeps at most `capacity` nodes, those with the smallest
depth-plus-bound first.  Dropping a node can lose a plan only if its bound
admits a plan no longer than the one returned; the search records the smallest
bound it dropped and `SearchResult.exact` says whether the answer is still
provably optimal.

`search` plans a batch of scenarios (a leading axis on every array of its
`Problem`).  It is a pure function: jit it (with `depth`, `capacity` and
`options` static) where you call it.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools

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
    time_bound: bool = True  # prune by the distance to the kick poses and the heading error (`_actions_to_go`)
    graphplan_bound: bool = True  # prune by the planning-graph level of the propositions
    dedup_cell: tuple[float, float] | None = (1e-3, 1e-3)  # m, rad; None: no duplicate pruning


@_dataclass
class SearchModel:
    """The effect table and schema as device arrays, A actions."""

    delta: jax.Array  # [A, 3] mean displacement in the robot frame
    turn_cs: jax.Array  # [A, 2] cosine and sine of each primitive's heading change
    kick_cs: jax.Array  # [A, 2] cosine and sine of each kick's direction offset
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
    # The distance and heading bounds hold only if the kick needs the ball in the zone and the heading aligned.
    kick_pre = dict(schema.row("kick").pre)  # every effect table holds a kick
    f32 = lambda a: jnp.asarray(a, jnp.float32)
    cos_sin = lambda angle: f32(np.stack([np.cos(angle), np.sin(angle)], 1))
    return SearchModel(
        delta=f32(effects.mean), turn_cs=cos_sin(effects.mean[:, 2]), kick_cs=cos_sin(effects.kick[:, 1]),
        duration=f32(effects.duration), kick=f32(effects.kick), is_kick=jnp.asarray(~walking), path=f32(path),
        pre_mask=jnp.asarray(compiled.pre_mask),
        pre_value=jnp.asarray(compiled.pre_value), eff_code=jnp.asarray(compiled.eff_code),
        goal_level=jnp.asarray(graphplan.goal_levels(schema, set(effects.kinds)), jnp.int32),
        step_dual=f32(_step_lp_vertices(step, np.abs(turns))), can_move=jnp.asarray(bool(np.any(step > 0))),
        turn_sign=f32(turn_sign), kick_needs_ball=jnp.asarray(kick_pre.get("HaBall") is True),
        kick_needs_heading=jnp.asarray(kick_pre.get("BallDir") is True))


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


def _actions_to_go(model: SearchModel, options: SearchOptions, x, y, c, s, bx, by, ha, dr, tg, tx, ty):
    """Admissible lower bound (int32 scalar) on the actions, kick included, from this node to a goal."""
    tol = options.tolerances
    h = jnp.int32(0)
    if options.time_bound:
        _, ux, uy = propositions.ball_to_target(bx, by, tx, ty)
        # Every kick pose lies in a disc of radius `kick_disc` around a centre behind the ball.
        gap = jnp.hypot(bx - tol.kick_centre * ux - x, by - tol.kick_centre * uy - y)
        distance = jnp.maximum(gap - tol.kick_disc - _EPS_M, 0.0) * model.kick_needs_ball
        error = jnp.arctan2(c * uy - s * ux, c * ux + s * uy)  # the aligning turn, counter-clockwise
        # One-way primitives must turn the long way round when the short way is the other way.
        one_way = jnp.mod(model.turn_sign * error, 2 * jnp.pi)
        turn = jnp.where(model.turn_sign == 0, jnp.abs(error), jnp.where(one_way > 2 * jnp.pi - tol.heading, 0.0,
                                                                          one_way))
        turn = jnp.maximum(turn - tol.heading - _EPS_RAD, 0.0) * model.kick_needs_heading
        lp = jnp.max(model.step_dual[:, 0] * distance + model.step_dual[:, 1] * turn)
        stuck = ((distance > 0) & ~model.can_move) | ((turn > 0) & ~jnp.any(model.step_dual[:, 1] > 0))
        h = jnp.where(stuck, BIG, jnp.ceil(lp).astype(jnp.int32) + 1)  # + 1: the kick
    if options.graphplan_bound:
        # The 8-entry table by selects, not a gather (cheaper per element on a CPU).
        level = model.goal_level
        pick = lambda t: jnp.where(dr, jnp.where(ha, level[t + 3], level[t + 2]), jnp.where(ha, level[t + 1],
                                                                                             level[t]))
        h = jnp.maximum(h, jnp.where(tg, pick(4), pick(0)))
    return jnp.where(tg, 0, h)


def _action_rows(model: SearchModel) -> dict:
    """Per-action scalars of the model, [A] each: `_expand` is vmapped over them (in_axes 0).

    Vmapping over rows, rather than indexing the model's tables with a vmapped
    action index, keeps XLA from element-wise gathers; splitting every small axis
    keeps each array [nodes, actions].
    """
    rows = dict(dx=model.delta[:, 0], dy=model.delta[:, 1], dth=model.delta[:, 2], turn_c=model.turn_cs[:, 0],
                turn_s=model.turn_cs[:, 1], kick_c=model.kick_cs[:, 0], kick_s=model.kick_cs[:, 1],
                kick_distance=model.kick[:, 0], is_kick=model.is_kick, path_x=model.path[..., 0],
                path_y=model.path[..., 1])
    for p in range(model.pre_mask.shape[1]):
        rows[f"pre_mask{p}"], rows[f"pre_value{p}"] = model.pre_mask[:, p], model.pre_value[:, p]
        rows[f"eff_code{p}"] = model.eff_code[:, p]
    return rows


def _expand(model: SearchModel, options: SearchOptions, problem: Problem, node: dict, act: dict):
    """Apply one action (`act`: its scalars from `_action_rows`) to one node (`node`: scalars).

    Returns the successor's scalars, whether the model allows it, and its bound.
    The node's heading (c, s) is computed once per node; the successor's comes
    by rotation, so a successor costs no trigonometric call but the bound's one
    arctangent.
    """
    tol = options.tolerances
    tx, ty = problem.target[0], problem.target[1]
    x, y, c, s = node["x"], node["y"], node["c"], node["s"]
    nx, ny = x + c * act["dx"] - s * act["dy"], y + s * act["dx"] + c * act["dy"]
    nth = geometry.wrap_angle(node["th"] + act["dth"])
    nc, ns = c * act["turn_c"] - s * act["turn_s"], s * act["turn_c"] + c * act["turn_s"]
    kbx, kby = propositions.kicked_ball(node["bx"], node["by"], c * act["kick_c"] - s * act["kick_s"],
                                        s * act["kick_c"] + c * act["kick_s"], act["kick_distance"], tx, ty, tol)
    nbx, nby = jnp.where(act["is_kick"], kbx, node["bx"]), jnp.where(act["is_kick"], kby, node["by"])
    new_props = propositions.evaluate(nx, ny, nc, ns, nbx, nby, tx, ty, tol)

    allowed = node["valid"]
    for p, (old, new) in enumerate(zip((node["ha"], node["dr"], node["tg"]), new_props)):
        allowed &= ~act[f"pre_mask{p}"] | (old == act[f"pre_value{p}"])
        code = act[f"eff_code{p}"]
        # KEEP: unchanged; SET_*: the guaranteed value; FREE: the geometry decides.
        allowed &= (code == FREE) | (new == jnp.where(code == KEEP, old, code == SET_TRUE))

    ox, oy, radius = problem.obstacles[:, 0], problem.obstacles[:, 1], problem.obstacles[:, 2]
    active = radius > 0  # radius 0 pads a batch to a common obstacle count
    px = x + c * act["path_x"] - s * act["path_y"]  # [S] points along the primitive
    py = y + s * act["path_x"] + c * act["path_y"]
    gaps = jnp.hypot(px[:, None] - ox[None, :], py[:, None] - oy[None, :])
    allowed &= jnp.all(~active[None, :] | (gaps > radius[None, :] + tol.robot_radius))
    start, end = jnp.stack([node["bx"], node["by"]]), jnp.stack([nbx, nby])
    ball_gaps = jax.vmap(lambda o: geometry.segment_distance(start, end, o))(problem.obstacles[:, :2])
    allowed &= ~act["is_kick"] | jnp.all(~active | (ball_gaps > radius + tol.ball_radius))
    bound = _actions_to_go(model, options, nx, ny, nc, ns, nbx, nby, *new_props, tx, ty)
    return dict(x=nx, y=ny, th=nth, bx=nbx, by=nby, ha=new_props[0], dr=new_props[1], tg=new_props[2],
                allowed=allowed, bound=bound)


def _root_layer(problem: Problem, options: SearchOptions, capacity: int):
    x, y, th = problem.robot[0], problem.robot[1], geometry.wrap_angle(problem.robot[2])
    props = jnp.stack(propositions.evaluate(x, y, jnp.cos(th), jnp.sin(th), problem.ball[0], problem.ball[1],
                                            problem.target[0], problem.target[1], options.tolerances))
    first = jnp.arange(capacity) == 0
    return dict(
        pose=jnp.zeros((capacity, 3)).at[0].set(jnp.stack([x, y, th])),
        ball=jnp.zeros((capacity, 2)).at[0].set(problem.ball),
        props=jnp.zeros((capacity, props.shape[0]), bool).at[0].set(props), elapsed=jnp.zeros(capacity),
        parent=jnp.full(capacity, NO_PARENT, jnp.int32), action=jnp.full(capacity, NO_ACTION, jnp.int32),
        valid=first)


def _duplicates(options: SearchOptions, succ: dict, elapsed, keep):
    """[N] bool: successors that an earlier-or-faster one in the same grid cell makes redundant."""
    cell_xy, cell_th = options.dedup_cell
    n = elapsed.shape[0]
    cells = [jnp.floor(succ[k] / cell).astype(jnp.int32)
             for k, cell in (("x", cell_xy), ("y", cell_xy), ("th", cell_th), ("bx", cell_xy), ("by", cell_xy))]
    cells += [succ[k].astype(jnp.int32) for k in ("ha", "dr", "tg")]
    size = 1 << max(1, (2 * n - 1).bit_length())  # a power of two >= 2N: few collisions
    primes = (73856093, 19349663, 83492791, 49979687, 97623451, 1, 2, 4)
    digest = jnp.zeros(n, jnp.uint32)
    for cell, prime in zip(cells, primes):
        digest = digest ^ (cell.astype(jnp.uint32) * jnp.uint32(prime))  # wraps modulo 2**32
    slot = jnp.where(keep, (digest % size).astype(jnp.int32), size)  # masked successors take no part
    fastest = jnp.full(size + 1, jnp.inf).at[slot].min(elapsed)
    tied = keep & (elapsed == fastest[slot])
    winner = jnp.full(size + 1, n, jnp.int32).at[jnp.where(tied, slot, size)].min(jnp.arange(n, dtype=jnp.int32))
    w = winner[slot]
    same_cell = functools.reduce(jnp.logical_and, [cell[jnp.minimum(w, n - 1)] == cell for cell in cells])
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
    parents = jnp.repeat(jnp.arange(capacity, dtype=jnp.int32), num_actions)
    action_of = jnp.tile(jnp.arange(num_actions, dtype=jnp.int32), capacity)
    th = layer["pose"][:, 2]
    node = dict(x=layer["pose"][:, 0], y=layer["pose"][:, 1], th=th, c=jnp.cos(th), s=jnp.sin(th),
                bx=layer["ball"][:, 0], by=layer["ball"][:, 1], ha=layer["props"][:, 0], dr=layer["props"][:, 1],
                tg=layer["props"][:, 2], valid=layer["valid"])
    # One vmap over the flat [C * A] successor axis (node-major), so that every array is born in the layout the
    # selection below reads.
    flat_nodes = {k: jnp.repeat(v, num_actions) for k, v in node.items()}
    flat_rows = {k: jnp.tile(v, (capacity,) + (1,) * (v.ndim - 1)) for k, v in _action_rows(model).items()}
    succ = jax.vmap(functools.partial(_expand, model, options, problem))(flat_nodes, flat_rows)
    allowed = succ["allowed"]
    elapsed = layer["elapsed"][parents] + model.duration[action_of]
    bound = d + 1 + succ["bound"]
    keep = allowed & (bound <= depth)
    if options.dedup_cell is not None:
        keep = keep & ~_duplicates(options, succ, elapsed, keep)
    is_goal = keep & succ["tg"]
    # Best goal: shortest elapsed time, then ball nearest the target, then layer order.
    miss = jnp.hypot(succ["bx"] - problem.target[0], succ["by"] - problem.target[1])
    best_time = jnp.where(is_goal, elapsed, jnp.inf).min()
    best = jnp.argmin(jnp.where(is_goal & (elapsed == best_time), miss, jnp.inf))
    found = is_goal.any()
    # In a goal layer the best goal comes first and the other goals next, so that the plan is always stored.
    order = jnp.where(jnp.arange(bound.shape[0]) == best, 0, jnp.where(is_goal, 1, bound + 1))
    slots, dropped_bound = _select(jnp.where(found, order, bound), keep, capacity, depth + 2)
    new_layer = dict(pose=jnp.stack([succ["x"], succ["y"], succ["th"]], -1),
                     ball=jnp.stack([succ["bx"], succ["by"]], -1),
                     props=jnp.stack([succ["ha"], succ["dr"], succ["tg"]], -1), elapsed=elapsed, parent=parents,
                     action=action_of, valid=keep)
    # Empty slots stay zero here; `search` marks their parent and action as none.
    written = {k: jnp.zeros((capacity,) + v.shape[1:], v.dtype).at[slots].set(v, mode="drop")
               for k, v in new_layer.items()}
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
        # Scenarios that are done keep an empty layer; their counts stop.  Empty slots have no parent or action.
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
