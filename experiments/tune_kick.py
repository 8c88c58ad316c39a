"""Tune the kick's parameters by batch rollouts (the cross-entropy method), in MJX or MuJoCo's C engine.

Two kinds of start (`--starts`):

- `standing`: every candidate kicks with the left foot (the model is mirror-symmetric; `kick_robustness.py`
  measures both feet) from standing, the ball at the kick spot and moved by each of `OFFSETS`, so that the kick
  works for a ball that is not exactly where it belongs. The score is the ball's travel along the robot's heading
  after `--seconds`, less penalties for leaving the heading by more than `ANGLE_FREE`, for turning the robot (the
  swing's reaction spins it on its support foot), for falls and for the kick's duration.
- `walks`: every candidate runs the kick primitive as a plan does, `--kicks` times: the calibration's kick rollouts
  (`calibrate.jobs` of the `full` set with `execute.EXECUTION_CONFIG`'s kick zone: a lead-in walk, a predecessor,
  then the kick primitive's approach, aim and kick, the ball followed to rest), the same rollouts for every
  candidate and generation (common random numbers: the physics is deterministic, so candidates differ only by
  their parameters). The score is a low quantile of the ball's roll (its mean less `SPREAD_WEIGHT` standard
  deviations: a far target is missed by the short kicks), less the penalties for direction, falls, kicks that did
  not begin within the approach's time, and the primitive's duration. C engine only.

The best candidate's parameters are written as data (`envs/nao/kick_params.json` by default) with their
provenance.

    python experiments/tune_kick.py --engine c --population 32 --generations 15   # on a CPU, from standing
    python experiments/tune_kick.py --starts walks --start envs/nao/kick_params.json --population 12 \
        --generations 10 --kicks 40 --std 0.1 --elite 0.25                         # after walks, on a CPU
    python experiments/tune_kick.py --engine mjx --population 512                 # on a GPU
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import math
import multiprocessing
import os
import platform
import time
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from nao_plan.effects import ACTION_SETS, primitive
from nao_plan.envs import cem
from nao_plan.envs.nao import calibrate, constants, execute, kick, model as nao_model, mjx_engine, rollouts, walk

SEARCH = {
    "shift": (0.03, 0.09),
    "shift_time": (0.2, 0.7),
    "lift": (0.01, 0.08),
    "draw_back": (0.0, 0.1),
    "draw_time": (0.1, 0.5),
    "reach": (0.04, 0.18),
    "strike_height": (0.0, 0.05),
    "swing_time": (0.02, 0.2),
    "recover_time": (0.1, 0.6),
    "settle_time": (0.1, 0.5),
    "ball_gap": (0.01, 0.06),
}
OFFSETS = ((0.0, 0.0), (0.02, 0.0), (-0.02, 0.0), (0.0, 0.02), (0.0, -0.02))  # m, the ball from the kick spot
DISTANCE_CAP = 10.0  # m; farther counts as this far (beyond it only the direction matters)
ANGLE_FREE = math.radians(5)  # the ball may leave the heading by this much without penalty
ANGLE_PENALTY = 10.0  # m of score per rad beyond ANGLE_FREE
YAW_PENALTY = 5.0  # m of score per rad the robot turned during the kick
FALL_PENALTY = 10.0  # m of score per fallen rollout
DURATION_PENALTY = 0.5  # m of score per second of kick
# `walks`: the roll's mean less this many standard deviations, its 10th percentile were it normal.
SPREAD_WEIGHT = 1.28
NOT_BEGUN_PENALTY = 10.0  # m of score per kick not begun within the approach's time (the plan's kick failed)


def to_params(values: dict, base: kick.KickParams) -> kick.KickParams:
    """Searched values {name: [P]} over `base` -> a KickParams whose leaves are [P] arrays."""
    count = len(next(iter(values.values())))
    return kick.KickParams(**{f: jnp.asarray(values.get(f, np.full(count, v)), jnp.float32)
                              for f, v in base._asdict().items()})


def make_evaluate(runner: mjx_engine.MjxRunner, walk_params: walk.WalkParams, ticks: int):
    def one(params, offset):
        rollout = runner.kick_rollout(params, walk_params, jnp.array(True), offset, ticks)
        return rollout.ball[-1] - rollout.ball[0], rollout.base[-1, 2] - rollout.base[0, 2], rollout.fell_at

    # Over ball offsets (inner) and candidates (outer).
    return jax.jit(jax.vmap(jax.vmap(one, in_axes=(None, 0)), in_axes=(0, None)))


def _c_engine_kicks(job):
    """One candidate's kicks in MuJoCo's C engine (a worker process): ball travel [O, 2], the robot's turn
    [O] and falls [O]."""
    from nao_plan.envs.nao import c_engine

    values, offsets, seconds = job
    params = kick.KickParams(**values)
    travel, turn, fell = [], [], []
    for offset in offsets:
        trajectory = c_engine.run_kick(True, offset, seconds, params)
        travel.append(trajectory.ball[-1] - trajectory.ball[0])
        turn.append(trajectory.base[-1, 2] - trajectory.base[0, 2])
        fell.append(np.isfinite(trajectory.fell_at))
    return np.array(travel), np.array(turn), np.array(fell)


def score(travel: np.ndarray, turn: np.ndarray, fell: np.ndarray, durations: np.ndarray):
    """Per candidate, from the ball's travel [P, O, 2] (robot frame), the robot's turns [P, O] (rad), the
    falls [P, O] and the kick durations [P] (s): the score and its parts."""
    distance = np.where(fell, 0.0, np.minimum(travel[..., 0], DISTANCE_CAP))
    angle = np.abs(np.arctan2(travel[..., 1], travel[..., 0]))
    per_kick = (distance - ANGLE_PENALTY * np.maximum(angle - ANGLE_FREE, 0.0) - YAW_PENALTY * np.abs(turn)
                - FALL_PENALTY * fell)
    total = per_kick.mean(axis=1) - DURATION_PENALTY * durations
    parts = {"distance": distance.mean(axis=1), "worst_distance": distance.min(axis=1),
             "angle_deg": np.degrees(angle).mean(axis=1), "turn_deg": np.degrees(np.abs(turn)).mean(axis=1),
             "fell": fell.mean(axis=1), "duration": durations}
    return total, parts


def kick_zone():
    """The kick zone of the plans that are executed (`execute.EXECUTION_CONFIG`): where a plan's kick starts."""
    return execute.EXECUTION_CONFIG.tolerances


def walk_in_jobs(kicks: int, seed: int):
    """`kicks` of the calibration's kick rollouts (`calibrate.jobs`: the `full` set, every predecessor and standing,
    the balls in `kick_zone()`), drawn reproducibly from `seed`."""
    names = ACTION_SETS["full"]
    predecessors = sum(primitive(n).kind != "kick" for n in names) + 1  # and standing
    todo = [j for j in calibrate.jobs(names, -(-kicks // predecessors), seed, kick_zone())
            if primitive(j.name).kind == "kick"]
    return [todo[i] for i in np.random.default_rng(seed).permutation(len(todo))[:kicks]]


def walk_in_kicks(candidates: kick.KickParams, jobs) -> dict:
    """Every candidate ([P] leaves) run on every job in one batch of the C engine: {"roll", "angle", "duration"}
    [P, J] (nan where the kick was not done) and {"fell", "not_begun"} [P, J] bool."""
    count = len(candidates.shift)
    each = kick.KickParams(*(np.repeat(np.asarray(v, np.float32), len(jobs)) for v in candidates))
    engine = rollouts.CEngine(kick_params=each)
    try:
        results = calibrate.run(list(jobs) * count, engine)
    finally:
        engine.close()
    done = lambda r: not r["fell"] and not r["missed"]
    out = {"roll": [r["kick"][0] if done(r) else np.nan for r in results],
           "angle": [r["kick"][1] if done(r) else np.nan for r in results],
           "duration": [r["duration"] if done(r) else np.nan for r in results],
           "fell": [r["fell"] for r in results], "not_begun": [r["missed"] for r in results]}
    return {k: np.array(v).reshape(count, len(jobs)) for k, v in out.items()}


def walk_in_score(kicks: dict):
    """Per candidate, from `walk_in_kicks`'s arrays: the score and its parts."""
    roll = np.minimum(kicks["roll"], DISTANCE_CAP)
    angle = np.abs(kicks["angle"])
    with warnings.catch_warnings():  # a candidate none of whose kicks was done: its rolls' terms count 0
        warnings.simplefilter("ignore", RuntimeWarning)
        mean, spread = np.nanmean(roll, axis=1), np.nanstd(roll, axis=1)
        off_line = np.nanmean(np.maximum(angle - ANGLE_FREE, 0.0), 1)
        duration = np.nanmean(kicks["duration"], 1)
        parts = {"distance": mean, "distance_sd": spread, "worst_distance": np.nanmin(roll, axis=1),
                 "angle_deg": np.degrees(np.nanmean(angle, 1)),
                 "angle_sd_deg": np.degrees(np.nanstd(kicks["angle"], 1)), "fell": kicks["fell"].mean(1),
                 "not_begun": kicks["not_begun"].mean(1), "duration": duration}
    total = (np.nan_to_num(mean - SPREAD_WEIGHT * spread - ANGLE_PENALTY * off_line - DURATION_PENALTY * duration)
             - FALL_PENALTY * kicks["fell"].mean(1) - NOT_BEGUN_PENALTY * kicks["not_begun"].mean(1))
    return total, parts


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--population", type=int, default=256)
    ap.add_argument("--generations", type=int, default=12)
    ap.add_argument("--seconds", type=float, default=6.0,
                    help="standing: length of each rollout (the ball rolls on); walks: the calibration's")
    ap.add_argument("--elite", type=float, default=0.1, help="fraction of the population kept")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--starts", choices=("standing", "walks"), default="standing",
                    help="standing: kicks from standing, balls offset; walks: the kick primitive after walks, as "
                         "plans run it (the C engine)")
    ap.add_argument("--kicks", type=int, default=40, help="walks: the kick rollouts every candidate runs")
    ap.add_argument("--engine", choices=("mjx", "c"), default=None,
                    help="mjx: one vmapped batch per generation (for a GPU; the default from standing); c: MuJoCo's C "
                         "engine, one process per core from standing, one batch across the cores after walks (the "
                         "default and the only engine there)")
    ap.add_argument("--start", type=Path, default=None,
                    help="a kick_params.json to start the search from (default: the built-in KickParams)")
    ap.add_argument("--std", type=float, default=0.25, help="initial spread, as a fraction of each range")
    ap.add_argument("--out", type=Path, default=kick.PARAMS_FILE)
    args = ap.parse_args(argv)

    if args.engine is None:
        args.engine = "c" if args.starts == "walks" else "mjx"
    if args.starts == "walks" and args.engine != "c":
        ap.error("--starts walks: runs in the C engine only (--engine c)")
    if args.kicks < 2:
        ap.error(f"--kicks: at least 2 (a spread needs two), got {args.kicks}")
    rng = np.random.default_rng(args.seed)
    ticks = round(args.seconds / constants.CONTROL_DT)
    substeps = round(constants.CONTROL_DT / nao_model.load_model().opt.timestep)
    walk_params = walk.default_params()
    jobs = walk_in_jobs(args.kicks, args.seed) if args.starts == "walks" else None
    if args.engine == "mjx":
        evaluate_batch = make_evaluate(mjx_engine.MjxRunner(), walk_params, ticks)
    elif args.starts == "standing":
        pool = multiprocessing.get_context("spawn").Pool(os.cpu_count())
    base = kick.KickParams() if args.start is None else kick.load_params(args.start)
    offsets = np.array(OFFSETS, np.float32)

    def evaluate(values, generation):
        candidates = to_params(values, base)
        start = time.perf_counter()
        if jobs is not None:
            total, parts = walk_in_score(walk_in_kicks(candidates, jobs))
            return total, parts, {"seconds": time.perf_counter() - start}
        if args.engine == "mjx":
            travel, turn, fell_at = evaluate_batch(candidates, jnp.asarray(offsets))
            travel, turn, fell = np.asarray(travel), np.asarray(turn), np.isfinite(np.asarray(fell_at))
        else:
            work = [({f: float(v[i]) for f, v in candidates._asdict().items()}, offsets, args.seconds)
                    for i in range(args.population)]
            results = pool.map(_c_engine_kicks, work)
            travel, turn, fell = (np.stack([r[k] for r in results]) for k in range(3))
        elapsed = time.perf_counter() - start
        durations = np.asarray(kick.duration(candidates))
        total, parts = score(travel, turn, fell, durations)
        steps = args.population * len(OFFSETS) * ticks * substeps
        return total, parts, {"seconds": elapsed, "physics_steps_per_s": steps / elapsed}

    try:
        best = cem.cross_entropy(evaluate, SEARCH, base._asdict(), rng, args.population, args.generations,
                                 args.elite, args.std)
    finally:
        if args.engine == "c" and jobs is None:
            pool.close()
            pool.join()
    values = {f: round(best.values.get(f, v), 5) for f, v in base._asdict().items()}
    provenance = {
        "script": "experiments/tune_kick.py", "date": datetime.date.today().isoformat(),
        "engine": args.engine, "device": str(jax.devices()[0].device_kind) if args.engine == "mjx" else "cpu",
        "cpus": os.cpu_count(), "host": platform.node(), "jax": jax.__version__,
        "population": args.population, "generations": args.generations, "elite": args.elite, "std": args.std,
        "rollout_seconds": args.seconds if jobs is None else calibrate.KICK_SECONDS,
        "seed": args.seed, "starts": args.starts, "start": None if args.start is None else str(args.start),
        "start_provenance": None if args.start is None else json.loads(args.start.read_text())["provenance"],
        "walk_params": walk_params._asdict(), "score": best.score, "measured": best.parts, "search": SEARCH,
        **({"ball_offsets_m": OFFSETS} if jobs is None else
           {"kicks": args.kicks, "kick_zone": dataclasses.asdict(kick_zone()), "spread_weight": SPREAD_WEIGHT}),
        "history": best.history,
    }
    args.out.write_text(json.dumps({"format": kick.PARAMS_FORMAT, "params": values, "provenance": provenance},
                                   indent=1) + "\n")
    print(f"wrote {args.out}: score {best.score:.3f}", json.dumps(best.parts))


if __name__ == "__main__":
    main()
