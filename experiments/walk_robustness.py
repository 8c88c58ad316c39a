"""Every walking primitive, 100 rollouts of 10 s each in MuJoCo's C engine: falls, speeds, curve radii.

Each rollout starts from the standing pose, waits on the walk's zero command for a random 0-0.5 s (until
2026-12-24 the walk stepped in place on it, so the command arrived at a random phase of the gait; since then the
robot stands, and the command comes from the stance) and takes a push of a random direction and a random size up to --push
N s at a random time; standing still is the servos holding the pose with the same pushes. Writes
experiments/results/walk_robustness/<machine>.md and .json.

    python experiments/walk_robustness.py [--rollouts 100] [--push 1.0] [--seconds 10]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import platform
from pathlib import Path

import numpy as np
from tqdm import tqdm

from nao_plan.effects import PRIMITIVES
from nao_plan.envs.nao import constants, walk

OUT = Path(__file__).parent / "results" / "walk_robustness"
WALKS = ["straight", "backward", "side_left", "side_right", "turn_left", "turn_right", "curve_left_0.5",
         "curve_left_1.0", "curve_left_1.5", "curve_right_0.5", "curve_right_1.0", "curve_right_1.5"]


def _stand(seconds, push):
    """The servos holding the standing pose (no walk engine), pushed once."""
    import mujoco

    from nao_plan.envs.nao import c_engine, model as nao_model

    model = nao_model.load_model()
    data = nao_model.standing_data(model)
    mass = model.body_subtreemass[model.body("torso").id]
    fell = False
    for tick in range(round(seconds / constants.CONTROL_DT)):
        if tick == round(push[0] / constants.CONTROL_DT):
            data.qvel[:3] += push[1] / mass
        for _ in range(round(constants.CONTROL_DT / model.opt.timestep)):
            mujoco.mj_step(model, data)
        fell = fell or c_engine.fallen(data)
    return fell


def _rollout(job):
    from nao_plan.envs.nao import c_engine

    name, seconds, delay, push = job
    if name == "stand":
        return {"fell": _stand(seconds, push)}
    ticks = round(seconds / constants.CONTROL_DT)
    spec = PRIMITIVES.get(name)  # "in_place": the walk engine stepping on the spot
    command = np.zeros(3, np.float32) if spec is None else np.array([spec.forward, spec.lateral, spec.turn], np.float32)
    commands = np.where((np.arange(ticks) >= delay)[:, None], command[None, :], 0.0)
    trajectory = c_engine.run_walk(commands, push=push)
    if np.isfinite(trajectory.fell_at):
        return {"fell": True}
    # Speeds over the last 60 % of the rollout, in the robot frame of each tick.
    forward, left, turn = c_engine.mean_twist(trajectory.base[-round(0.6 * ticks) - 1:])
    return {"fell": False, "forward": float(forward), "left": float(left), "turn": float(turn)}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rollouts", type=int, default=100)
    ap.add_argument("--push", type=float, default=1.0, help="largest push, N s")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)

    rng = np.random.default_rng(args.seed)
    names = ["stand", "in_place"] + WALKS
    jobs = []
    for name in names:
        for _ in range(args.rollouts):
            delay = int(rng.integers(0, round(0.5 / constants.CONTROL_DT)))
            angle = rng.uniform(0, 2 * np.pi)
            size = rng.uniform(0, args.push)
            push = (float(rng.uniform(1.0, args.seconds - 1.0)), size * np.array([np.cos(angle), np.sin(angle), 0.0]))
            jobs.append((name, args.seconds, delay, push))
    with multiprocessing.get_context("spawn").Pool(os.cpu_count()) as pool:
        results = list(tqdm(pool.imap(_rollout, jobs, chunksize=4), total=len(jobs), desc="rollouts"))

    params = walk.default_params()
    rows = []
    for k, name in enumerate(names):
        part = results[k * args.rollouts:(k + 1) * args.rollouts]
        up = [r for r in part if not r["fell"]]
        row = {"primitive": name, "rollouts": len(part), "no_fall_rate": len(up) / len(part)}
        if up and "forward" in up[0]:
            for key in ("forward", "left", "turn"):
                row[key] = float(np.mean([r[key] for r in up]))
            if name.startswith("curve"):
                radii = [np.hypot(r["forward"], r["left"]) / abs(r["turn"]) for r in up]
                row["radius"] = float(np.mean(radii))
                row["radius_error"] = float(row["radius"] / float(name.rsplit("_", 1)[1]) - 1)
        if name in PRIMITIVES:
            spec = PRIMITIVES[name]
            row["command"] = [spec.forward, spec.lateral, spec.turn]
        rows.append(row)

    machine = f"{platform.machine()}-{os.cpu_count()}cpu"
    args.out.mkdir(parents=True, exist_ok=True)
    summary = {"machine": machine, "rollouts": args.rollouts, "push_max_N_s": args.push, "seconds": args.seconds,
               "seed": args.seed, "walk_params": params._asdict(), "rows": rows}
    (args.out / f"{machine}.json").write_text(json.dumps(summary, indent=1) + "\n")
    lines = [f"# Walk robustness ({args.rollouts} rollouts x {args.seconds:g} s per primitive, pushes up to "
             f"{args.push} N s, MuJoCo C engine, {machine})", "",
             "| primitive | command (fwd m/s, left m/s, turn rad/s) | no fall | forward m/s | left m/s | turn rad/s | radius m |",
             "|---|---|---|---|---|---|---|"]
    for row in rows:
        cmd = ", ".join(f"{v:g}" for v in row.get("command", [0, 0, 0]))
        speed = [f"{row[k]:+.3f}" if k in row else "" for k in ("forward", "left", "turn")]
        radius = f"{row['radius']:.2f} ({row['radius_error']:+.0%})" if "radius" in row else ""
        lines.append(f"| {row['primitive']} | {cmd} | {row['no_fall_rate']:.0%} | " + " | ".join(speed) + f" | {radius} |")
    (args.out / f"{machine}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
