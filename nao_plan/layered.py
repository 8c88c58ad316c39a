"""Layer-by-layer vectorised iterative deepening (the paper's Fig. 2 and Fig. 7).

Layer d of the tree is an array of nodes.  Layer d+1 is built in one
vectorised step: every action is applied to every node of layer d (`_expand`,
written for one node and one action, vmapped over the nodes and scanned over
the actions), the successors that the schema or an obstacle forbids are
masked, and the rest are written into the next layer.  The first layer that
holds a goal is the optimal depth, exactly as iterative deepening finds it;
among the goals of that layer the shortest elapsed time wins, then the smallest
predicted distance of the ball from the target (times to the millisecond and
distances to the millimetre, `TIE_SECONDS` and `TIE_METRES`), then the first in
pool order (slot, then action), which is the order of the action sequences.

Pruning that keeps optimality:

- preconditions and effects of the schema (the model's semantics);
- an admissible bound on the actions still needed (`_actions_to_go`): the
  distance to the disc that holds every kick pose and the heading error beyond
  the tolerance, combined through the linear programme of `_step_lp_vertices`,
  plus the kick.  Where every primitive turns one way, the turn is counted the
  long way round when the short way is the other way, and a full turn more
  when the directions the robot can travel in while turning less (a cone, as
  the turn is monotone) miss the disc.  And the planning-graph level of the
  node's propositions.  A node whose depth plus bound exceeds the depth limit
  cannot lead to a plan within it;
- duplicates (optional, `SearchOptions.dedup_cell`): successors of a scenario
  in one layer whose pose falls in the same grid cell with the same
  propositions and ball cell; the fastest, then earliest, is kept.

The batch shares one pool of node slots per layer, the nodes of each scenario
side by side (`Tree`).  A scenario keeps at most `capacity` nodes per layer and
the batch at most `pool`, those of smallest depth-plus-bound first.  Dropping a
node can lose a plan only if its bound admits a plan no longer than the one
returned; the search records the smallest bound it dropped, and
`SearchResult.exact` says whether the answer is still provably optimal and
`SearchResult.pool_exact` whether the shared pool was what cut it.

`search` plans a batch of scenarios (a leading axis on every array of its
`Problem`).  It is a pure function: jit it (with `depth`, `capacity`, `pool` and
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
NO_SCENARIO = -1
MAX_DEPTH = 24  # the layers are static arrays: [depth + 1, capacity] per scenario
BIG = np.iinfo(np.int32).max // 2  # a bound that admits no plan

_PATH_SAMPLES = 4  # points along each primitive's path checked against obstacles
_SHRINK = 4  # a layer whose nodes fit into 1 / _SHRINK of the pool is expanded from that part alone
_EPS_M, _EPS_RAD = 1e-4, 1e-4  # slack that keeps the float32 bound below the float64 truth
# Goals whose elapsed times round to the same millisecond, and then whose misses round to the same millimetre, tie
# (and go by pool order).  Plans that differ only in the order of the same primitives often end in the same pose:
# compared exactly, float32 rounding would pick among them (4 % of random scenarios).
TIE_SECONDS, TIE_METRES = 1e-3, 1e-3


def _dataclass(cls):
    return jax.tree_util.register_dataclass(dataclasses.dataclass(frozen=True)(cls))


@dataclasses.dataclass(frozen=True)
class SearchOptions:
    """Static choices of the search (hashable: part of the compiled function's key)."""

    tolerances: Tolerances = Tolerances()
    time_bound: bool = True  # prune by the distance to the kick poses and the heading error (`_actions_to_go`)
    cone_bound: bool = True  # with one-way turning, the full turn more when the travel cone misses the kick poses
    graphplan_bound: bool = True  # prune by the planning-graph level of the propositions
    # Duplicate pruning on a grid of (m, rad), e.g. (1e-3, 1e-3); None: none.  Off by default: on random scenarios
    # it removes 0.2 % (paper actions) to 1.3 % (full) of the nodes and doubles the time of a layer.
    dedup_cell: tuple[float, float] | None = None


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
    travel_cone: jax.Array  # [2] the least and the largest direction of travel from the heading, in the turn sign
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
    # Each translating primitive moves along its chord, at a fixed angle from the heading it starts with.
    moving = walking & (np.hypot(effects.mean[:, 0], effects.mean[:, 1]) > 0)
    chord = turn_sign * np.arctan2(effects.mean[moving, 1], effects.mean[moving, 0])
    travel_cone = (chord.min(), chord.max()) if len(chord) else (0.0, 2 * np.pi)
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
        turn_sign=f32(turn_sign), travel_cone=f32(travel_cone),
        kick_needs_ball=jnp.asarray(kick_pre.get("HaBall") is True),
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
    """One scenario as arrays (a batch: a leading axis B on each)."""

    robot: jax.Array  # [3]
    ball: jax.Array  # [2]
    target: jax.Array  # [2]
    obstacles: jax.Array  # [K, 3] x, y, radius; radius 0: none


@_dataclass
class Tree:
    """The explored trees of a batch, one row per layer, in one pool of N slots per layer.

    The nodes of scenario b occupy consecutive slots of each layer, in scenario
    order; slots past a layer's nodes are invalid (scenario NO_SCENARIO).
    """

    scenario: jax.Array  # [D+1, N] int32, the scenario of each slot; NO_SCENARIO where invalid
    pose: jax.Array  # [D+1, N, 3]
    ball: jax.Array  # [D+1, N, 2]
    props: jax.Array  # [D+1, N, P] bool
    elapsed: jax.Array  # [D+1, N]
    parent: jax.Array  # [D+1, N] int32, slot in the layer above; NO_PARENT at the root and where invalid
    action: jax.Array  # [D+1, N] int32; NO_ACTION at the root and where invalid
    valid: jax.Array  # [D+1, N] bool


@_dataclass
class SearchResult:
    """B scenarios' answers and their explored trees."""

    tree: Tree
    found: jax.Array  # [B] bool
    exact: jax.Array  # [B] bool: nothing dropped (capacity or pool) could have given a shorter or faster plan
    pool_exact: jax.Array  # [B] bool: nothing dropped for lack of pool room could have (see `search`)
    depth: jax.Array  # [B] int32: actions in the plan; the deepest layer searched if none
    actions: jax.Array  # [B, D] int32, NO_ACTION past the plan
    poses: jax.Array  # [B, D+1, 3] predicted pose after each action (index 0: the start)
    ball: jax.Array  # [B, D+1, 2]
    props: jax.Array  # [B, D+1, P] bool
    elapsed: jax.Array  # [B, D+1]
    min_dropped_bound: jax.Array  # [B] int32: smallest depth-plus-bound dropped (capacity or pool); BIG if none
    nodes_expanded: jax.Array  # [B] int32: nodes whose successors were generated
    nodes_generated: jax.Array  # [B] int32: successors that passed preconditions, effects and obstacles


def _turns_mod(angle):
    """`angle` modulo 2 pi, in [0, 2 pi), by a floor (XLA's remainder costs several times more on a CPU)."""
    return angle - (2 * jnp.pi) * jnp.floor(angle * (0.5 / jnp.pi))


def _actions_to_go(model: SearchModel, options: SearchOptions, x, y, c, s, bx, by, ux, uy, ha, dr, tg):
    """Admissible lower bound (int32 scalar) on the actions, kick included, from this node to a goal; (ux, uy):
    the unit vector from the ball to the target."""
    tol = options.tolerances
    h = jnp.int32(0)
    if options.time_bound:
        # Every kick pose lies in a disc of radius `kick_disc` around a centre k behind the ball.
        kx, ky = bx - tol.kick_centre * ux, by - tol.kick_centre * uy
        gap = geometry.norm(kx - x, ky - y)
        distance = jnp.maximum(gap - tol.kick_disc - _EPS_M, 0.0) * model.kick_needs_ball
        # The aligning turn, counter-clockwise (the approximation's error is inside the slack _EPS_RAD).
        error = geometry.atan2_fast(c * uy - s * ux, c * ux + s * uy)
        two_way = jnp.maximum(jnp.abs(error) - tol.heading - _EPS_RAD, 0.0)
        # Primitives that turn one way only must turn the long way round when the short way is the other way: the
        # total turn R of a plan lies in [e - tol, e + tol] + 2 pi k (e: this way's error in [0, 2 pi)).  The
        # first such window is [low, high]; the next starts at `later`.
        one_way = _turns_mod(model.turn_sign * error)
        wrapped = one_way > 2 * jnp.pi - tol.heading  # aligned already, from the far side
        low = jnp.where(wrapped, 0.0, jnp.maximum(one_way - tol.heading, 0.0))
        high = jnp.where(wrapped, one_way + tol.heading - 2 * jnp.pi, one_way + tol.heading)
        later = jnp.where(wrapped, one_way - tol.heading, one_way - tol.heading + 2 * jnp.pi)
        # With a turn of at most `high`, turned monotonically, every step travels within the cone of directions
        # [cone_0, high + cone_1] from the start heading; if that cone misses the disc of kick poses, the plan
        # must take the next window.
        dx, dy = kx - x, ky - y
        bearing = _turns_mod(model.turn_sign * geometry.atan2_fast(c * dy - s * dx, c * dx + s * dy))
        half_angle = geometry.atan2_fast(jnp.float32(tol.kick_disc), jnp.sqrt(
            jnp.maximum(gap * gap - tol.kick_disc ** 2, 0.0))) + _EPS_RAD  # the disc as seen from here
        start = model.travel_cone[0] - half_angle
        width = high + model.travel_cone[1] + half_angle - start
        in_cone = _turns_mod(bearing - start) <= width
        reachable = (distance == 0) | (width >= jnp.pi) | in_cone | ~model.kick_needs_ball
        reachable = reachable | (not options.cone_bound)
        one_way_turn = jnp.maximum(jnp.where(reachable, low, later) - _EPS_RAD, 0.0)
        turn = jnp.where(model.turn_sign == 0, two_way, one_way_turn) * model.kick_needs_heading
        # The largest of a few terms, as a chain of maximums: XLA on a CPU runs a tiny reduction per element
        # about ten times slower.
        lp = functools.reduce(jnp.maximum, [model.step_dual[v, 0] * distance + model.step_dual[v, 1] * turn
                                            for v in range(model.step_dual.shape[0])])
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
    """Per-action scalars of the model, [A] each: the layer step scans `_expand` over them.

    Each action's numbers are then scalars of the scan's step (no per-element
    gathers), and splitting every small axis keeps each array [nodes].
    """
    rows = dict(dx=model.delta[:, 0], dy=model.delta[:, 1], dth=model.delta[:, 2], turn_c=model.turn_cs[:, 0],
                turn_s=model.turn_cs[:, 1], kick_c=model.kick_cs[:, 0], kick_s=model.kick_cs[:, 1],
                kick_distance=model.kick[:, 0], is_kick=model.is_kick, path_x=model.path[..., 0],
                path_y=model.path[..., 1])
    for p in range(model.pre_mask.shape[1]):
        rows[f"pre_mask{p}"], rows[f"pre_value{p}"] = model.pre_mask[:, p], model.pre_value[:, p]
        rows[f"eff_code{p}"] = model.eff_code[:, p]
    return rows


def _expand(model: SearchModel, options: SearchOptions, target, obstacles, node: dict, act: dict):
    """Apply one action (`act`: its scalars from `_action_rows`) to one node (`node`: scalars) of a scenario
    with `target` [2] and `obstacles` [K, 3].

    Returns the successor's scalars, whether the model allows it, and its bound.
    The node's heading (c, s) is given; the successor's comes by rotation, so a
    successor costs no trigonometric call but the bound's three arctangents
    (`geometry.atan2_fast`).  A walk leaves the ball where it is, so its
    successors take the node's ball terms (`node["to_target"]`); a kick's compute
    their own (`lax.cond` on the action: one branch runs per action).
    """
    return jax.lax.cond(act["is_kick"], lambda: _successor(model, options, target, obstacles, node, act, True),
                        lambda: _successor(model, options, target, obstacles, node, act, False))


def _successor(model: SearchModel, options: SearchOptions, target, obstacles, node: dict, act: dict, kick: bool):
    """`_expand` for a kick (`kick`: the ball moves) or a walk."""
    tol = options.tolerances
    tx, ty = target[0], target[1]
    x, y, c, s = node["x"], node["y"], node["c"], node["s"]
    nx, ny = x + c * act["dx"] - s * act["dy"], y + s * act["dx"] + c * act["dy"]
    nth = geometry.wrap_near(node["th"] + act["dth"])
    nc, ns = c * act["turn_c"] - s * act["turn_s"], s * act["turn_c"] + c * act["turn_s"]
    if kick:
        nbx, nby = propositions.kicked_ball(node["bx"], node["by"], c * act["kick_c"] - s * act["kick_s"],
                                            s * act["kick_c"] + c * act["kick_s"], act["kick_distance"], tx, ty, tol)
        to_target = propositions.ball_to_target(nbx, nby, tx, ty)
    else:
        nbx, nby, to_target = node["bx"], node["by"], node["to_target"]
    new_props = propositions.evaluate(nx, ny, nc, ns, nbx, nby, tx, ty, tol, to_target)

    allowed = node["valid"]
    for p, (old, new) in enumerate(zip((node["ha"], node["dr"], node["tg"]), new_props)):
        allowed &= ~act[f"pre_mask{p}"] | (old == act[f"pre_value{p}"])
        code = act[f"eff_code{p}"]
        # KEEP: unchanged; SET_*: the guaranteed value; FREE: the geometry decides.
        allowed &= (code == FREE) | (new == jnp.where(code == KEEP, old, code == SET_TRUE))

    ox, oy, radius = obstacles[:, 0], obstacles[:, 1], obstacles[:, 2]
    active = radius > 0  # radius 0 pads a batch to a common obstacle count
    px = x + c * act["path_x"] - s * act["path_y"]  # [S] points along the primitive
    py = y + s * act["path_x"] + c * act["path_y"]
    gaps_sq = jnp.square(px[:, None] - ox[None, :]) + jnp.square(py[:, None] - oy[None, :])
    allowed &= jnp.all(~active[None, :] | (gaps_sq > jnp.square(radius[None, :] + tol.robot_radius)))
    if kick:  # and the ball's path
        start, end = jnp.stack([node["bx"], node["by"]]), jnp.stack([nbx, nby])
        ball_gaps = jax.vmap(lambda o: geometry.segment_distance(start, end, o))(obstacles[:, :2])
        allowed &= jnp.all(~active | (ball_gaps > radius + tol.ball_radius))
    bound = _actions_to_go(model, options, nx, ny, nc, ns, nbx, nby, *to_target[1:], *new_props)
    return dict(x=nx, y=ny, th=nth, bx=nbx, by=nby, ha=new_props[0], dr=new_props[1], tg=new_props[2],
                allowed=allowed, bound=bound)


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


def _root_layer(problems: Problem, options: SearchOptions, pool: int):
    """Layer 0: scenario b's start in slot b."""
    batch = problems.robot.shape[0]

    def one(problem):
        x, y, th = problem.robot[0], problem.robot[1], geometry.wrap_angle(problem.robot[2])
        props = propositions.evaluate(x, y, jnp.cos(th), jnp.sin(th), problem.ball[0], problem.ball[1],
                                      problem.target[0], problem.target[1], options.tolerances)
        return jnp.stack([x, y, th]), jnp.stack(props)

    pose, props = jax.vmap(one)(problems)
    pad = lambda v, fill: jnp.concatenate([v, jnp.full((pool - batch,) + v.shape[1:], fill, v.dtype)])
    return dict(scenario=pad(jnp.arange(batch, dtype=jnp.int32), NO_SCENARIO), pose=pad(pose, 0),
                ball=pad(problems.ball, 0), props=pad(props, False), elapsed=jnp.zeros(pool),
                parent=jnp.full(pool, NO_PARENT, jnp.int32), action=jnp.full(pool, NO_ACTION, jnp.int32),
                valid=jnp.arange(pool) < batch)


def _duplicates(options: SearchOptions, succ: dict, owner, elapsed, keep):
    """[M] bool (flat, node-major): kept successors of which another of the same scenario, in the same grid cell
    with the same propositions and ball cell, is faster, or as fast and earlier.

    By hashing the cells into a table of >= 2M slots.  A slot's winner (its
    fastest, then earliest, successor) settles its own cell exactly; the
    successors of other cells in that slot are hashed again, with another
    seed, until none is left.  Every round settles at least the winner's cell,
    so the loop ends, and the answer does not depend on what else is in the
    table (it would if a collision simply kept both, as a single round must).
    """
    cell_xy, cell_th = options.dedup_cell
    n = elapsed.shape[0]
    cells = [owner] + [jnp.floor(succ[k] / cell).astype(jnp.int32) for k, cell in (
        ("x", cell_xy), ("y", cell_xy), ("th", cell_th), ("bx", cell_xy), ("by", cell_xy))]
    cells.append(succ["ha"].astype(jnp.int32) + 2 * succ["dr"].astype(jnp.int32) + 4 * succ["tg"].astype(jnp.int32))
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
    """[A, N] int32: each True entry's 1-based rank among the True entries of `mask` [A, N] in pool order
    (node-major: slot, then action).  A prefix sum over the N slots and a running sum over the A actions,
    not a prefix sum over all N * A successors."""
    rows = [mask[0].astype(jnp.int32)]
    for a in range(1, mask.shape[0]):
        rows.append(rows[-1] + mask[a])
    within = jnp.stack(rows)  # [A, N]: up to and including this action, in this slot
    return (_prefix_sum(within[-1]) - within[-1])[None, :] + within


def _slot_min(value, mask):
    """[N]: the least `value` [A, N] over each slot's actions where `mask`; BIG where none."""
    return functools.reduce(jnp.minimum, [jnp.where(mask[a], value[a], BIG) for a in range(value.shape[0])])


def _cap_per_scenario(priority, keep, slot_owner, limit, levels: int):
    """At most `limit[b]` of scenario b's kept successors, smallest priority first, then in pool order.

    [A, N] arrays, `slot_owner` [N]: each slot's scenario (the batch size where none); the slots are grouped
    by scenario.  Returns the chosen ones and, per scenario, the smallest priority dropped (BIG if none).
    What depends on the scenario is gathered per slot ([N]), not per successor.
    """
    batch = limit.shape[0]
    counts = jnp.zeros(batch * levels, jnp.int32).at[jnp.where(keep, slot_owner[None, :], batch) * levels
                                                     + priority].add(1, mode="drop").reshape(batch, levels)
    threshold, room = _fill(counts, limit)  # [B]
    at_counts = jnp.where(threshold < levels, jnp.take_along_axis(
        counts, jnp.minimum(threshold, levels - 1)[:, None], 1)[:, 0], 0)
    of = jnp.minimum(slot_owner, batch - 1)
    slot_threshold, slot_room = threshold[of][None, :], room[of][None, :]  # [1, N]
    slot_before = (jnp.cumsum(at_counts) - at_counts)[of][None, :]  # at-threshold successors of earlier scenarios
    at = keep & (priority == slot_threshold)
    rank = _rank_in_pool_order(at) - slot_before  # 1-based, within the scenario
    chosen = keep & ((priority < slot_threshold) | (at & (rank <= slot_room)))
    dropped = jnp.full(batch, BIG, jnp.int32).at[slot_owner].min(_slot_min(priority, keep & ~chosen), mode="drop")
    return chosen, dropped


def _cap_pool(priority, chosen, slot_owner, limit, batch: int, levels: int):
    """At most `limit` of all chosen successors, smallest priority first, then in pool order (earlier scenarios
    first).  [A, N] arrays; returns the selected ones and the smallest priority dropped per scenario."""
    counts = jnp.zeros(levels, jnp.int32).at[priority].add(chosen.astype(jnp.int32), mode="drop")
    threshold, room = _fill(counts[None], limit)
    at = chosen & (priority == threshold[0])
    selected = chosen & ((priority < threshold[0]) | (at & (_rank_in_pool_order(at) <= room[0])))
    dropped = jnp.full(batch, BIG, jnp.int32).at[slot_owner].min(_slot_min(priority, chosen & ~selected),
                                                                 mode="drop")
    return selected, dropped


def _next_layer(model: SearchModel, options: SearchOptions, problems: Problem, layer: dict, searching, d, *,
                depth: int, capacity: int, pool: int):
    """Layer d+1 of every scenario of the batch (`pool` slots) from layer d (N slots, its nodes first), in
    one vectorised step over the N x A successors (`_expand`, written for one successor, vmapped over the
    slots and scanned over the actions).

    The successors are [A, N] arrays; "pool order" is node-major (slot, then
    action), which keeps each scenario's successors together, as its slots are.
    The work on all M = N * A successors is a few elementwise passes: what is
    reduced per scenario is reduced over each slot's actions first, ranks in
    pool order come from a prefix sum over the slots, and the rare cases (a
    scenario over its capacity, the pool overflowing) run in `lax.cond`
    branches only when they occur.
    """
    batch, slots, num_actions = problems.robot.shape[0], layer["valid"].shape[0], model.delta.shape[0]
    levels = depth + 2  # selection priorities 0 ... depth + 1 (see `priority` below)
    slot_owner = jnp.where(layer["valid"], layer["scenario"], batch)  # [N]; batch: no scenario
    of = jnp.minimum(slot_owner, batch - 1)  # a gather index for every slot
    expanding = layer["valid"] & jnp.append(searching, False)[slot_owner]  # [N]
    target, obstacles = problems.target[of], problems.obstacles[of]  # [N, 2], [N, K, 3]
    bx, by = layer["ball"][:, 0], layer["ball"][:, 1]
    node = dict(x=layer["pose"][:, 0], y=layer["pose"][:, 1], th=layer["pose"][:, 2], c=layer["heading"][:, 0],
                s=layer["heading"][:, 1], bx=bx, by=by, ha=layer["props"][:, 0], dr=layer["props"][:, 1],
                tg=layer["props"][:, 2], valid=expanding,
                to_target=propositions.ball_to_target(bx, by, target[:, 0], target[:, 1]))
    per_node = jax.vmap(functools.partial(_expand, model, options), in_axes=(0, 0, 0, None))

    def one_action(_, act):
        """The successors of every node by one action.

        A scan over the actions, because its outputs are arrays in memory: XLA on a
        CPU otherwise fuses each successor's arithmetic into every consumer of its
        results and recomputes it there (about four times the work).
        """
        succ = per_node(target, obstacles, node, act)
        out = {k: succ[k] for k in ("x", "y", "th", "bx", "by", "ha", "dr", "tg", "allowed")}
        # Depth plus bound; BIG where the model forbids the successor.  The scan's only output that needs the bound:
        # a second one (whether it is kept) would have XLA compute the bound twice.
        return None, dict(out, priority=jnp.where(succ["allowed"], d + 1 + succ["bound"], BIG))

    _, succ = jax.lax.scan(one_action, None, _action_rows(model))  # each [A, N]
    succ["keep"] = succ["priority"] <= depth
    elapsed = layer["elapsed"][None, :] + model.duration[:, None]  # [A, N]
    rows = range(num_actions)
    # Each node's best goal: shortest elapsed time, then the ball nearest the target (both at the resolution of
    # TIE_SECONDS and TIE_METRES), then the lowest action.
    is_goal = succ["keep"] & succ["tg"]
    goal_time = jnp.where(is_goal, jnp.round(elapsed * (1 / TIE_SECONDS)), jnp.inf)  # [A, N]
    node_time = functools.reduce(jnp.minimum, [goal_time[a] for a in rows])
    goal_miss = jnp.where(goal_time == node_time[None, :], jnp.round(jnp.sqrt(
        jnp.square(succ["bx"] - target[None, :, 0]) + jnp.square(succ["by"] - target[None, :, 1])) * (
        1 / TIE_METRES)), jnp.inf)
    node_miss = functools.reduce(jnp.minimum, [goal_miss[a] for a in rows])
    node_action = jnp.zeros(slots, jnp.int32)
    for a in reversed(rows):  # the lowest action that attains both
        node_action = jnp.where(goal_miss[a] == node_miss, a, node_action)
    node_kept = functools.reduce(jnp.add, [succ["keep"][a].astype(jnp.int32) for a in rows])
    node_generated = functools.reduce(jnp.add, [succ["allowed"][a].astype(jnp.int32) for a in rows])
    keep = succ["keep"]
    if options.dedup_cell is not None:
        flat = lambda v: v.T.reshape(-1)  # [A, N] -> [M], node-major
        owner = jnp.broadcast_to(slot_owner[None, :], keep.shape)  # [A, N]
        duplicate = _duplicates(options, {k: flat(v) for k, v in succ.items()}, flat(owner), flat(elapsed),
                                flat(keep))
        # Goals are never expanded, so only the others need it (and the best goal above stays the best).
        keep = keep & ~(duplicate.reshape(slots, num_actions).T & ~succ["tg"])

    # Each scenario's best goal: its nodes' best goals reduced by time, then miss, then pool order.
    has_goal = node_time < jnp.inf
    per_scenario_min = lambda mask, value, fill: jnp.full(batch, fill, value.dtype).at[
        jnp.where(mask, slot_owner, batch)].min(value, mode="drop")
    timely = has_goal & (node_time == per_scenario_min(has_goal, node_time, jnp.inf)[of])
    nearest = timely & (node_miss == per_scenario_min(timely, node_miss, jnp.inf)[of])
    best_node = per_scenario_min(nearest, jnp.arange(slots, dtype=jnp.int32), slots)  # [B]
    found = best_node < slots
    best_action = node_action[jnp.minimum(best_node, slots - 1)]  # [B]; its slot: best_node (`slots`: none)

    # Priorities: depth plus bound; in a scenario's goal layer its other successors come last (kept for the
    # explored tree if room is left: nothing past a goal layer is searched) and its best goal is added after the
    # selection, in a slot held back for it.
    in_goal_layer = jnp.append(found, False)[slot_owner]  # [N]
    priority = jnp.where(keep, jnp.where(in_goal_layer[None, :], levels - 1, succ["priority"]), 0)
    kept = jnp.zeros(batch, jnp.int32).at[slot_owner].add(node_kept, mode="drop")  # before duplicates: a bound
    limit = capacity - found.astype(jnp.int32)  # [B]
    room = pool - jnp.sum(found)
    no_drops = jnp.full(batch, BIG, jnp.int32)
    chosen, dropped = jax.lax.cond(
        jnp.any(kept > limit), lambda: _cap_per_scenario(priority, keep, slot_owner, limit, levels),
        lambda: (keep, no_drops))
    selected, pool_dropped = jax.lax.cond(
        jnp.sum(jnp.minimum(kept, limit)) > room, lambda: _cap_pool(priority, chosen, slot_owner, room, batch, levels),
        lambda: (chosen, no_drops))
    selected = selected.at[best_action, best_node].set(True, mode="drop")

    # Compaction: slot j of the next layer takes the (j + 1)-th selected successor in pool order.
    position = _rank_in_pool_order(selected)  # [A, N]
    index = (jnp.arange(slots, dtype=jnp.int32)[None, :] * num_actions
             + jnp.arange(num_actions, dtype=jnp.int32)[:, None])  # [A, N]: the node-major flat index
    source = jnp.zeros(pool, jnp.int32).at[jnp.where(selected, position - 1, pool)].set(index, mode="drop")
    filled = jnp.arange(pool) < jnp.sum(selected)
    src_action, src_node = source % num_actions, source // num_actions
    gather = lambda keys, fill: jnp.where(filled[:, None], jnp.stack([succ[k][src_action, src_node] for k in keys],
                                                                     -1), fill)
    written = dict(scenario=jnp.where(filled, slot_owner[src_node], NO_SCENARIO),
                   pose=gather(("x", "y", "th"), 0.0), ball=gather(("bx", "by"), 0.0),
                   props=gather(("ha", "dr", "tg"), False),
                   elapsed=jnp.where(filled, elapsed[src_action, src_node], 0.0),
                   parent=jnp.where(filled, src_node, NO_PARENT), action=jnp.where(filled, src_action, NO_ACTION),
                   valid=filled)
    # The successors' cosines and sines of heading, by rotation (no trigonometric call per node).
    turn = model.turn_cs[src_action]  # [pool, 2]
    parent_c, parent_s = layer["heading"][src_node, 0], layer["heading"][src_node, 1]
    written["heading"] = jnp.where(filled[:, None], jnp.stack([parent_c * turn[:, 0] - parent_s * turn[:, 1],
                                                                parent_s * turn[:, 0] + parent_c * turn[:, 1]], -1),
                                   jnp.array([1.0, 0.0]))
    goal_slot = jnp.where(found, position[best_action, jnp.minimum(best_node, slots - 1)] - 1, 0)
    # Dropping nodes of a goal layer loses nothing: the answer's depth is this layer's.
    dropped = jnp.where(found, BIG, dropped)
    pool_dropped = jnp.where(found, BIG, pool_dropped)
    count = lambda mask, owners, weight=1: jnp.zeros(batch, jnp.int32).at[jnp.where(mask, owners, batch)].add(
        weight, mode="drop")
    alive = count(filled, written["scenario"]) > 0
    return (written, found, goal_slot, dropped, pool_dropped, count(expanding, slot_owner),
            count(expanding, slot_owner, node_generated), alive)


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


def search(model: SearchModel, problems: Problem, *, depth: int, capacity: int, pool: int | None = None,
           options: SearchOptions = SearchOptions()) -> SearchResult:
    """Plan a batch of scenarios (every array of `problems` has a leading axis B).

    `depth`, `capacity`, `pool` and `options` are static.  Each layer keeps at
    most `capacity` nodes of a scenario and `pool` nodes of the whole batch
    (default B * capacity: the capacity alone limits).  The batch shares one pool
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
    pool = batch * capacity if pool is None else pool
    if not 1 <= depth <= MAX_DEPTH:
        raise ValueError(f"depth: must be in [1, {MAX_DEPTH}] (got {depth})")
    if capacity < 1:
        raise ValueError(f"capacity: must be >= 1 (got {capacity})")
    if pool < batch:
        raise ValueError(f"pool: must be >= the batch size {batch}, one slot per scenario's start (got {pool})")
    root = _root_layer(problems, options, pool)
    empty = dict(scenario=NO_SCENARIO, parent=NO_PARENT, action=NO_ACTION)
    tree = {k: jnp.concatenate([v[None], jnp.full((depth,) + v.shape, empty.get(k, 0), v.dtype)])
            for k, v in root.items()}
    next_layer = functools.partial(_next_layer, model, options, problems, depth=depth, capacity=capacity, pool=pool)
    # A layer whose nodes fit into its first quarter is expanded from that quarter alone: the same successors
    # and answer, a quarter of the work (the first and last layers of a batch's search are nearly empty).
    part = pool // _SHRINK if pool // _SHRINK >= batch else pool

    def expand(layer, searching, d):
        if part == pool:
            return next_layer(layer, searching, d)
        return jax.lax.cond(jnp.sum(layer["valid"]) <= part,
                            lambda: next_layer({k: v[:part] for k, v in layer.items()}, searching, d),
                            lambda: next_layer(layer, searching, d))

    def step(carry):
        (d, tree, heading, searching, found, found_at, goal_slot, dropped, pool_dropped, expanded, generated,
         deepest) = carry
        (written, layer_found, layer_goal, layer_dropped, layer_pool_dropped, layer_expanded, layer_generated,
         alive) = expand(dict({k: v[d] for k, v in tree.items()}, heading=heading), searching, d)
        tree = {k: jax.lax.dynamic_update_index_in_dim(tree[k], written[k], d + 1, 0) for k in tree}
        found_at = jnp.where(layer_found, d + 1, found_at)  # only a searching scenario finds a goal
        goal_slot = jnp.where(layer_found, layer_goal, goal_slot)
        dropped = jnp.minimum(dropped, layer_dropped)
        pool_dropped = jnp.minimum(pool_dropped, layer_pool_dropped)
        deepest = jnp.where(alive, d + 1, deepest)
        searching = searching & ~layer_found & alive & (d + 1 < depth)
        return (d + 1, tree, written["heading"], searching, found | layer_found, found_at, goal_slot, dropped,
                pool_dropped, expanded + layer_expanded, generated + layer_generated, deepest)

    root_goal = root["props"][:batch, BALL_TARG]
    zeros, none = jnp.zeros(batch, jnp.int32), jnp.full(batch, BIG, jnp.int32)
    # The current layer's headings as cosine and sine [N, 2], carried beside the tree.
    heading = jnp.stack([jnp.cos(root["pose"][:, 2]), jnp.sin(root["pose"][:, 2])], -1)
    init = (jnp.int32(0), tree, heading, ~root_goal, root_goal, zeros, jnp.arange(batch, dtype=jnp.int32), none, none,
            zeros, zeros, zeros)
    _, tree, _, _, found, found_at, goal_slot, dropped, pool_dropped, expanded, generated, deepest = (
        jax.lax.while_loop(lambda c: (c[0] < depth) & c[3].any(), step, init))
    tree = Tree(**tree)
    result_depth = jnp.where(found, found_at, deepest)
    acts, rows = jax.vmap(functools.partial(_read_plan, max_depth=depth), in_axes=(None, 0, 0, 0))(
        tree, found, result_depth, goal_slot)
    dropped = jnp.minimum(dropped, pool_dropped)
    proven = lambda drop: jnp.where(found, drop > result_depth, drop > depth)
    return SearchResult(tree=tree, found=found, exact=proven(dropped), pool_exact=proven(pool_dropped),
                        depth=result_depth.astype(jnp.int32), actions=acts, poses=rows["pose"], ball=rows["ball"],
                        props=rows["props"], elapsed=rows["elapsed"], min_dropped_bound=dropped,
                        nodes_expanded=expanded, nodes_generated=generated)
