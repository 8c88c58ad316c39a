"""How well the effect table predicts the robot: random chains of walking primitives run in MuJoCo's C engine
(from standing, as a plan starts), each step's displacement against the table's marginal mean (what a primitive
does after any predecessor) and against its sequel (what it does after the primitive before it, the first after
standing), and the chain's end against the poses the two readings compose.

    python experiments/prediction_error.py [--chains 256] [--steps 5] [--actions full] [--seed 1] [--effects FILE]

Writes experiments/results/prediction_error/cpu.md (and .json).  The chains are drawn from a seed other than
the calibration's, so they are rollouts the table has not seen.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from nao_plan.effects import PRIMITIVES, EffectModel, action_set
from nao_plan.envs.nao import calibrate, constants, motion, rollouts

OUT = Path(__file__).parent / "results" / "prediction_error"


def _compose(pose, delta):
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    return np.stack([pose[:, 0] + c * delta[:, 0] - s * delta[:, 1], pose[:, 1] + s * delta[:, 0] + c * delta[:, 1],
                     pose[:, 2] + delta[:, 2]], 1)


def _in_frame(pose, point):
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    dx, dy = point[:, 0] - pose[:, 0], point[:, 1] - pose[:, 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, _wrap(point[:, 2] - pose[:, 2])], 1)


def _wrap(angle):
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _summary(errors: np.ndarray) -> dict:
    """errors [N, 3] (dx, dy, dtheta) -> position and heading error: mean, p50, p95."""
    position, heading = np.hypot(errors[:, 0], errors[:, 1]), np.abs(errors[:, 2])
    stats = lambda v: {"mean": float(v.mean()), "p50": float(np.percentile(v, 50)), "p95": float(np.percentile(v, 95))}
    return {"position_m": stats(position), "heading_rad": stats(heading)}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--chains", type=int, default=256)
    ap.add_argument("--steps", type=int, default=5, help="walking primitives per chain")
    ap.add_argument("--actions", default="full")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--effects", type=Path, default=calibrate.EFFECTS_FILE)
    args = ap.parse_args(argv)
    effects = EffectModel.load(args.effects)
    if effects.after is None:
        ap.error(f"--effects: {args.effects} has no sequels (calibrate it with experiments/calibrate_effects.py)")
    walks = [n for n in action_set(args.actions) if PRIMITIVES[n].kind != "kick"]
    rng = np.random.default_rng(args.seed)
    chains = rng.choice(walks, (args.chains, args.steps))
    # The steps of the chains differ in duration: each chain holds each primitive for its own ticks, all advancing
    # tick by tick, and each step's start and end are read where that chain's primitive changes.
    schedule = [[n for n in chain for _ in range(round(PRIMITIVES[n].duration / constants.CONTROL_DT))]
                for chain in chains]
    length = max(len(s) for s in schedule)
    boundaries = [np.cumsum([0] + [round(PRIMITIVES[n].duration / constants.CONTROL_DT) for n in chain])
                  for chain in chains]
    engine = rollouts.CEngine()
    start = time.time()
    robots = engine.standing(np.zeros((1, 3)), np.array([[5.0, 5.0]]))
    robots = rollouts.take(robots, np.zeros(args.chains, int))
    now = engine.read(robots)
    poses = np.zeros((args.chains, args.steps + 1, 3))
    fell = np.zeros(args.chains, bool)
    for t in tqdm(range(length), desc="ticks"):
        for i, b in enumerate(boundaries):
            k = np.searchsorted(b, t)
            if k < len(b) and b[k] == t:
                poses[i, k] = now.torso[i]
        actions = np.stack([motion.primitive_action(s[min(t, len(s) - 1)]) for s in schedule])
        robots, now = engine.tick(robots, actions)
        fell |= now.fallen
    for i, b in enumerate(boundaries):
        if b[-1] == length:  # the longest chains end with the last tick
            poses[i, -1] = now.torso[i]
    engine.close()
    seconds = time.time() - start
    up = ~fell
    poses = poses[up]
    chains = chains[up]
    # Unwrap the headings along each chain, so that composed headings compare.
    poses[..., 2] = np.unwrap(poses[..., 2], axis=1)
    index = {n: effects.index(n) for n in walks}
    marginal_errors, sequel_errors = [], []
    by_marginal, by_sequel = poses[:, 0].copy(), poses[:, 0].copy()
    previous_rows = np.full(len(poses), effects.row(None))
    for k in range(args.steps):
        a = np.array([index[n] for n in chains[:, k]])
        measured = _in_frame(poses[:, k], poses[:, k + 1])
        marginal, sequel = effects.mean[a], effects.after.mean[previous_rows, a]
        marginal_errors.append(measured - marginal)
        sequel_errors.append(measured - sequel)
        by_marginal, by_sequel = _compose(by_marginal, marginal), _compose(by_sequel, sequel)
        previous_rows = a
    marginal_errors, sequel_errors = np.concatenate(marginal_errors), np.concatenate(sequel_errors)
    for e in (marginal_errors, sequel_errors):
        e[:, 2] = _wrap(e[:, 2])
    end = lambda composed: np.concatenate([composed[:, :2] - poses[:, -1, :2],
                                           _wrap(composed[:, 2:] - poses[:, -1, 2:])], 1)
    result = {
        "machine": f"{platform.machine()}-{os.cpu_count()}cpu", "date": time.strftime("%Y-%m-%d"),
        "chains": int(args.chains), "fell": int(fell.sum()), "steps": args.steps, "seed": args.seed,
        "actions": args.actions, "effects": str(args.effects), "seconds": round(seconds, 1),
        "per_step": {"marginal": _summary(marginal_errors), "sequel": _summary(sequel_errors)},
        "chain_end": {"marginal": _summary(end(by_marginal)), "sequel": _summary(end(by_sequel))}}
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "cpu.json").write_text(json.dumps(result, indent=1) + "\n")
    rows = []
    for part, label in (("per_step", "one step (its start measured)"),
                        ("chain_end", f"end of a chain of {args.steps} (composed from the start)")):
        for reading in ("marginal", "sequel"):
            s = result[part][reading]
            rows.append(f"| {label} | {reading} | {s['position_m']['mean']:.3f} / {s['position_m']['p50']:.3f} / "
                        f"{s['position_m']['p95']:.3f} | {s['heading_rad']['mean']:.3f} / {s['heading_rad']['p50']:.3f}"
                        f" / {s['heading_rad']['p95']:.3f} |")
    text = "\n".join([
        f"# Prediction error of the effect table ({result['machine']}, {result['date']})", "",
        f"{len(poses)} random chains of {args.steps} walking primitives of the `{args.actions}` set from standing "
        f"(seed {args.seed}; {int(fell.sum())} fell and are left out), run in MuJoCo's C engine "
        f"(`rollouts.CEngine`, {seconds:.0f} s); table `{args.effects.name}` "
        f"({dict(effects.provenance).get('date', '?')}). `marginal`: each primitive's mean after any predecessor; "
        "`sequel`: its mean after the primitive before it (the first after standing).", "",
        "| what | reading | position error m (mean / p50 / p95) | heading error rad (mean / p50 / p95) |",
        "|---|---|---|---|", *rows, "",
        f"Reproduce: `python experiments/prediction_error.py --chains {args.chains} --steps {args.steps} "
        f"--seed {args.seed}`"])
    (OUT / "cpu.md").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
