"""The search tree built from physics: every depth layer rolled out from the real physical states of the layer above.

The physics successor model of `nao_plan.layered`: each node carries the full physical state of its robot and
ball (MuJoCo's state, the motion controller's state, the gyro reading), and layer d + 1 is one batch of rollouts
of every applicable action from every kept node of layer d (`search`).  The primitives run as a plan's step
runs in `execute`: a walking primitive for its quantum through the walk engine, carrying on from the node's gait;
the kick walks up to the ball, kicks, and the ball is followed until it rests or has passed its closest approach
to the target (the table model's kicked ball stops at that point when it is within the target's radius, so the two
models' goals mean the same).  A rollout whose robot fell, or whose kick did not begin within
`motion.APPROACH_SECONDS`, gives no successor.  Propositions, rules, bound, goal test, tie-break, capacity and
the statuses are the search's own (`nao_plan.layered`); the bound is built from what the robot was measured to do
at most (`physics_reach`), so that it stays admissible for the physics.
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from nao_plan import layered
from nao_plan.effects import PRIMITIVES, EffectModel
from nao_plan.envs.nao import constants, motion, rollouts
from nao_plan.layered.table import PATH_SAMPLES
from nao_plan.layered.types import Successors, pytree_dataclass

REACH_SIGMAS = 4.0  # the bound's premises: a walking primitive does at most its calibrated mean and this many sigmas
# m: a rolling ball whose line passes this much farther from the target than its radius misses it (the ball rolls
# straight; the margin covers what bends its path), so it need not be followed to rest when misses are of no use.
_MISS_MARGIN = 0.25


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
    done: np.ndarray  # [R] bool: the primitive was done (no fall; a kick began in time)
    fell: np.ndarray  # [R] bool
    duration: np.ndarray  # [R] s (a kick: from its ask until it ended, the approach included)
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
    ticks = np.array([round(PRIMITIVES[n].duration / constants.CONTROL_DT) for n in names])
    torso, ball, path = np.zeros((count, 3)), np.zeros((count, 2)), np.zeros((count, PATH_SAMPLES, 2))
    fell = np.zeros(count, bool)
    parts, order = [], []
    for length in np.unique(ticks):  # the primitives of one quantum together
        rows = np.flatnonzero(ticks == length)
        group, trace = engine.run(rollouts.take(robots, rows), actions[rows], int(length))
        fell[rows] = trace.fallen.any(0)
        torso[rows], ball[rows] = trace.torso[-1], trace.ball[-1]
        path[rows] = np.stack([_path(list(trace.torso[:, j]), int(length)) for j in range(len(rows))])
        parts.append(group)
        order.append(rows)
    robots_after = rollouts.take(rollouts.concatenate(parts), np.argsort(np.concatenate(order)))
    return Rolled(robots=robots_after, torso=torso, ball=ball, done=~fell, fell=fell,
                  duration=ticks * constants.CONTROL_DT, path=path, ticks=int(ticks.sum()))


def roll_kicks(engine, robots: rollouts.Robots, targets, radius: float, follow_misses: bool) -> Rolled:
    """Each robot runs the kick primitive: walks up to the ball until the kick begins (within
    `motion.APPROACH_SECONDS`), kicks, and the ball is followed until it rests, or, once the ball has come within
    `radius` of its robot's target ([R, 2]), until it has passed its closest approach; unless `follow_misses`, a
    ball whose closest approach is outside the radius is not followed to rest either (its kick cannot be a goal)."""
    dt = constants.CONTROL_DT
    count = len(robots)
    approach_ticks, roll_ticks = round(motion.APPROACH_SECONDS / dt), round(motion.ROLL_SECONDS / dt)
    targets = np.asarray(targets, float)
    ask, rest = motion.primitive_action("kick"), np.zeros(4, np.float32)
    phase = np.zeros(count, int)  # 0: walking up to the ball, 1: kicking, 2: the ball rolls
    elapsed, ended = np.zeros(count, int), np.zeros(count, int)
    done, fell = np.zeros(count, bool), np.zeros(count, bool)
    closest, nearest = np.full(count, np.inf), np.zeros((count, 2))
    torso, ball = np.zeros((count, 3)), engine.read(robots).ball
    trajectories = [[] for _ in range(count)]
    active, group = np.arange(count), robots
    finished, parts, ticks = [], [], 0
    while active.size:
        previous = ball[active]
        group, tick = engine.tick(group, np.where((phase[active] == 0)[:, None], ask, rest))
        ticks += active.size
        elapsed[active] += 1
        torso[active], ball[active] = tick.torso, tick.ball
        for j, i in enumerate(active):
            if phase[i] < 2:
                trajectories[i].append(tick.torso[j])
        distance = np.linalg.norm(tick.ball - targets[active], axis=1)
        moving = phase[active] >= 1
        better = moving & (distance < closest[active])
        closest[active[better]], nearest[active[better]] = distance[better], tick.ball[better]
        began = (phase[active] == 0) & tick.kicking
        kick_ended = (phase[active] == 1) & ~tick.kicking
        ended[active[kick_ended]] = elapsed[active[kick_ended]]
        phase[active[began]], phase[active[kick_ended]] = 1, 2
        speed = np.linalg.norm(tick.ball - previous, axis=1) / dt
        passed = distance > closest[active] + motion.CLOSEST_PASSED
        rolling = phase[active] == 2
        settled = rolling & ((speed < motion.REST_SPEED) | (elapsed[active] - ended[active] >= roll_ticks)
                             | (passed & ((closest[active] <= radius) | (not follow_misses))))
        if not follow_misses:  # a ball rolling on a line that misses the target is not followed further
            heading = (tick.ball - previous) / np.maximum(speed[:, None] * dt, 1e-9)
            to_target = targets[active] - tick.ball
            aside = np.abs(heading[:, 0] * to_target[:, 1] - heading[:, 1] * to_target[:, 0])
            away = (heading * to_target).sum(1) < 0
            settled |= rolling & (closest[active] > radius) & ((aside > radius + _MISS_MARGIN) | away)
        late = (phase[active] == 0) & (elapsed[active] >= approach_ticks)
        fell[active] |= tick.fallen
        stop = settled | late | tick.fallen
        done[active[settled & ~tick.fallen]] = True
        if stop.any():
            finished.append(active[stop])
            parts.append(rollouts.take(group, np.flatnonzero(stop)))
            active, group = active[~stop], rollouts.take(group, np.flatnonzero(~stop))
    robots_after = rollouts.take(rollouts.concatenate(parts), np.argsort(np.concatenate(finished)))
    reached = closest <= radius
    ball = np.where(reached[:, None], nearest, ball)
    path = np.stack([_path(t, len(t)) if t else np.zeros((PATH_SAMPLES, 2)) for t in trajectories])
    return Rolled(robots=robots_after, torso=torso, ball=ball, done=done, fell=fell, duration=ended * dt,
                  path=path, ticks=ticks)


class LayerCost(NamedTuple):
    """What building one layer cost."""

    depth: int  # the layer built
    nodes: int  # nodes expanded
    rollouts: int
    physics_steps: int
    seconds: float
    beyond_reach: int  # walking rollouts that moved or turned more than the bound's `Reach` allows (it should be 0)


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


def _rollout_layer(engine, layer, robots: rollouts.Robots, applicable, targets, names, kinds, radius: float,
                   follow_misses: bool, reach: layered.Reach):
    """Every applicable (action, slot) pair of `layer` (host arrays; `applicable` [A, N]) rolled out from the slot's
    robot (`robots` row j: slot j).  Returns the successors as [A, N] arrays, the robots after each pair (in the
    order of `pairs`), the pairs [R, 2] (action, slot), the falls [A, N], the ticks rolled out and how many walks
    went beyond `reach`."""
    num_actions, slots = applicable.shape
    pairs = np.argwhere(applicable)
    x, y, theta = (np.zeros((num_actions, slots)) for _ in range(3))
    ball = np.zeros((num_actions, slots, 2))
    done, fell = np.zeros((num_actions, slots), bool), np.zeros((num_actions, slots), bool)
    duration = np.zeros((num_actions, slots))
    path = np.zeros((num_actions, slots, PATH_SAMPLES, 2))
    is_kick = np.array([kinds[a] == "kick" for a in pairs[:, 0]], bool)
    parts, order, ticks, beyond = [], [], 0, 0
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
    return successors, after, pairs, fell, ticks, beyond


class _Steps(NamedTuple):
    """The search's compiled stages for one batch shape and configuration."""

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

        _COMPILED[key] = _Steps(layer=jax.jit(layer), result=jax.jit(lambda c: layered.result(c, depth)))
    return _COMPILED[key]


def search(engine, model: PhysicsModel, problems: layered.Problem, robots: rollouts.Robots, names, kinds,
           reach: layered.Reach, *, depth: int, capacity: int, options: layered.SearchOptions, follow_misses: bool,
           progress=None):
    """Plan a batch of scenarios in physics, each from its robot's state (`robots` row b: scenario b's start).

    Each layer keeps at most `capacity` nodes of a scenario (the pool has room for every scenario's capacity: a
    second pass, as the table planner's, would roll everything out again).  `progress(LayerCost)` after each
    layer (`reach`: what the bound assumes, checked against every walking rollout).  Returns the `SearchResult`
    and, per scenario, the rollouts whose robot fell [B]; and the layers' costs.
    """
    batch = problems.robot.shape[0]
    pool = batch * capacity
    steps = _steps(options, depth, capacity, pool)
    carry = layered.root(problems, options, depth=depth, capacity=capacity, pool=pool)
    targets = np.asarray(problems.target, float)
    radius = options.tolerances.target_radius
    falls, costs = np.zeros(batch, int), []
    for d in range(depth):
        searching = np.asarray(carry.searching)
        if not searching.any():
            break
        start = time.perf_counter()
        layer = jax.device_get(carry.layer)
        owner = np.where(layer.valid, layer.scenario, 0)
        expanding = layer.valid & searching[owner]
        # Only what the preconditions allow is rolled out (the rules would drop the rest).
        applicable = np.asarray(layered.applicable(model.rules, layer.props)) & expanding[None, :]
        successors, after, pairs, fell, ticks, beyond = _rollout_layer(
            engine, layer, robots, applicable, targets[owner], names, kinds, radius, follow_misses, reach)
        np.add.at(falls, owner[pairs[:, 1]], fell[pairs[:, 0], pairs[:, 1]])
        carry, source_node, source_action = steps.layer(model, problems, carry, successors)
        filled = np.asarray(carry.layer.valid)
        if after is not None and filled.any():
            index = np.full(applicable.shape, -1)
            index[pairs[:, 0], pairs[:, 1]] = np.arange(len(pairs))
            robots = rollouts.take(after, index[np.asarray(source_action)[filled], np.asarray(source_node)[filled]])
        cost = LayerCost(depth=d + 1, nodes=int(expanding.sum()), rollouts=len(pairs),
                         physics_steps=ticks * engine.addresses.substeps, seconds=time.perf_counter() - start,
                         beyond_reach=beyond)
        costs.append(cost)
        if progress is not None:
            progress(cost)
    return steps.result(carry), falls, costs
