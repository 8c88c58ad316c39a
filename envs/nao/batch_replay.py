"""A batch of plans run open loop in physics at once, what `execute.replay` does for one plan in the C engine: in
MuJoCo's C engine across the cores or in MJX (`rollouts`).

A sweep's physics check of thousands of plans.  In the C engine every robot's step k is rolled out together, the
walks of a step as one batch per quantum, the kicks as one (`physics_search.roll_walks`, `roll_kicks`, as the
physics-built search rolls its layers out), the host stepping the kicks tick by tick.  In MJX each robot runs its
whole plan on the device, one scan per block of ticks whatever step each robot is at (its step, its kick's watch
and its outcome in the scan's carry), where the host's kicks, a call a tick for up to 20 s of ticks, repeated for
every step at which some plan kicks, kept a replay of 849 plans on an H200 past 230 s (2026-12-21,
experiments/results/batch_replay/).
Open loop: no monitor and no re-plan, so its outcomes say how often a plan holds as planned, not how often the
monitored robot scores.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from nao_plan.effects import primitive
from nao_plan.envs.nao import constants, kick_watch, motion, physics_search, rollouts
from nao_plan.planner import PlanBatch
from nao_plan.propositions import Tolerances
from nao_plan.scenario import as_batch

# `BatchReplay.outcome`: as `execute.Replay`'s ('late': a kick had not begun within its approach time), or 'no_plan'.
OUTCOMES = ("scored", "missed", "fell", "late", "no_plan")


@dataclasses.dataclass(frozen=True)
class BatchReplay:
    """The open-loop runs of a batch of plans ([R] or [R, D, ...] numpy arrays)."""

    outcome: np.ndarray  # [R] str, one of OUTCOMES
    kicked_to_target: np.ndarray  # [R] bool: the plan's last kick sent the ball into the target's radius
    time_to_kick: np.ndarray  # [R] s from the start until the last kick ended; nan where none ended
    poses: np.ndarray  # [R, D, 3] the torso after each step done (a kick: once its ball was left); nan after the end
    balls: np.ndarray  # [R, D, 2] the ball after each step (a kick that scored: where it passed nearest the target)
    steps: np.ndarray  # [R] int: the steps done


# Ticks a call of the MJX replay's scan runs (1 s): the host asks between calls whether any robot still runs.
BLOCK_TICKS = 50


class _Plan(NamedTuple):
    """One robot's plan as its device run reads it."""

    actions: jax.Array  # [D, 4] each step's action (`motion.primitive_action`; a kick with its foot)
    ticks: jax.Array  # [D] int32: a walk's quantum in ticks (a kick: 0, it ends as its watch says)
    kicks: jax.Array  # [D] bool
    length: jax.Array  # [] int32: the steps to run (0: no plan)
    target: jax.Array  # [2]


class _Run(NamedTuple):
    """One robot's open-loop run of its plan on the device: the carry of the scan over its ticks."""

    data: object  # MJX data
    motion: motion.MotionState
    gyro: jax.Array  # [3] the reading the next tick's control gets
    ball: jax.Array  # [2] the ball after the last tick
    step: jax.Array  # [] int32: the plan's step under way
    ticks: jax.Array  # [] int32: ticks into it
    clock: jax.Array  # [] int32: ticks from the start to the step's start
    watch: kick_watch.KickWatch  # the step's, if it is a kick
    running: jax.Array  # [] bool
    outcome: jax.Array  # [] int32: an index into OUTCOMES
    kicked: jax.Array  # [] bool: as `BatchReplay.kicked_to_target`
    kick_end: jax.Array  # [] int32: ticks from the start until the last kick ended (-1: none ended)
    poses: jax.Array  # [D, 3] as `BatchReplay.poses`
    balls: jax.Array  # [D, 2]
    steps: jax.Array  # [] int32: the steps done


def _ball_speed(engine: rollouts.MjxEngine, data):
    a = engine.addresses
    return jnp.linalg.norm(data.qvel[a.ball_qvel:a.ball_qvel + 2])


def _start(engine: rollouts.MjxEngine, physics, state, gyro, plan: _Plan, found, depth: int) -> _Run:
    data = engine.data_of(physics)
    a = engine.addresses
    zero = jnp.int32(0)
    return _Run(data=data, motion=state, gyro=gyro, ball=data.qpos[a.ball_qpos:a.ball_qpos + 2], step=zero,
                ticks=zero, clock=zero, watch=kick_watch.start(_ball_speed(engine, data), jnp),
                running=found & (plan.length > 0),
                outcome=jnp.where(found, OUTCOMES.index("missed"), OUTCOMES.index("no_plan")).astype(jnp.int32),
                kicked=jnp.array(False), kick_end=jnp.int32(-1), poses=jnp.full((depth, 3), jnp.nan),
                balls=jnp.full((depth, 2), jnp.nan), steps=zero)


def _tick(engine: rollouts.MjxEngine, radius: float, plan: _Plan, run: _Run) -> _Run:
    """One tick of one robot's plan; a robot that no longer runs stays as it was."""
    k = jnp.minimum(run.step, plan.ticks.shape[0] - 1)
    kick = plan.kicks[k]
    # A kick is asked for until it begins, then the robot stands while it kicks and the ball rolls (`roll_kicks`).
    asking = ~kick | (run.watch.phase == kick_watch.APPROACHING)
    action = jnp.where(asking, plan.actions[k], 0.0)
    data, state, gyro, seen = engine.control_tick(run.data, run.motion, run.gyro, action, plan.target)
    watch, verdict = kick_watch.watch(run.watch, run.ball, seen.ball, seen.kicking, plan.target, radius,
                                      follow_misses=True, xp=jnp)
    ticks = run.ticks + 1
    failed = seen.fallen | (kick & verdict.late)
    over = ~failed & jnp.where(kick, verdict.settled, ticks >= plan.ticks[k])
    scored = watch.closest <= radius
    ball_after = jnp.where(kick & scored, watch.nearest, seen.ball)  # a goal: where it passed nearest the target
    step_ticks = jnp.where(kick, watch.elapsed, ticks)
    kick_over = over & kick
    outcome = jnp.where(failed, jnp.where(seen.fallen, OUTCOMES.index("fell"), OUTCOMES.index("late")),
                        jnp.where(kick_over, jnp.where(scored, OUTCOMES.index("scored"), OUTCOMES.index("missed")),
                                  run.outcome))
    step = jnp.where(over, run.step + 1, run.step)
    new = _Run(data=data, motion=state, gyro=gyro, ball=seen.ball, step=step, ticks=jnp.where(over, 0, ticks),
               clock=jnp.where(over, run.clock + step_ticks, run.clock),
               watch=jax.tree.map(lambda fresh, old: jnp.where(over, fresh, old),
                                  kick_watch.start(_ball_speed(engine, data), jnp), watch),
               running=~failed & (step < plan.length), outcome=outcome.astype(jnp.int32),
               kicked=jnp.where(kick_over & (run.step == plan.length - 1), scored, run.kicked),
               kick_end=jnp.where(kick_over, run.clock + watch.ended, run.kick_end),
               poses=jnp.where(over, run.poses.at[k].set(seen.torso), run.poses),
               balls=jnp.where(over, run.balls.at[k].set(ball_after), run.balls),
               steps=jnp.where(over, step, run.steps))
    return jax.tree.map(lambda n, o: jnp.where(run.running, n, o), new, run)


def _device_plans(batch, plans: PlanBatch) -> _Plan:
    """The plans as their device runs read them (numpy, [R, ...])."""
    is_kick = np.array([primitive(n).kind == "kick" for n in plans.action_names])  # [A]
    # [A, F, 4]: each action's motion action with each foot a plan may name (`PlanBatch.FOOT_NAMES`; a walk's is one)
    by_foot = np.stack([[motion.primitive_action(n, foot if kick else None) for foot in PlanBatch.FOOT_NAMES]
                        for n, kick in zip(plans.action_names, is_kick)])
    walk_ticks = np.array([0 if kick else round(primitive(n).duration / constants.CONTROL_DT)
                           for n, kick in zip(plans.action_names, is_kick)], np.int32)
    acting = plans.actions >= 0
    action = np.where(acting, plans.actions, 0)
    return _Plan(actions=by_foot[action, plans.feet], ticks=np.where(acting, walk_ticks[action], 0).astype(np.int32),
                 kicks=acting & is_kick[action],
                 length=np.where(plans.found, plans.depth, 0).astype(np.int32),
                 target=np.asarray(batch.target, np.float32))


@functools.cache
def _default_mjx() -> rollouts.MjxEngine:
    """The engine of `replay_batch(..., 'mjx')`: one a process, so that its programs compile once (a sweep's
    variants each replay their sample)."""
    return rollouts.MjxEngine()


@functools.lru_cache(maxsize=8)  # a few engines' programs (each holds its engine), each compiled once per shape
def _programs(engine: rollouts.MjxEngine, radius: float, depth: int):
    """The jitted start and block of ticks of a batch of robots' runs."""
    one_start = lambda physics, state, gyro, plan, found: _start(engine, physics, state, gyro, plan, found, depth)
    one_block = lambda plan, run: jax.lax.scan(lambda r, _: (_tick(engine, radius, plan, r), None), run, None,
                                               length=BLOCK_TICKS)[0]
    return jax.jit(jax.vmap(one_start)), jax.jit(jax.vmap(one_block))


def _replay_on_device(engine: rollouts.MjxEngine, batch, plans: PlanBatch, radius: float) -> BatchReplay:
    """Each robot's whole plan run on MJX's devices, `BLOCK_TICKS` ticks a call, until no robot runs."""
    count, depth = plans.actions.shape
    robots = engine.standing(batch.robot, batch.ball)
    size = engine.padded_size(count)
    start, block = _programs(engine, radius, depth)
    device_plans = _device_plans(batch, plans)
    parts = []
    for first in range(0, count, size):  # more than one part only where the engine's batch is fixed
        rows = slice(first, min(first + size, count))
        plan = engine.spread(rollouts.take(device_plans, rows), size)
        part = rollouts.take(robots, rows)
        run = start(*engine.spread((part.physics, part.motion, part.gyro), size), plan,
                    engine.spread(plans.found[rows], size))
        while jax.device_get(run.running).any():
            run = block(plan, run)
        done = jax.device_get((run.outcome, run.kicked, run.kick_end, run.poses, run.balls, run.steps))
        parts.append(rollouts.take(done, slice(0, rows.stop - rows.start)))
    outcome, kicked, kick_end, poses, balls, steps = rollouts.concatenate(parts)
    return BatchReplay(outcome=np.array(OUTCOMES)[outcome], kicked_to_target=kicked.astype(bool),
                       time_to_kick=np.where(kick_end >= 0, kick_end * constants.CONTROL_DT, np.nan),
                       poses=poses.astype(np.float64), balls=balls.astype(np.float64), steps=steps.astype(int))


def replay_batch(scenarios, plans: PlanBatch, engine: str | rollouts.CEngine | rollouts.MjxEngine = "c",
                 tolerances: Tolerances | None = None) -> BatchReplay:
    """Run each of `plans` (a `PlanBatch`, row r the plan of `scenarios[r]`) from its scenario's start, open loop;
    `engine`: 'c' (MuJoCo's C engine on every core), 'mjx' (MJX on JAX's devices) or a `rollouts` engine;
    `tolerances.target_radius` (default: the execution's) is the target's."""
    from nao_plan.envs.nao.execute import EXECUTION_CONFIG

    batch = as_batch(scenarios)
    if not isinstance(plans, PlanBatch) or len(plans) != len(batch):
        raise ValueError(f"plans: must be a PlanBatch of one plan per scenario ({len(batch)}; got "
                         f"{len(plans) if isinstance(plans, PlanBatch) else type(plans).__name__})")
    if isinstance(engine, str):
        if engine not in ("c", "mjx"):
            raise ValueError(f"engine: must be 'c', 'mjx' or a rollout engine (got {engine!r})")
        if engine == "mjx":
            return replay_batch(batch, plans, _default_mjx(), tolerances)
        made = rollouts.CEngine()
        try:
            return replay_batch(batch, plans, made, tolerances)
        finally:
            made.close()  # its threads
    radius = (EXECUTION_CONFIG.tolerances if tolerances is None else tolerances).target_radius
    if hasattr(engine, "control_tick"):  # an engine that traces a tick (MJX's) runs each plan whole on its devices
        return _replay_on_device(engine, batch, plans, radius)
    count, depth = len(batch), plans.actions.shape[1]
    names, kinds = plans.action_names, [primitive(n).kind for n in plans.action_names]
    outcome = np.where(plans.found, "missed", "no_plan").astype(object)
    kicked, time_to_kick = np.zeros(count, bool), np.full(count, np.nan)
    poses, balls = np.full((count, depth, 3), np.nan), np.full((count, depth, 2), np.nan)
    steps, clock = np.zeros(count, int), np.zeros(count)
    running = plans.found.copy()
    robots = engine.standing(batch.robot, batch.ball)
    for k in range(depth):
        acting = running & (plans.actions[:, k] >= 0)
        if not acting.any():
            break
        kick_rows = np.flatnonzero(acting & np.array([kinds[a] == "kick" if a >= 0 else False
                                                      for a in plans.actions[:, k]]))
        walk_rows = np.setdiff1d(np.flatnonzero(acting), kick_rows)
        for rows, kick in ((walk_rows, False), (kick_rows, True)):
            if not rows.size:
                continue
            start = rollouts.take(robots, rows)
            if kick:
                feet = [PlanBatch.FOOT_NAMES[f] for f in plans.feet[rows, k]]
                # As the robot would: an approach that nudges the ball walks on after it (the search's rollout
                # stops there, as such a kick is no successor).
                rolled = physics_search.roll_kicks(engine, start, batch.target[rows], radius, follow_misses=True,
                                                   feet=feet, stop_on_push=False)
                ended = rolled.done & ~rolled.fell
                last = plans.depth[rows] == k + 1
                scored = np.linalg.norm(rolled.ball - batch.target[rows], axis=1) <= radius
                time_to_kick[rows[ended]] = clock[rows[ended]] + rolled.duration[ended]
                kicked[rows[ended & last]] = scored[ended & last]
                outcome[rows[ended]] = np.where(scored[ended], "scored", "missed")
                failed = np.where(rolled.fell, "fell", "late")
                outcome[rows[~ended]] = failed[~ended]
                done = ended
            else:
                rolled = physics_search.roll_walks(engine, start, [names[a] for a in plans.actions[rows, k]])
                outcome[rows[rolled.fell]] = "fell"
                done = ~rolled.fell
            robots = rollouts.put(robots, rows, rolled.robots)
            clock[rows] += rolled.seconds
            poses[rows[done], k], balls[rows[done], k] = rolled.torso[done], rolled.ball[done]
            steps[rows[done]] = k + 1
            running[rows[~done]] = False
    return BatchReplay(outcome=outcome.astype(str), kicked_to_target=kicked, time_to_kick=time_to_kick, poses=poses,
                       balls=balls, steps=steps)
