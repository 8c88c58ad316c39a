"""Effect tables from physics: each primitive rolled out after each predecessor in MuJoCo's C engine, measured as
an `EffectModel` with its `Sequels`.

A walk's rate limits carry part of one primitive's motion into the next (a chain of straights walks 0.59 m/s
where a straight from standing walks less), so a primitive is measured after each possible predecessor: every
walking primitive of the set, and standing (a plan's first primitive; a kick also ends standing).  One rollout
stands, walks a lead-in primitive of the set (chosen at random, for a random `LEAD_IN` s, which leaves the gait at
any phase and the predecessor itself following anything), then the predecessor for its duration, then the
primitive; from standing, the primitive starts at once.  A walk's effect is the torso's displacement over the
primitive, in the robot frame at its start.

A kick starts where its predecessor ended, with the ball put anywhere in the planner's kick zone
(`nao_plan.Tolerances`) in that frame and a target `TARGET_DISTANCE` beyond the ball in a direction anywhere within
BallDir's tolerance of the heading (a plan kicks only so aligned): the motion controller walks up to the ball,
turning to aim at the target, and kicks.  The kick's duration is the time until the controller has finished
(approach included); its effect on the robot is the displacement at that time, and the ball's travel the distance
and direction at which the ball comes to rest, `KICK_SECONDS` after the kick was asked for, both in the frame of
the robot's start position facing from the ball to the target (the table's `kick_aim` 'target').

A rollout falls if the torso falls before the primitive ends (the lead-in too: the primitive would not have been
reached); a fallen rollout counts in the fall rate only.  Means and covariances are over the rollouts that stayed
up; the marginal table (`EffectModel.mean`, ...) pools every predecessor's rollouts.

Every rollout of a calibration runs in one batch of `rollouts.CEngine`, tick by tick, the substeps spread over the
cores: the same physics, controller and tick as `c_engine.Simulation`.
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from typing import NamedTuple

import jax
import numpy as np

from nao_plan.effects import STANDING, TABLES_DIR, EffectModel, Sequels, check_primitives, primitive
from nao_plan.envs.nao import constants
from nao_plan.propositions import Tolerances

# Where experiments/calibrate_effects.py writes the table: the planner's named table 'nao', loaded without physics.
EFFECTS_FILE = TABLES_DIR / "nao.json"
LEAD_IN = (0.0, 1.5)  # s of walking before the predecessor, uniform
# s simulated from a kick's start: an approach of up to `motion.APPROACH_SECONDS`, the kick, the ball's roll.
KICK_SECONDS = 16.0
_AWAY = (5.0, 5.0)  # m, the ball during the walks, out of the robot's way (it walks < 3 m)
TARGET_DISTANCE = 5.0  # m from the ball: the target a calibration kick aims at


class Job(NamedTuple):
    """One rollout: the primitive, its predecessor (`STANDING`: none), the lead-in before the predecessor and its
    ticks, and for a kick the ball in the robot frame at the kick's start and the direction of the target from the
    ball (rad, from the heading)."""

    name: str
    previous: str
    lead_in: str
    lead_ticks: int
    ball: tuple[float, float]
    aim: float


def jobs(names, rollouts: int, seed: int, tolerances: Tolerances = Tolerances()) -> list[Job]:
    """`rollouts` jobs per primitive of `names` and predecessor (each walking primitive of `names`, and standing),
    reproducible from `seed`."""
    rng = np.random.default_rng(seed)
    walks = [n for n in names if primitive(n).kind != "kick"]
    shortest, longest = (round(t / constants.CONTROL_DT) for t in LEAD_IN)
    out = []
    for name in names:
        for previous in walks + [STANDING]:
            for _ in range(rollouts):
                ball, aim = (0.0, 0.0), 0.0
                if primitive(name).kind == "kick":
                    ball = (float(rng.uniform(tolerances.kick_near, tolerances.kick_far)),
                            float(rng.uniform(-tolerances.kick_half_width, tolerances.kick_half_width)))
                    aim = float(rng.uniform(-tolerances.heading, tolerances.heading))
                lead_in, ticks = "", 0
                if previous != STANDING:
                    lead_in, ticks = str(rng.choice(walks)), int(rng.integers(shortest, longest + 1))
                out.append(Job(name, previous, lead_in, ticks, ball, aim))
    return out


def _ticks(name: str) -> int:
    return round(primitive(name).duration / constants.CONTROL_DT)


def _in_frame(pose, point) -> np.ndarray:
    """`point` (x, y, yaw) in the frame of `pose` (x, y, yaw), the heading change wrapped to [-pi, pi)."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = point[0] - pose[0], point[1] - pose[1]
    turn = (point[2] - pose[2] + math.pi) % (2 * math.pi) - math.pi
    return np.array([c * dx + s * dy, -s * dx + c * dy, turn])


def run(jobs_: list[Job], engine, progress=None) -> list[dict]:
    """Every job rolled out in one batch of `engine` (a `rollouts.CEngine`): per job {"fell"} and, if it stayed up,
    {"delta" [3]} and for a kick {"missed", "duration", "kick" [2], "ball_at_rest"}.  `progress`: called with the
    ticks done after each tick."""
    from nao_plan.envs.nao import motion

    dt, count = constants.CONTROL_DT, len(jobs_)
    action = lambda name: motion.primitive_action(name) if name else np.zeros(4, np.float32)
    # Tick by tick each robot runs its lead-in, its predecessor, then its primitive (a kick: asked for until it
    # begins, then nothing, as an executor does).
    starts = np.array([j.lead_ticks + (0 if j.previous == STANDING else _ticks(j.previous)) for j in jobs_])
    kicks = np.array([primitive(j.name).kind == "kick" for j in jobs_])
    ends = starts + np.where(kicks, round(KICK_SECONDS / dt), [_ticks(j.name) for j in jobs_])
    phases = np.stack([np.stack([action(j.lead_in), action("" if j.previous == STANDING else j.previous),
                                 action(j.name)]) for j in jobs_])  # [R, 3, 4]
    # Every robot starts as the same standing robot at the origin.
    robots = jax.tree.map(lambda v: np.repeat(v, count, 0), engine.standing(np.zeros((1, 3)), np.array([_AWAY])))
    now = engine.read(robots)
    start_pose = np.zeros((count, 3))
    targets = np.zeros((count, 2))  # a kick's, placed when it starts (the walks' do not matter)
    kick_ball = np.zeros((count, 2))  # where a kick's ball was put
    fell, begun, gave_up = np.zeros(count, bool), np.zeros(count, bool), np.zeros(count, bool)
    ended_at = np.full(count, -1)
    end_pose, end_ball, at_rest = np.zeros((count, 3)), np.zeros((count, 2)), np.zeros(count, bool)
    lead_ticks = np.array([j.lead_ticks for j in jobs_])
    a = engine.addresses
    ball_at = np.arange(1 + a.ball_qpos, 1 + a.ball_qpos + 2)  # in mjSTATE_FULLPHYSICS
    ball_velocity = np.arange(1 + engine.model.nq + a.ball_qvel, 1 + engine.model.nq + a.ball_qvel + 6)
    for t in range(int(ends.max())):
        starting = starts == t
        start_pose[starting] = now.torso[starting]
        placing = np.flatnonzero(starting & kicks)  # the ball into the kick zone, in the frame the kick starts in
        if len(placing):
            c, s = np.cos(now.torso[placing, 2]), np.sin(now.torso[placing, 2])
            local = np.array([jobs_[i].ball for i in placing])
            field = now.torso[placing, :2] + np.stack([c * local[:, 0] - s * local[:, 1],
                                                       s * local[:, 0] + c * local[:, 1]], -1)
            robots.physics[np.ix_(placing, ball_at)] = field
            robots.physics[np.ix_(placing, ball_velocity)] = 0.0
            kick_ball[placing] = field
            line = now.torso[placing, 2] + np.array([jobs_[i].aim for i in placing])
            targets[placing] = field + TARGET_DISTANCE * np.stack([np.cos(line), np.sin(line)], -1)
            start_pose[placing, 2] = line  # the aimed kick's frame: facing from the ball to the target
        phase = np.where(t < lead_ticks, 0, np.where(t < starts, 1, 2))
        actions = phases[np.arange(count), phase]
        actions[kicks & (phase == 2) & begun] = 0.0
        before = now.ball
        robots, now = engine.tick(robots, actions, targets)
        fell |= (t < ends) & now.fallen
        late = kicks & (phase == 2) & ~begun & (t - starts >= round(motion.APPROACH_SECONDS / dt))
        gave_up |= late
        begun |= kicks & (phase == 2) & now.kicking & ~gave_up
        finished = np.flatnonzero(kicks & begun & ~now.kicking & (ended_at < 0))
        ended_at[finished] = t
        end_pose[finished] = now.torso[finished]
        last = t == ends - 1
        end_pose[last & ~kicks] = now.torso[last & ~kicks]
        end_ball[last] = now.ball[last]
        at_rest[last] = np.linalg.norm(now.ball[last] - before[last], axis=1) / dt < motion.REST_SPEED
        if progress is not None:
            progress(t + 1)
    out = []
    for i in range(count):
        if fell[i]:
            out.append({"fell": True, "missed": False})
        elif not kicks[i]:
            out.append({"fell": False, "delta": _in_frame(start_pose[i], end_pose[i]).tolist()})
        elif ended_at[i] < 0:
            out.append({"fell": False, "missed": True})  # not begun within the approach's time, or never ended
        else:
            travel = _in_frame((*kick_ball[i], start_pose[i, 2]), (*end_ball[i], start_pose[i, 2]))[:2]
            out.append({"fell": False, "missed": False, "delta": _in_frame(start_pose[i], end_pose[i]).tolist(),
                        "duration": float((ended_at[i] + 1 - starts[i]) * dt),
                        "kick": [float(np.hypot(*travel)), float(math.atan2(travel[1], travel[0]))],
                        "ball_at_rest": bool(at_rest[i])})
    return out


def effect_model(names, jobs_: list[Job], results: list[dict], provenance: dict) -> EffectModel:
    """The `EffectModel` of the primitives `names`, with their `Sequels`, from their jobs' results (`run`'s)."""
    names = tuple(names)
    a = len(names)
    kinds = tuple(primitive(n).kind for n in names)
    rows = {n: (a if k == "kick" else i) for i, (n, k) in enumerate(zip(names, kinds))} | {STANDING: a}
    mean, cov = np.zeros((a, 3)), np.zeros((a, 3, 3))
    kick, kick_cov = np.zeros((a, 2)), np.zeros((a, 2, 2))
    duration, fall_rate = np.zeros(a), np.zeros(a)
    after = {"mean": np.zeros((a + 1, a, 3)), "cov": np.zeros((a + 1, a, 3, 3)), "duration": np.ones((a + 1, a)),
             "kick": np.zeros((a + 1, a, 2)), "kick_cov": np.zeros((a + 1, a, 2, 2))}

    def up(rs):
        return [r for r in rs if not r["fell"] and not r.get("missed", False)]

    def stats(rs, what):
        if len(rs) < 2:
            raise ValueError(f"calibration: {what} stayed up and kicked in {len(rs)} rollouts; a mean and a "
                             "covariance need at least 2")
        delta = np.array([r["delta"] for r in rs])
        return delta.mean(0), np.cov(delta.T)

    for i, name in enumerate(names):
        mine = [(j, r) for j, r in zip(jobs_, results) if j.name == name]
        everything = [r for _, r in mine]
        fall_rate[i] = sum(r["fell"] for r in everything) / len(everything)
        mean[i], cov[i] = stats(up(everything), repr(name))
        duration[i] = primitive(name).duration
        if kinds[i] == "kick":
            travel = np.array([r["kick"] for r in up(everything)])
            kick[i], kick_cov[i] = travel.mean(0), np.cov(travel.T)
            duration[i] = float(np.mean([r["duration"] for r in up(everything)]))
        for previous in sorted({j.previous for j, _ in mine}):
            pair = up([r for j, r in mine if j.previous == previous])
            row = rows[previous]
            after["mean"][row, i], after["cov"][row, i] = stats(pair, f"{name!r} after {previous!r}")
            after["duration"][row, i] = primitive(name).duration
            if kinds[i] == "kick":
                travel = np.array([r["kick"] for r in pair])
                after["kick"][row, i], after["kick_cov"][row, i] = travel.mean(0), np.cov(travel.T)
                after["duration"][row, i] = np.mean([r["duration"] for r in pair])
    return EffectModel(names=names, kinds=kinds, duration=duration, mean=mean, cov=cov, fall_rate=fall_rate,
                       kick=kick, kick_cov=kick_cov,
                       provenance=tuple(sorted((str(k), str(v)) for k, v in provenance.items())),
                       after=Sequels.of_rows(after, kinds), kick_aim="target")


# Rollouts per pair at most: 8 times the shipped table's 32, for the full set 65 536 rollouts in one batch (the 8 192
# of the shipped table took 4-5 min on this project's 2-core CPU, so about 40 min).
MAX_ROLLOUTS = 256


def calibrated_table(names, rollouts: int, seed: int, source: str, provenance: dict | None = None,
                     progress: bool = True) -> tuple[EffectModel, list[Job], list[dict]]:
    """The `EffectModel` of the primitives `names`, `rollouts` per primitive and predecessor, reproducible from
    `seed`, with its provenance (`source`: what ran it; `provenance`: more entries), and the jobs and their results:
    the walks and the kicks each in one batch of `rollouts.CEngine` on every core (a kick is followed for
    `KICK_SECONDS`, a walk for a few seconds), each with a progress bar unless `progress` is False."""
    from tqdm import tqdm

    from nao_plan.envs.nao import kick, rollouts as rollouts_lib, walk

    if not (isinstance(rollouts, int) and not isinstance(rollouts, bool) and 2 <= rollouts <= MAX_ROLLOUTS):
        raise ValueError(f"rollouts: must be an integer in [2, {MAX_ROLLOUTS}] (a mean and a covariance need two; "
                         f"got {rollouts!r})")
    names = tuple(names)
    check_primitives(names, "actions")
    todo = jobs(names, rollouts, seed)
    start = time.time()
    engine = rollouts_lib.CEngine()
    results = [None] * len(todo)
    try:
        for label, kicking in (("walks", False), ("kicks", True)):
            rows = [i for i, j in enumerate(todo) if (primitive(j.name).kind == "kick") == kicking]
            if not rows:
                continue
            with tqdm(desc=f"{label} ({len(rows)} rollouts), ticks", unit="tick", disable=not progress) as bar:
                done = run([todo[i] for i in rows], engine, progress=lambda t: bar.update(1))
            for i, r in zip(rows, done):
                results[i] = r
    finally:
        engine.close()
    provenance = {
        "source": f"{source}: MuJoCo C engine rollouts (nao_plan.envs.nao.calibrate)", "rollouts_per_pair": rollouts,
        "seed": seed, "lead_in_s": list(LEAD_IN), "walk_params": json.dumps(walk.default_params()._asdict()),
        "kick_params": json.dumps(kick.default_params()._asdict()),
        "machine": f"{platform.machine()}-{os.cpu_count()}cpu", "threads": engine.threads,
        "date": time.strftime("%Y-%m-%d"), "seconds": f"{time.time() - start:.0f}", **(provenance or {})}
    return effect_model(names, todo, results, provenance), todo, results
