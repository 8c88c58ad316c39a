"""The admissible bound on the actions still needed from a node, kick included.

Two parts, the larger counts:

- geometry (`Pruning.time_bound`): the distance to the disc that holds every kick pose and the heading
  error beyond the tolerance, combined through the linear programme of `step_lp_vertices` over what each walking
  primitive can do at most (its `Reach`), plus the kick.  Where every primitive turns one way, the turn is
  counted the long way round when the short way is the other way, and a full turn more when the directions the
  robot can travel in while turning less (a cone, as the turn is monotone) miss the disc (`cone_bound`);
- the planning-graph level of the node's propositions (`graphplan_bound`);
- for a model that has one, the walking primitives still needed by the table of `cost_to_go` (`table_bound`).

The bound holds for any successor model whose every walking step stays within the `Reach` it was built from:
the table model's means exactly (`Reach.of_table`), or what the robot was measured to do at most in physics.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools

import jax
import jax.numpy as jnp
import numpy as np

from nao_plan import geometry, graphplan
from nao_plan.effects import EffectModel
from nao_plan.layered.cost_to_go import CostToGo, lookup
from nao_plan.layered.types import BIG, SearchOptions, pytree_dataclass
from nao_plan.schema import Schema

_EPS_M, _EPS_RAD = 1e-4, 1e-4  # slack that keeps the float32 bound below the float64 truth


@dataclasses.dataclass(frozen=True, eq=False)
class Reach:
    """The most each walking primitive (W of them) does in one application: the bound's premises."""

    step: np.ndarray  # [W] m, the longest chord from the start to the end of the primitive
    turn: np.ndarray  # [W, 2] rad, the least and the largest heading change
    chord: np.ndarray  # [W, 2] rad, the least and the largest direction of that chord from the start heading

    @classmethod
    def of_table(cls, effects: EffectModel) -> "Reach":
        """An effect table's walking primitives do exactly their means (with sequels: one of their means after each
        predecessor)."""
        walking = np.array([k != "kick" for k in effects.kinds])
        mean = effects.means()[walking]  # [W, R, 3]
        chord = np.arctan2(mean[..., 1], mean[..., 0])
        return cls(step=np.hypot(mean[..., 0], mean[..., 1]).max(1),
                   turn=np.stack([mean[..., 2].min(1), mean[..., 2].max(1)], 1),
                   chord=np.stack([chord.min(1), chord.max(1)], 1))


@pytree_dataclass
class Bound:
    """The bound's constants, from a `Reach` and a schema, V vertices of the step LP's dual."""

    goal_level: jax.Array  # [8] int32, planning-graph level by `graphplan.state_index`
    step_dual: jax.Array  # [V, 2] vertices of the dual of the step LP (see `step_lp_vertices`)
    can_move: jax.Array  # [] bool: some walking primitive translates
    can_turn: jax.Array  # [] bool: some walking primitive turns
    turn_sign: jax.Array  # [] float: +1 or -1 if every primitive turns one way only, else 0
    travel_cone: jax.Array  # [2] the least and the largest direction of travel from the heading, in the turn sign
    kick_needs_ball: jax.Array  # [] bool: the schema's kick requires HaBall
    kick_needs_heading: jax.Array  # [] bool: the schema's kick requires BallDir
    cost: CostToGo | None  # the tabulated bound of the model's own walks; None: none


def make_bound(reach: Reach, schema: Schema, kinds, cost: CostToGo | None = None) -> Bound:
    """The bound for a schema and primitives of these `kinds` whose walking ones stay within `reach`; `cost`: the
    table of `cost_to_go` for walks that do exactly the displacements it was built from (the table model)."""
    low, high = reach.turn[:, 0], reach.turn[:, 1]
    turn_sign = 0.0  # both ways (or none)
    if np.all(low >= 0) and np.any(high > 0):
        turn_sign = 1.0
    elif np.all(high <= 0) and np.any(low < 0):
        turn_sign = -1.0
    # Each translating primitive moves along its chord, at an angle from the heading it starts with.
    moving = reach.step > 0
    chord = turn_sign * reach.chord[moving]
    travel_cone = (chord.min(), chord.max()) if len(chord) else (0.0, 2 * np.pi)
    turn = np.maximum(np.abs(low), np.abs(high))
    # The distance and heading bounds hold only if the kick needs the ball in the zone and the heading aligned.
    kick_pre = dict(schema.row("kick").pre)  # every effect table holds a kick
    # The table counts the walks up to a kick pose: a bound only if the kick needs the ball in the zone, aligned.
    if kick_pre.get("HaBall") is not True or kick_pre.get("BallDir") is not True:
        cost = None
    f32 = lambda a: jnp.asarray(a, jnp.float32)
    return Bound(goal_level=jnp.asarray(graphplan.goal_levels(schema, set(kinds)), jnp.int32),
                 step_dual=f32(step_lp_vertices(reach.step, turn)), can_move=jnp.asarray(bool(np.any(moving))),
                 can_turn=jnp.asarray(bool(np.any(turn > 0))), turn_sign=f32(turn_sign), travel_cone=f32(travel_cone),
                 kick_needs_ball=jnp.asarray(kick_pre.get("HaBall") is True),
                 kick_needs_heading=jnp.asarray(kick_pre.get("BallDir") is True), cost=cost)


def step_lp_vertices(step: np.ndarray, turn: np.ndarray) -> np.ndarray:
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


def _turns_mod(angle):
    """`angle` modulo 2 pi, in [0, 2 pi), by a floor (XLA's remainder costs several times more on a CPU)."""
    return angle - (2 * jnp.pi) * jnp.floor(angle * (0.5 / jnp.pi))


def actions_to_go(bound: Bound, options: SearchOptions, x, y, c, s, bx, by, ux, uy, ha, dr, tg, row=None):
    """Admissible lower bound (int32 scalar) on the actions, kick included, from a node: the robot at (x, y)
    heading (c, s) = (cos, sin), the ball at (bx, by), (ux, uy) the unit vector from the ball to the target, the
    node's propositions HaBall, BallDir, BallTarg, and its row of the tabulated bound (`CostToGo.row_of_action` of
    the action that led to it; None: standing)."""
    tol = options.tolerances
    h = jnp.int32(0)
    if options.pruning.time_bound:
        # Every kick pose lies in a disc of radius `kick_disc` around a centre k behind the ball.
        kx, ky = bx - tol.kick_centre * ux, by - tol.kick_centre * uy
        gap = geometry.norm(kx - x, ky - y)
        distance = jnp.maximum(gap - tol.kick_disc - _EPS_M, 0.0) * bound.kick_needs_ball
        # The aligning turn, counter-clockwise (the approximation's error is inside the slack _EPS_RAD).
        error = geometry.atan2_fast(c * uy - s * ux, c * ux + s * uy)
        two_way = jnp.maximum(jnp.abs(error) - tol.heading - _EPS_RAD, 0.0)
        # Primitives that turn one way only must turn the long way round when the short way is the other way: the
        # total turn R of a plan lies in [e - tol, e + tol] + 2 pi k (e: this way's error in [0, 2 pi)).  The
        # first such window is [low, high]; the next starts at `later`.
        one_way = _turns_mod(bound.turn_sign * error)
        wrapped = one_way > 2 * jnp.pi - tol.heading  # aligned already, from the far side
        low = jnp.where(wrapped, 0.0, jnp.maximum(one_way - tol.heading, 0.0))
        high = jnp.where(wrapped, one_way + tol.heading - 2 * jnp.pi, one_way + tol.heading)
        later = jnp.where(wrapped, one_way - tol.heading, one_way - tol.heading + 2 * jnp.pi)
        # With a turn of at most `high`, turned monotonically, every step travels within the cone of directions
        # [cone_0, high + cone_1] from the start heading; if that cone misses the disc of kick poses, the plan
        # must take the next window.
        dx, dy = kx - x, ky - y
        bearing = _turns_mod(bound.turn_sign * geometry.atan2_fast(c * dy - s * dx, c * dx + s * dy))
        half_angle = geometry.atan2_fast(jnp.float32(tol.kick_disc), jnp.sqrt(
            jnp.maximum(gap * gap - tol.kick_disc ** 2, 0.0))) + _EPS_RAD  # the disc as seen from here
        start = bound.travel_cone[0] - half_angle
        width = high + bound.travel_cone[1] + half_angle - start
        in_cone = _turns_mod(bearing - start) <= width
        reachable = (distance == 0) | (width >= jnp.pi) | in_cone | ~bound.kick_needs_ball
        reachable = reachable | (not options.pruning.cone_bound)
        one_way_turn = jnp.maximum(jnp.where(reachable, low, later) - _EPS_RAD, 0.0)
        turn = jnp.where(bound.turn_sign == 0, two_way, one_way_turn) * bound.kick_needs_heading
        # The largest of a few terms, as a chain of maximums: XLA on a CPU runs a tiny reduction per element
        # about ten times slower.
        lp = functools.reduce(jnp.maximum, [bound.step_dual[v, 0] * distance + bound.step_dual[v, 1] * turn
                                            for v in range(bound.step_dual.shape[0])])
        stuck = ((distance > 0) & ~bound.can_move) | ((turn > 0) & ~bound.can_turn)
        h = jnp.where(stuck, BIG, jnp.ceil(lp).astype(jnp.int32) + 1)  # + 1: the kick
    if has_table(bound, options):
        h = jnp.maximum(h, lookup(bound.cost, x, y, c, s, bx, by, ux, uy, row)[0])
    if options.pruning.graphplan_bound:
        # The 8-entry table by selects, not a gather (cheaper per element on a CPU).
        level = bound.goal_level
        pick = lambda t: jnp.where(dr, jnp.where(ha, level[t + 3], level[t + 2]), jnp.where(ha, level[t + 1],
                                                                                             level[t]))
        h = jnp.maximum(h, jnp.where(tg, pick(4), pick(0)))
    return jnp.where(tg, 0, h)


def has_table(bound: Bound, options: SearchOptions) -> bool:
    """The bound has the tabulated part and the options use it (raises if it was built for other tolerances)."""
    if not options.pruning.table_bound or bound.cost is None:
        return False
    if bound.cost.tolerances != options.tolerances:
        raise ValueError(f"options.tolerances: must be those the bound's table was built for, "
                         f"{bound.cost.tolerances} (got {options.tolerances})")
    return True


def seconds_to_go(bound: Bound, options: SearchOptions, x, y, c, s, bx, by, ux, uy, tg, row=None):
    """Admissible lower bound (float32 scalar) on the seconds still needed from a node, kick included: the table's
    (`cost_to_go`) where the model has one, else 0; `row` as for `actions_to_go`."""
    if not has_table(bound, options):
        return jnp.float32(0.0)
    return jnp.where(tg, 0.0, lookup(bound.cost, x, y, c, s, bx, by, ux, uy, row)[1])
