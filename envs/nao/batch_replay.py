"""A batch of plans run open loop in physics at once: every robot's step k rolled out together, in MuJoCo's C engine
across the cores or in MJX on an accelerator (`rollouts`), what `execute.replay` does for one plan in the C engine.

A sweep's physics check of thousands of plans: the walks of a step run as one batch per quantum, the kicks as one
(`physics_search.roll_walks`, `roll_kicks`, as the physics-built search rolls its layers out).  Open loop: no monitor
and no re-plan, so its outcomes say how often a plan holds as planned, not how often the monitored robot scores.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from nao_plan.effects import primitive
from nao_plan.envs.nao import physics_search, rollouts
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


def _put(tree, rows, values):
    """A copy of the batch `tree` with rows `rows` replaced by `values`."""

    def one(whole, part):
        whole = np.array(whole, copy=True)
        whole[rows] = part
        return whole

    return jax.tree.map(one, tree, values)


def _one_shape(count: int) -> int | None:
    """MJX's batch for a replay of `count` plans: on an accelerator the whole replay's (padded) width, one shape
    per run length, as its walks and its kicks' ticks shrink while plans end and each new shape compiles in
    10-30 s; on a CPU None (each call as wide as it needs: there a call costs its width)."""
    devices = jax.local_devices()
    if devices[0].platform == "cpu":
        return None
    return -(-max(count, 1) // len(devices)) * len(devices)


def replay_batch(scenarios, plans: PlanBatch, engine: str | rollouts.CEngine | rollouts.MjxEngine = "c",
                 tolerances: Tolerances | None = None) -> BatchReplay:
    """Run each of `plans` (a `PlanBatch`, row r the plan of `scenarios[r]`) from its scenario's start, open loop;
    `engine`: 'c' (MuJoCo's C engine on every core), 'mjx' (MJX on JAX's default device) or a `rollouts` engine;
    `tolerances.target_radius` (default: the execution's) is the target's."""
    from nao_plan.envs.nao.execute import EXECUTION_CONFIG

    batch = as_batch(scenarios)
    if not isinstance(plans, PlanBatch) or len(plans) != len(batch):
        raise ValueError(f"plans: must be a PlanBatch of one plan per scenario ({len(batch)}; got "
                         f"{len(plans) if isinstance(plans, PlanBatch) else type(plans).__name__})")
    if isinstance(engine, str):
        if engine not in ("c", "mjx"):
            raise ValueError(f"engine: must be 'c', 'mjx' or a rollout engine (got {engine!r})")
        made = rollouts.CEngine() if engine == "c" else rollouts.MjxEngine(batch=_one_shape(len(batch)))
        try:
            return replay_batch(batch, plans, made, tolerances)
        finally:
            if isinstance(made, rollouts.CEngine):  # its threads
                made.close()
    radius = (EXECUTION_CONFIG.tolerances if tolerances is None else tolerances).target_radius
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
            robots = _put(robots, rows, rolled.robots)
            clock[rows] += rolled.seconds
            poses[rows[done], k], balls[rows[done], k] = rolled.torso[done], rolled.ball[done]
            steps[rows[done]] = k + 1
            running[rows[~done]] = False
    return BatchReplay(outcome=outcome.astype(str), kicked_to_target=kicked, time_to_kick=time_to_kick, poses=poses,
                       balls=balls, steps=steps)
