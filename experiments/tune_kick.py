"""Tune the kick's parameters by batch rollouts (the cross-entropy method), in MJX or MuJoCo's C engine.

Every candidate kicks with the left foot (the model is mirror-symmetric; `kick_robustness.py` measures
both feet) from standing, the ball at the kick spot and moved by each of `OFFSETS`, so that the kick
works for a ball that is not exactly where it belongs. The score is the ball's travel along the robot's
heading after `--seconds`, less penalties for leaving the heading by more than `ANGLE_FREE`, for turning
the robot (the swing's reaction spins it on its support foot), for falls and for the kick's duration; the best candidate's parameters are written as data
(`envs/nao/kick_params.json` by default) with their provenance.

    python experiments/tune_kick.py --engine c --population 32 --generations 15   # on a CPU
    python experiments/tune_kick.py --engine mjx --population 512                 # on a GPU
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import multiprocessing
import os
import platform
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from nao_plan.envs import cem
from nao_plan.envs.nao import constants, kick, model as nao_model, mjx_engine, walk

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


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--population", type=int, default=256)
    ap.add_argument("--generations", type=int, default=12)
    ap.add_argument("--seconds", type=float, default=6.0, help="length of each rollout (the ball rolls on)")
    ap.add_argument("--elite", type=float, default=0.1, help="fraction of the population kept")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--engine", choices=("mjx", "c"), default="mjx",
                    help="mjx: one vmapped batch per generation (for a GPU); c: MuJoCo's C engine, one process per core")
    ap.add_argument("--start", type=Path, default=None,
                    help="a kick_params.json to start the search from (default: the built-in KickParams)")
    ap.add_argument("--std", type=float, default=0.25, help="initial spread, as a fraction of each range")
    ap.add_argument("--out", type=Path, default=kick.PARAMS_FILE)
    args = ap.parse_args(argv)

    rng = np.random.default_rng(args.seed)
    ticks = round(args.seconds / constants.CONTROL_DT)
    substeps = round(constants.CONTROL_DT / nao_model.load_model().opt.timestep)
    walk_params = walk.default_params()
    if args.engine == "mjx":
        evaluate_batch = make_evaluate(mjx_engine.MjxRunner(), walk_params, ticks)
    else:
        pool = multiprocessing.get_context("spawn").Pool(os.cpu_count())
    base = kick.KickParams() if args.start is None else kick.load_params(args.start)
    offsets = np.array(OFFSETS, np.float32)

    def evaluate(values, generation):
        candidates = to_params(values, base)
        start = time.perf_counter()
        if args.engine == "mjx":
            travel, turn, fell_at = evaluate_batch(candidates, jnp.asarray(offsets))
            travel, turn, fell = np.asarray(travel), np.asarray(turn), np.isfinite(np.asarray(fell_at))
        else:
            jobs = [({f: float(v[i]) for f, v in candidates._asdict().items()}, offsets, args.seconds)
                    for i in range(args.population)]
            results = pool.map(_c_engine_kicks, jobs)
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
        if args.engine == "c":
            pool.close()
            pool.join()
    values = {f: round(best.values.get(f, v), 5) for f, v in base._asdict().items()}
    provenance = {
        "script": "experiments/tune_kick.py", "date": datetime.date.today().isoformat(),
        "engine": args.engine, "device": str(jax.devices()[0].device_kind) if args.engine == "mjx" else "cpu",
        "cpus": os.cpu_count(), "host": platform.node(), "jax": jax.__version__,
        "population": args.population, "generations": args.generations, "rollout_seconds": args.seconds,
        "seed": args.seed, "start": None if args.start is None else str(args.start),
        "start_provenance": None if args.start is None else json.loads(args.start.read_text())["provenance"],
        "walk_params": walk_params._asdict(), "score": best.score, "measured": best.parts, "search": SEARCH,
        "ball_offsets_m": OFFSETS, "history": best.history,
    }
    args.out.write_text(json.dumps({"format": kick.PARAMS_FORMAT, "params": values, "provenance": provenance},
                                   indent=1) + "\n")
    print(f"wrote {args.out}: score {best.score:.3f}", json.dumps(best.parts))


if __name__ == "__main__":
    main()
