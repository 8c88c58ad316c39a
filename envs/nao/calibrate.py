"""Effect tables from physics: each primitive rolled out in MuJoCo's C engine, measured as an `EffectModel`.

A walking primitive starts from a walking robot: one rollout stands, walks a lead-in primitive of the set
(chosen at random, for a random `LEAD_IN` s) and then the primitive for its duration; its effect is the
torso's displacement over the primitive, in the robot frame at its start.  The lead-in leaves the gait at
any phase, so the sway of the torso is part of the spread, and it leaves the walk turning or moving as its
predecessor did: the walk's rate limits carry part of one primitive's motion into the next, which the
spread and the mean take in as a planner's random predecessor would.

A kick starts standing, with the ball anywhere in the planner's kick zone (`nao_plan.Tolerances`): the
motion controller walks up to it and kicks; the kick's duration is the time until the controller has
finished (approach included), its effect on the robot the displacement at that time, and the ball's travel
the distance and direction (from the robot's heading at the start) at which the ball comes to rest.

A rollout falls if the torso falls during the primitive (for a walk, the lead-in too: the primitive would
not have been reached); a fallen rollout counts in the fall rate only. Means and covariances are over the
rollouts that stayed up.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from nao_plan.effects import PRIMITIVES, EffectModel
from nao_plan.envs.nao import constants
from nao_plan.propositions import Tolerances

EFFECTS_FILE = Path(__file__).parent / "effects.json"  # shipped; written by experiments/calibrate_effects.py
LEAD_IN = (0.5, 1.5)  # s of walking before a walking primitive, uniform
KICK_SECONDS = 12.0  # s simulated from a kick's start: the controller finishes and the ball comes to rest


class Job(NamedTuple):
    """One rollout: the primitive, the lead-in primitive and its ticks (walks) or the ball in the robot frame
    (kicks)."""

    name: str
    lead_in: str
    lead_ticks: int
    ball: tuple[float, float]


def jobs(names, rollouts: int, seed: int, tolerances: Tolerances = Tolerances()) -> list[Job]:
    """`rollouts` jobs per primitive of `names`, reproducible from `seed`."""
    rng = np.random.default_rng(seed)
    walks = [n for n in names if PRIMITIVES[n].kind != "kick"]
    out = []
    for name in names:
        for _ in range(rollouts):
            if PRIMITIVES[name].kind == "kick":
                ball = (float(rng.uniform(tolerances.kick_near, tolerances.kick_far)),
                        float(rng.uniform(-tolerances.kick_half_width, tolerances.kick_half_width)))
                out.append(Job(name, "", 0, ball))
            else:
                shortest, longest = (round(t / constants.CONTROL_DT) for t in LEAD_IN)
                ticks = int(rng.integers(shortest, longest + 1))
                out.append(Job(name, str(rng.choice(walks)), ticks, (0.0, 0.0)))
    return out


def _in_frame(pose, point) -> np.ndarray:
    """`point` (x, y[, yaw]) in the frame of `pose` (x, y, yaw)."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = point[0] - pose[0], point[1] - pose[1]
    local = [c * dx + s * dy, -s * dx + c * dy]
    return np.array(local + ([point[2] - pose[2]] if len(point) > 2 else []))


def run(job: Job) -> dict:
    """One rollout in the C engine: {"fell"} and, if it stayed up, {"delta" [3]} and for a kick
    {"duration", "kick" [2]}."""
    from nao_plan.envs.nao import c_engine, motion

    dt = constants.CONTROL_DT
    spec = PRIMITIVES[job.name]
    if spec.kind != "kick":
        lead, ticks = job.lead_ticks, round(spec.duration / dt)
        actions = np.concatenate([np.repeat(motion.primitive_action(job.lead_in)[None], lead, 0),
                                  np.repeat(motion.primitive_action(job.name)[None], ticks, 0)])
        trajectory, _ = c_engine.run_actions(actions, ball=(5.0, 5.0))  # the ball out of the way
        if math.isfinite(trajectory.fell_at):
            return {"fell": True}
        start, end = trajectory.base[lead - 1], trajectory.base[-1]
        return {"fell": False, "delta": _in_frame(start, end).tolist()}
    # Standing at the origin facing +x (the torso of `model.standing_data`), so the robot frame is the world's.
    # The kick is asked for until it begins, as an executor does (asked for after it ended, it would begin
    # another); the C engine is deterministic, so a first run finds the tick at which it begins.
    ask = np.repeat(motion.primitive_action(job.name)[None], round(motion.APPROACH_SECONDS / dt), 0)
    trajectory, kicking = c_engine.run_actions(ask, ball=job.ball)
    if math.isfinite(trajectory.fell_at) or not kicking.any():
        return {"fell": math.isfinite(trajectory.fell_at), "missed": not kicking.any()}
    begins = int(np.argmax(kicking))
    actions = np.zeros((round(KICK_SECONDS / dt), 4), np.float32)
    actions[:begins + 1] = ask[0]
    trajectory, kicking = c_engine.run_actions(actions, ball=job.ball)
    if math.isfinite(trajectory.fell_at):
        return {"fell": True, "missed": False}
    if kicking[-1]:
        return {"fell": False, "missed": True}  # still kicking at the end: cannot happen with a 1.8 s kick
    ended = begins + int(np.argmax(~kicking[begins:]))  # the first tick after the kick
    travel = trajectory.ball[-1] - np.asarray(job.ball)
    speed = np.linalg.norm(trajectory.ball[-1] - trajectory.ball[-2]) / dt
    return {"fell": False, "missed": False, "delta": _in_frame((0.0, 0.0, 0.0), trajectory.base[ended]).tolist(),
            "duration": float(trajectory.time[ended]),
            "kick": [float(np.hypot(*travel)), float(math.atan2(travel[1], travel[0]))],
            "ball_at_rest": bool(speed < motion.REST_SPEED)}


def effect_model(names, results_by_name: dict, provenance: dict) -> EffectModel:
    """The `EffectModel` of the primitives `names` from their rollouts' results (`run`'s dicts)."""
    a = len(names)
    mean, cov = np.zeros((a, 3)), np.zeros((a, 3, 3))
    kick, kick_cov = np.zeros((a, 2)), np.zeros((a, 2, 2))
    duration, fall_rate = np.zeros(a), np.zeros(a)
    for i, name in enumerate(names):
        results = results_by_name[name]
        up = [r for r in results if not r["fell"] and not r.get("missed", False)]
        fall_rate[i] = sum(r["fell"] for r in results) / len(results)
        if len(up) < 2:
            raise ValueError(f"calibration: {name!r} stayed up and kicked in {len(up)} of {len(results)} rollouts; "
                             "a mean and a covariance need at least 2")
        delta = np.array([r["delta"] for r in up])
        mean[i], cov[i] = delta.mean(0), np.cov(delta.T)
        duration[i] = PRIMITIVES[name].duration
        if PRIMITIVES[name].kind == "kick":
            travel = np.array([r["kick"] for r in up])
            kick[i], kick_cov[i] = travel.mean(0), np.cov(travel.T)
            duration[i] = float(np.mean([r["duration"] for r in up]))
    return EffectModel(names=tuple(names), kinds=tuple(PRIMITIVES[n].kind for n in names), duration=duration,
                       mean=mean, cov=cov, fall_rate=fall_rate, kick=kick, kick_cov=kick_cov,
                       provenance=tuple(sorted((str(k), str(v)) for k, v in provenance.items())))


def default_effects() -> EffectModel:
    """The effect table calibrated for the shipped model, walk and kick (`EFFECTS_FILE`)."""
    return EffectModel.load(EFFECTS_FILE)
