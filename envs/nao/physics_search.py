"""The search tree built from physics: every depth layer rolled out from the real physical states of the layer above.

The physics successor model of `nao_plan.layered`: each node carries the full physical state of its robot and ball
(MuJoCo's state, the motion controller's state, the gyro reading), and layer d + 1 is one batch of rollouts of every
applicable action from every kept node of layer d (`search`). The primitives run as a plan's step runs in `execute`:
a walking primitive for its quantum through the walk engine, carrying on from the node's gait; the kick walks up to
the ball, turning to aim at the target (`motion.aim`), kicks, and the ball is followed until it rests or has passed
its closest approach to the target (the table model's kicked ball stops at that point when it is within the target's
radius, so the two models' goals mean the same). A rollout whose robot fell or that pushed the ball before a kick
(`PUSH_SPEED`), or a kick that did not begin within `motion.APPROACH_SECONDS`, gives no successor. The kick takes
the foot on the ball's side, and the plan names the foot each of its kicks was rolled out with (`Searched.feet`), so
that running the plan again does what the search saw. Propositions, rules, bound, goal test, tie-break, capacity and
the statuses are the search's own (`nao_plan.layered`); the bound is built from what the robot was measured to do at
most (`physics_reach`), so that it stays admissible for the physics.
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from nao_plan import layered
from nao_plan.effects import EffectModel, primitive
from nao_plan.envs.nao import constants, kick_watch, motion, rollouts
from nao_plan.envs.nao.kick_watch import PUSH_SPEED
from nao_plan.layered.rules import side_of, turns_allowed
from nao_plan.layered.table import PATH_SAMPLES
from nao_plan.layered.types import Successors, pytree_dataclass
from nao_plan.planner import PlanBatch

REACH_SIGMAS = 4.0  # the bound's premises: a walking primitive does at most its calibrated mean and this many sigmas

@pytree_dataclass
class PhysicsModel:
    """The successor model whose successors are rollouts: `inputs` of an action are what its rollouts gave."""

    rules: layered.Rules

    walks_move_ball = True  # a walking robot may push the ball

    def successors(self, nodes, inputs: Successors, kick: bool, options) -> Successors:
        return inputs


def physics_reach(effects: EffectModel, sigmas: float = REACH_SIGMAS) -> layered.Reach:
    """What each walking primitive of a calibrated table does at most: its mean displacement `sigmas` standard
    deviations out, every way (the chord's length and direction over the box of those displacements)."""
    walking = [i for i, k in enumerate(effects.kinds) if k != "kick"]
    step, turn, chord = [], [], []
    for i in walking:
        spread = sigmas * np.sqrt(np.maximum(np.diag(effects.cov[i]), 0.0))
        low, high = effects.mean[i] - spread, effects.mean[i] + spread
        corners = np.array([(x, y) for x in (low[0], high[0]) for y in (low[1], high[1])])
        step.append(np.hypot(np.abs(corners[:, 0]).max(), np.abs(corners[:, 1]).max()))
        turn.append((low[2], high[2]))
        if low[0] <= 0 <= high[0] and low[1] <= 0 <= high[1]:  # the box holds the start: any direction
            chord.append((-math.pi, math.pi))
        else:
            angles = np.unwrap(np.arctan2(corners[:, 1], corners[:, 0]))
            chord.append((angles.min(), angles.max()))
    return layered.Reach(step=np.array(step), turn=np.array(turn), chord=np.array(chord))


class Rolled(NamedTuple):
    """The outcomes of R rollouts (numpy) and the robots after them."""

    robots: rollouts.Robots
    torso: np.ndarray  # [R, 3] x, y, yaw at the end
    ball: np.ndarray  # [R, 2] (a kick that reached the target: where the ball passed nearest its centre)
    done: np.ndarray  # [R] bool: done (no fall, no push of the ball before a kick, a kick began in time)
    fell: np.ndarray  # [R] bool
    pushed: np.ndarray  # [R] bool: a walk, or a kick's approach, pushed the ball (PUSH_SPEED)
    duration: np.ndarray  # [R] s (a kick: from its ask until it ended, the approach included)
    seconds: np.ndarray  # [R] s rolled out (a kick: until its ball was left, the roll included)
    path: np.ndarray  # [R, S, 2] the torso along the primitive
    ticks: int  # control ticks rolled out, summed over the robots


def _path(torsos: list, length: int) -> np.ndarray:
    """[S, 2]: the torso's (x, y) at PATH_SAMPLES even fractions of the first `length` ticks of a trajectory."""
    at = np.maximum(1, np.round(np.arange(1, PATH_SAMPLES + 1) * length / PATH_SAMPLES)).astype(int) - 1
    return np.array([torsos[min(t, len(torsos) - 1)][:2] for t in at])


def roll_walks(engine, robots: rollouts.Robots, names) -> Rolled:
    """Each robot walks its primitive (`names` [R], walking primitives) for the primitive's quantum."""
    count = len(robots)
    actions = np.stack([motion.primitive_action(n) for n in names])
    ticks = np.array([round(primitive(n).duration / constants.CONTROL_DT) for n in names])
    torso, ball, path = np.zeros((count, 3)), np.zeros((count, 2)), np.zeros((count, PATH_SAMPLES, 2))
    fell, pushed = np.zeros(count, bool), np.zeros(count, bool)
    ball_before, speed_before = engine.read(robots).ball, np.linalg.norm(engine.ball_velocity(robots), axis=-1)
    parts, order = [], []
    for length in np.unique(ticks):  # the primitives of one quantum together
        rows = np.flatnonzero(ticks == length)
        group, trace = engine.run(rollouts.take(robots, rows), actions[rows], int(length))
        fell[rows] = trace.fallen.any(0)
        moves = np.diff(np.concatenate([ball_before[rows][None], trace.ball]), axis=0)  # [T, R, 2] per tick
        speeds = np.concatenate([speed_before[rows][None], np.linalg.norm(moves, axis=-1) / constants.CONTROL_DT])
        pushed[rows] = (np.diff(speeds, axis=0) > PUSH_SPEED).any(0)
        torso[rows], ball[rows] = trace.torso[-1], trace.ball[-1]
        path[rows] = np.stack([_path(list(trace.torso[:, j]), int(length)) for j in range(len(rows))])
        parts.append(group)
        order.append(rows)
    robots_after = rollouts.take(rollouts.concatenate(parts), np.argsort(np.concatenate(order)))
    return Rolled(robots=robots_after, torso=torso, ball=ball, done=~fell & ~pushed, fell=fell, pushed=pushed,
                  duration=ticks * constants.CONTROL_DT, seconds=ticks * constants.CONTROL_DT, path=path,
                  ticks=int(ticks.sum()))


def roll_kicks(engine, robots: rollouts.Robots, targets, radius: float, follow_misses: bool, feet=None,
               stop_on_push: bool = True) -> Rolled:
    """Each robot runs the kick primitive: walks up to the ball, turning to aim at its target, until the kick begins
    (within `motion.APPROACH_SECONDS`), kicks, and the ball is followed until it rests, or, once the ball has come
    within `radius` of its robot's target ([R, 2]), until it has passed its closest approach; unless
    `follow_misses`, a ball whose closest approach is outside the radius is not followed to rest either (its kick
    cannot be a goal). An approach that pushes the ball (`PUSH_SPEED`) chases it: that kick is not done (unless
    not `stop_on_push`: then only `pushed` says so, and it goes on).  `feet` [R]: each kick's foot ('left',
    'right', or None: the one on the ball's side; default None for all)."""
    count = len(robots)
    targets = np.asarray(targets, float)
    ask = np.stack([motion.primitive_action("kick", foot) for foot in ([None] * count if feet is None else feet)])
    rest = np.zeros(4, np.float32)
    watched = kick_watch.start(np.linalg.norm(engine.ball_velocity(robots), axis=-1))
    done, fell, pushed = np.zeros(count, bool), np.zeros(count, bool), np.zeros(count, bool)
    torso, ball = np.zeros((count, 3)), engine.read(robots).ball
    trajectories = [[] for _ in range(count)]
    active, group = np.arange(count), robots
    finished, parts, ticks = [], [], 0
    while active.size:
        previous = ball[active]
        walking_up = watched.phase[active] == kick_watch.APPROACHING
        group, tick = engine.tick(group, np.where(walking_up[:, None], ask[active], rest), targets[active])
        ticks += active.size
        for j, i in enumerate(active):
            if watched.phase[i] < kick_watch.ROLLING:
                trajectories[i].append(tick.torso[j])
        torso[active], ball[active] = tick.torso, tick.ball
        now, verdict = kick_watch.watch(rollouts.take(watched, active), previous, tick.ball, tick.kicking,
                                        targets[active], radius, follow_misses)
        watched = rollouts.put(watched, active, now)
        pushed[active] |= verdict.pushing
        fell[active] |= tick.fallen
        stop = verdict.settled | verdict.late | (verdict.pushing & stop_on_push) | tick.fallen
        done[active[verdict.settled & ~tick.fallen]] = True
        if stop.any():
            finished.append(active[stop])
            parts.append(rollouts.take(group, np.flatnonzero(stop)))
            active, group = active[~stop], rollouts.take(group, np.flatnonzero(~stop))
    robots_after = rollouts.take(rollouts.concatenate(parts), np.argsort(np.concatenate(finished)))
    reached = watched.closest <= radius
    ball = np.where(reached[:, None], watched.nearest, ball)
    path = np.stack([_path(t, len(t)) if t else np.zeros((PATH_SAMPLES, 2)) for t in trajectories])
    return Rolled(robots=robots_after, torso=torso, ball=ball, done=done, fell=fell, pushed=pushed,
                  duration=watched.ended * constants.CONTROL_DT, seconds=watched.elapsed * constants.CONTROL_DT,
                  path=path, ticks=ticks)


class LayerCost(NamedTuple):
    """What building one layer cost."""

    depth: int  # the layer built
    nodes: int  # nodes expanded
    rollouts: int
    physics_steps: int
    seconds: float
    beyond_reach: int  # walking rollouts that moved or turned more than the bound's `Reach` allows (it should be 0)
    pushes: int  # walks and kick approaches that pushed the ball (no successor)


def _beyond_reach(reach: layered.Reach, kinds, layer, pairs, torso) -> int:
    """How many of the walking rollouts `pairs` [R, 2] (action, slot), ended at `torso` [R, 3], left their
    primitive's reach from the slot's pose."""
    walking = np.cumsum([k != "kick" for k in kinds]) - 1  # each action's row of the reach
    start = layer.pose[pairs[:, 1]]
    dx, dy = torso[:, 0] - start[:, 0], torso[:, 1] - start[:, 1]
    turn = np.remainder(torso[:, 2] - start[:, 2] + np.pi, 2 * np.pi) - np.pi
    w = walking[pairs[:, 0]]
    beyond = (np.hypot(dx, dy) > reach.step[w]) | (turn < reach.turn[w, 0]) | (turn > reach.turn[w, 1])
    return int(beyond.sum())


class _LayerRollout(NamedTuple):
    """A layer's rollouts: every applicable (action, slot) pair of the layer above."""

    successors: Successors  # [A, N]
    robots: rollouts.Robots | None  # [R] after each pair, in the order of `pairs` (None: nothing was applicable)
    pairs: np.ndarray  # [R, 2] (action, slot)
    fell: np.ndarray  # [A, N] bool
    ticks: int  # control ticks rolled out
    beyond_reach: int  # walks that went beyond the bound's `Reach`
    pushes: int  # walks and kick approaches that pushed the ball


def _rollout_layer(engine, layer, robots: rollouts.Robots, applicable, targets, names, kinds, radius: float,
                   follow_misses: bool, reach: layered.Reach) -> _LayerRollout:
    """Every applicable (action, slot) pair of `layer` (host arrays; `applicable` [A, N]) rolled out from the slot's
    robot (`robots` row j: slot j)."""
    num_actions, slots = applicable.shape
    pairs = np.argwhere(applicable)
    x, y, theta = (np.zeros((num_actions, slots)) for _ in range(3))
    ball = np.zeros((num_actions, slots, 2))
    done, fell = np.zeros((num_actions, slots), bool), np.zeros((num_actions, slots), bool)
    duration = np.zeros((num_actions, slots))
    path = np.zeros((num_actions, slots, PATH_SAMPLES, 2))
    is_kick = np.array([kinds[a] == "kick" for a in pairs[:, 0]], bool)
    parts, order, ticks, beyond, pushes = [], [], 0, 0, 0
    for kicks in (False, True):
        chosen = pairs[is_kick == kicks]
        if not len(chosen):
            continue
        start = rollouts.take(robots, chosen[:, 1])
        if kicks:
            rolled = roll_kicks(engine, start, targets[chosen[:, 1]], radius, follow_misses)
        else:
            rolled = roll_walks(engine, start, [names[a] for a in chosen[:, 0]])
            beyond = _beyond_reach(reach, kinds, layer, chosen, rolled.torso)
        a, n = chosen[:, 0], chosen[:, 1]
        x[a, n], y[a, n], theta[a, n] = rolled.torso.T
        ball[a, n], done[a, n], fell[a, n] = rolled.ball, rolled.done, rolled.fell
        duration[a, n], path[a, n] = rolled.duration, rolled.path
        pushes += int(rolled.pushed.sum())
        parts.append(rolled.robots)
        order.append(np.flatnonzero(is_kick == kicks))
        ticks += rolled.ticks
    turn = theta - layer.pose[None, :, 2]
    f32 = lambda v: jnp.asarray(v, jnp.float32)
    successors = Successors(x=f32(x), y=f32(y), theta=f32(np.mod(theta + np.pi, 2 * np.pi) - np.pi),
                            turn_cos=f32(np.cos(turn)), turn_sin=f32(np.sin(turn)), ball_x=f32(ball[..., 0]),
                            ball_y=f32(ball[..., 1]), done=jnp.asarray(done), duration=f32(duration),
                            path_x=f32(path[..., 0]), path_y=f32(path[..., 1]))
    after = rollouts.take(rollouts.concatenate(parts), np.argsort(np.concatenate(order))) if parts else None
    return _LayerRollout(successors=successors, robots=after, pairs=pairs, fell=fell, ticks=ticks,
                         beyond_reach=beyond, pushes=pushes)


class _Steps(NamedTuple):
    """The search's compiled stages for one configuration (each compiles once per batch shape)."""

    root: object  # problems -> carry
    applicable: object  # (rules, props [N, P]) -> [A, N] bool
    turns: object  # (rules, layer, targets [N, 2]) -> [A, N] bool: what the two-way reading allows at each slot
    layer: object  # (model, problems, carry, inputs) -> (carry, source node [N], source action [N])
    result: object  # carry -> SearchResult


_COMPILED: dict = {}


def _steps(options, depth: int, capacity: int, pool: int) -> _Steps:
    key = (options, depth, capacity, pool)
    if key not in _COMPILED:
        def layer(model, problems, carry, inputs):
            selection = layered.expand_and_select(model, options, problems, carry.layer, carry.searching, carry.d,
                                                  inputs, depth=depth, capacity=capacity, pool=pool)
            return layered.advance(carry, selection, depth), selection.source_node, selection.source_action

        _COMPILED[key] = _Steps(
            root=jax.jit(lambda problems: layered.root(problems, options, depth=depth, capacity=capacity, pool=pool)),
            applicable=jax.jit(layered.applicable), turns=jax.jit(lambda rules, layer, targets: turns_allowed(
                rules, side_of(layer.pose[:, 0], layer.pose[:, 1], layer.heading[:, 0], layer.heading[:, 1],
                               layer.ball[:, 0], layer.ball[:, 1], targets[:, 0], targets[:, 1], options.tolerances))),
            layer=jax.jit(layer),
            result=jax.jit(lambda c: layered.result(c, depth)))
    return _COMPILED[key]


class Searched(NamedTuple):
    """What a physics search gives."""

    result: layered.SearchResult
    falls: np.ndarray  # [B] rollouts whose robot fell
    feet: np.ndarray  # [B, D] int8: the foot each plan's kicks were rolled out with (`PlanBatch.FOOT_NAMES`)
    costs: list  # [LayerCost] per layer built


def _plan_feet(carry: layered.Carry, kick_left: list, kinds, depth: int) -> np.ndarray:
    """[B, D] the foot of each plan's kicks (an index into `PlanBatch.FOOT_NAMES`; 0, None, for a walk), read back
    through the parents from each goal; `kick_left[d]` [N]: whether the robot in each slot of layer d last kicked
    with its left foot."""
    tree, found, found_at, goal_slot = jax.device_get((carry.tree, carry.found, carry.found_at, carry.goal_slot))
    feet = np.zeros((len(found), depth), np.int8)
    for b in np.flatnonzero(found):
        slot = goal_slot[b]
        for d in range(found_at[b], 0, -1):
            if kinds[tree.action[d, slot]] == "kick":
                feet[b, d - 1] = PlanBatch.FOOT_NAMES.index("left" if kick_left[d][slot] else "right")
            slot = tree.parent[d, slot]
    return feet


def search(engine, model: PhysicsModel, problems: layered.Problem, robots: rollouts.Robots, names, kinds,
           reach: layered.Reach, *, depth: int, capacity: int, options: layered.SearchOptions, follow_misses: bool,
           progress=None) -> Searched:
    """Plan a batch of scenarios in physics, each from its robot's state (`robots` row b: scenario b's start).

    Each layer keeps at most `capacity` nodes of a scenario (the pool has room for every scenario's capacity: a
    second pass, as the table planner's, would roll everything out again).  `progress(LayerCost)` after each
    layer (`reach`: what the bound assumes, checked against every walking rollout).
    """
    batch = problems.robot.shape[0]
    pool = batch * capacity
    steps = _steps(options, depth, capacity, pool)
    carry = steps.root(problems)
    targets = np.asarray(problems.target, float)
    radius = options.tolerances.target_radius
    falls, costs = np.zeros(batch, int), []
    kick_left = [np.asarray(robots.motion.kick_left)]  # per layer, of the robot in each slot
    for d in range(depth):
        searching = np.asarray(carry.searching)
        if not searching.any():
            break
        start = time.perf_counter()
        layer = jax.device_get(carry.layer)
        owner = np.where(layer.valid, layer.scenario, 0)
        expanding = layer.valid & searching[owner]
        # Only what the preconditions allow is rolled out (the rules would drop the rest).
        applicable = np.asarray(steps.applicable(model.rules, layer.props)) & expanding[None, :]
        if options.turn_towards:  # a turn away from the slot's side would be masked: it is not rolled out either
            applicable &= np.asarray(steps.turns(model.rules, layer, targets[owner]))
        rolled = _rollout_layer(engine, layer, robots, applicable, targets[owner], names, kinds, radius,
                                follow_misses, reach)
        pairs = rolled.pairs
        np.add.at(falls, owner[pairs[:, 1]], rolled.fell[pairs[:, 0], pairs[:, 1]])
        carry, source_node, source_action = steps.layer(model, problems, carry, rolled.successors)
        filled = np.asarray(carry.layer.valid)
        if rolled.robots is not None and filled.any():
            index = np.full(applicable.shape, -1)
            index[pairs[:, 0], pairs[:, 1]] = np.arange(len(pairs))
            kept = index[np.asarray(source_action)[filled], np.asarray(source_node)[filled]]
            robots = rollouts.take(rolled.robots, kept)
        kick_left.append(np.asarray(robots.motion.kick_left) if filled.any() else np.zeros(0, bool))
        cost = LayerCost(depth=d + 1, nodes=int(expanding.sum()), rollouts=len(pairs),
                         physics_steps=rolled.ticks * engine.addresses.substeps, seconds=time.perf_counter() - start,
                         beyond_reach=rolled.beyond_reach, pushes=rolled.pushes)
        costs.append(cost)
        if progress is not None:
            progress(cost)
    return Searched(result=steps.result(carry), falls=falls, feet=_plan_feet(carry, kick_left, kinds, depth),
                    costs=costs)
