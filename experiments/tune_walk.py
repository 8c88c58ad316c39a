"""Tune the walk engine's parameters by batch rollouts in MJX (the cross-entropy method).

Every candidate parameter set walks every task from the standing pose, the command arriving after a
random number of ticks (so at a random phase of the gait) and with a random push while stepping in
place; all rollouts of a generation are one vmapped, jitted MJX batch. The score rewards forward, side
and turning speed and punishes falls and heading drift; the best candidate's parameters are written as
data (`envs/nao/walk_params.json` by default) with their provenance.

    python experiments/tune_walk.py                      # a GPU run: population 256, 12 generations
    python experiments/tune_walk.py --population 8 --generations 1 --seconds 1   # a smoke run on a CPU
"""

from __future__ import annotations

import argparse
import datetime
import json
import multiprocessing
import os
import platform
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from nao_plan.envs import cem
from nao_plan.envs.nao import constants, model as nao_model, mjx_engine, walk

# Searched parameters and their ranges; the others keep their defaults.
SEARCH = {
    "step_period": (0.18, 0.32),
    "foot_lift": (0.02, 0.06),
    "com_height": (0.18, 0.34),
    "leg_height": (0.17, 0.205),
    "foot_width": (0.11, 0.15),
    "foot_forward": (-0.02, 0.02),
    "sway": (0.0, 0.03),
    "ankle_roll_gain": (-0.2, 0.3),
    "ankle_pitch_gain": (-0.3, 0.2),
    "hip_roll_gain": (-0.2, 0.2),
    "heading_gain": (0.0, 1.5),
    "max_forward": (0.4, 1.0),
    "max_side": (0.1, 0.3),
    "max_turn": (0.8, 2.0),
}

# (name, command (m/s, m/s, rad/s), the speed it is scored on: index into (x, y, yaw) in the start frame)
TASKS = (
    ("forward", (5.0, 0.0, 0.0), 0),
    ("backward", (-5.0, 0.0, 0.0), 0),
    ("left", (0.0, 5.0, 0.0), 1),
    ("turn_left", (0.0, 0.0, 5.0), 2),
    ("turn_right", (0.0, 0.0, -5.0), 2),
    ("in_place_pushed", (0.0, 0.0, 0.0), None),
)
WEIGHTS = {"forward": 1.0, "backward": 0.3, "left": 0.5, "turn_left": 0.1, "turn_right": 0.1}
FALL_PENALTY = 3.0  # score lost per fallen rollout fraction
DRIFT_PENALTY = 0.2  # score lost per rad of heading drift over a straight task
PUSH = 1.0  # N s, the push on the zero command (random direction in the horizontal plane); the shipped parameters
# were tuned while the walk stepped in place on it, as it did until 2026-12-24 (it stands now)


def to_params(values: dict, base: walk.WalkParams) -> walk.WalkParams:
    """Searched values {name: [P]} over `base` -> a WalkParams whose leaves are [P] arrays."""
    count = len(next(iter(values.values())))
    return walk.WalkParams(**{f: jnp.asarray(values.get(f, np.full(count, v)), jnp.float32)
                              for f, v in base._asdict().items()})


def make_evaluate(runner: mjx_engine.MjxRunner, ticks: int):
    def one(params, command, delay, push_tick, impulse):
        tick = jnp.arange(ticks)
        commands = jnp.where((tick >= delay)[:, None], command[None, :], 0.0)
        return runner.rollout(params, commands, push_tick, impulse)

    # Over tasks x seeds (inner) and candidates (outer).
    inner = jax.vmap(one, in_axes=(None, 0, 0, 0, 0))
    return jax.jit(jax.vmap(inner, in_axes=(0, None, 0, 0, 0)))


def _c_engine_rollouts(job):
    """One candidate's rollouts in MuJoCo's C engine (a worker process): final base poses and falls."""
    from nao_plan.envs.nao import c_engine

    values, commands, delay, push_tick, impulse, ticks = job
    params = walk.WalkParams(**values)
    finals, fell = [], []
    for command, d, p, j in zip(commands, delay, push_tick, impulse):
        series = np.where((np.arange(ticks) >= d)[:, None], command[None, :], 0.0)
        push = None if p < 0 else ((p + 1) * constants.CONTROL_DT - 1e-9, j)
        trajectory = c_engine.run_walk(series, params, push=push)
        finals.append(trajectory.base[-1])
        fell.append(np.isfinite(trajectory.fell_at))
    return np.array(finals), np.array(fell)


def score(final_base: np.ndarray, fell: np.ndarray, seconds: float, seeds: int):
    """Per candidate, from the final torso poses [P, tasks x seeds, 3] and the falls [P, tasks x seeds]:
    the score and its parts (speeds, fall fraction)."""
    fell = fell.reshape(-1, len(TASKS), seeds)
    base = final_base.reshape(fell.shape + (3,))
    speed = base / seconds  # [P, tasks, seeds, 3]
    total = -FALL_PENALTY * fell.mean(axis=(1, 2))
    parts = {"fell": fell.mean(axis=(1, 2))}
    for k, (name, command, axis) in enumerate(TASKS):
        if axis is None:
            continue
        s = np.where(fell[:, k], 0.0, speed[:, k, :, axis] * np.sign(command[axis])).mean(axis=1)
        parts[name] = s
        total = total + WEIGHTS[name] * s
        if axis != 2:
            drift = np.abs(base[:, k, :, 2]).mean(axis=1)
            total = total - DRIFT_PENALTY * drift
    return total, parts


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--population", type=int, default=256)
    ap.add_argument("--generations", type=int, default=12)
    ap.add_argument("--seeds", type=int, default=2, help="rollouts per task and candidate")
    ap.add_argument("--seconds", type=float, default=4.0, help="length of each rollout")
    ap.add_argument("--elite", type=float, default=0.1, help="fraction of the population kept")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--engine", choices=("mjx", "c"), default="mjx",
                    help="mjx: one vmapped batch per generation (for a GPU); c: MuJoCo's C engine, one process per core")
    ap.add_argument("--start", type=Path, default=None,
                    help="a walk_params.json to start the search from (default: the built-in WalkParams)")
    ap.add_argument("--std", type=float, default=0.25, help="initial spread, as a fraction of each range")
    ap.add_argument("--out", type=Path, default=Path(walk.__file__).parent / "walk_params.json")
    args = ap.parse_args(argv)

    rng = np.random.default_rng(args.seed)
    ticks = round(args.seconds / constants.CONTROL_DT)
    substeps = round(constants.CONTROL_DT / nao_model.load_model().opt.timestep)
    if args.engine == "mjx":
        evaluate_batch = make_evaluate(mjx_engine.MjxRunner(), ticks)
    else:
        pool = multiprocessing.get_context("spawn").Pool(os.cpu_count())
    base = walk.WalkParams() if args.start is None else walk.load_params(args.start)
    commands = jnp.asarray(np.repeat([t[1] for t in TASKS], args.seeds, axis=0), jnp.float32)
    pushed = np.repeat([t[0] == "in_place_pushed" for t in TASKS], args.seeds)

    def evaluate(values, generation):
        n = args.population * len(TASKS) * args.seeds
        delay = rng.integers(0, round(walk.WalkParams().step_period / constants.CONTROL_DT) * 2, n)
        push_tick = np.where(np.tile(pushed, args.population), rng.integers(ticks // 4, 3 * ticks // 4, n), -1)
        angle = rng.uniform(0, 2 * np.pi, n)
        impulse = PUSH * np.stack([np.cos(angle), np.sin(angle), np.zeros(n)], axis=1)
        shape = (args.population, len(TASKS) * args.seeds)
        delay, push_tick, impulse = delay.reshape(shape), push_tick.reshape(shape), impulse.reshape(shape + (3,))
        candidates = to_params(values, base)
        start = time.perf_counter()
        if args.engine == "mjx":
            rollouts = evaluate_batch(candidates, commands, jnp.asarray(delay), jnp.asarray(push_tick),
                                      jnp.asarray(impulse, jnp.float32))
            final_base = np.asarray(rollouts.base[:, :, -1, :])
            fell = np.isfinite(np.asarray(rollouts.fell_at))
        else:
            jobs = [({f: float(v[i]) for f, v in candidates._asdict().items()}, np.asarray(commands), delay[i],
                     push_tick[i], impulse[i], ticks) for i in range(args.population)]
            results = pool.map(_c_engine_rollouts, jobs)
            final_base = np.stack([r[0] for r in results])
            fell = np.stack([r[1] for r in results])
        elapsed = time.perf_counter() - start
        total, parts = score(final_base, fell, args.seconds, args.seeds)
        return total, parts, {"seconds": elapsed, "physics_steps_per_s": n * ticks * substeps / elapsed}

    try:
        best = cem.cross_entropy(evaluate, SEARCH, base._asdict(), rng, args.population, args.generations,
                                 args.elite, args.std)
    finally:
        if args.engine == "c":
            pool.close()
            pool.join()
    values = {f: round(float(np.asarray(v)[0]), 5)
              for f, v in to_params({k: [v] for k, v in best.values.items()}, base)._asdict().items()}
    provenance = {
        "script": "experiments/tune_walk.py", "date": datetime.date.today().isoformat(),
        "engine": args.engine, "device": str(jax.devices()[0].device_kind) if args.engine == "mjx" else "cpu",
        "cpus": os.cpu_count(), "host": platform.node(), "jax": jax.__version__,
        "population": args.population, "generations": args.generations, "seeds": args.seeds,
        "rollout_seconds": args.seconds, "seed": args.seed,
        "start": None if args.start is None else str(args.start),
        "start_provenance": None if args.start is None else json.loads(args.start.read_text())["provenance"],
        "score": best.score, "measured": best.parts,
        "search": SEARCH, "tasks": [t[0] for t in TASKS], "push_N_s": PUSH, "history": best.history,
    }
    args.out.write_text(json.dumps({"format": walk.PARAMS_FORMAT, "params": values, "provenance": provenance},
                                   indent=1) + "\n")
    print(f"wrote {args.out}: score {best.score:.3f}", json.dumps(best.parts))


if __name__ == "__main__":
    main()
