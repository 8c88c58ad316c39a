"""The kick, 100 rollouts per foot in MuJoCo's C engine: where the ball comes to rest, and falls.

Each rollout kicks from standing with the ball at the kick spot moved by a random offset of up to
--offset m in x and in y (a ball is never exactly where it belongs), takes a push of a random direction
and a random size up to --push N s at a random time during the kick, and runs until --seconds (the
ball has stopped rolling by then). Writes experiments/results/kick_robustness/<machine>.md and .json.

    python experiments/kick_robustness.py [--rollouts 100] [--offset 0.02] [--push 0.5] [--seconds 14]
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import platform
from pathlib import Path

import numpy as np
from tqdm import tqdm

from nao_plan.envs.nao import kick, walk

OUT = Path(__file__).parent / "results" / "kick_robustness"


def _rollout(job):
    from nao_plan.envs.nao import c_engine

    left, offset, push, seconds = job
    run = c_engine.run_kick(left, offset, seconds, push=push, stop_on_fall=False)
    travel = run.ball[-1] - run.ball[0]
    still = float(np.hypot(*(run.ball[-1] - run.ball[-2])) / (run.time[-1] - run.time[-2]))
    return {"fell": bool(np.isfinite(run.fell_at)), "distance": float(np.hypot(*travel)),
            "angle_deg": math.degrees(math.atan2(travel[1], travel[0])), "ball_speed_at_end": still,
            "robot_turn_deg": math.degrees(run.base[-1, 2] - run.base[0, 2])}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rollouts", type=int, default=100, help="per foot")
    ap.add_argument("--offset", type=float, default=0.02, help="largest ball offset from the kick spot, m")
    ap.add_argument("--push", type=float, default=0.5, help="largest push, N s")
    ap.add_argument("--seconds", type=float, default=14.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)

    rng = np.random.default_rng(args.seed)
    params = kick.default_params()
    jobs = []
    for left in (True, False):
        for _ in range(args.rollouts):
            offset = tuple(rng.uniform(-args.offset, args.offset, 2))
            angle, size = rng.uniform(0, 2 * np.pi), rng.uniform(0, args.push)
            push = (float(rng.uniform(0.0, kick.duration(params))), size * np.array([np.cos(angle), np.sin(angle), 0.0]))
            jobs.append((left, offset, push, args.seconds))
    with multiprocessing.get_context("spawn").Pool(os.cpu_count()) as pool:
        results = list(tqdm(pool.imap(_rollout, jobs, chunksize=4), total=len(jobs), desc="kicks"))

    rows = []
    for k, foot in enumerate(("left", "right")):
        part = results[k * args.rollouts:(k + 1) * args.rollouts]
        distance = np.array([r["distance"] for r in part])
        angle = np.array([r["angle_deg"] for r in part])
        up = np.array([not r["fell"] for r in part])
        turn = np.array([r["robot_turn_deg"] for r in part])
        rows.append({
            "foot": foot, "rollouts": len(part), "stayed_up_rate": float(up.mean()),
            "distance_median": float(np.median(distance)), "distance_p10": float(np.percentile(distance, 10)),
            "distance_min": float(distance.min()), "angle_mean_deg": float(angle.mean()),
            "angle_abs_max_deg": float(np.abs(angle).max()),
            "within_10_deg_rate": float(np.mean(np.abs(angle) <= 10)),
            "at_least_3_m_rate": float(np.mean(distance >= 3)),
            "kicked_and_up_rate": float(np.mean(up & (distance >= 3) & (np.abs(angle) <= 10))),
            "ball_speed_at_end_max": float(max(r["ball_speed_at_end"] for r in part)),
            "robot_turn_mean_deg": float(turn[up].mean()) if up.any() else math.nan,
        })

    machine = f"{platform.machine()}-{os.cpu_count()}cpu"
    args.out.mkdir(parents=True, exist_ok=True)
    summary = {"machine": machine, "rollouts_per_foot": args.rollouts, "offset_max_m": args.offset,
               "push_max_N_s": args.push, "seconds": args.seconds, "seed": args.seed,
               "kick_params": params._asdict(), "kick_duration_s": kick.duration(params),
               "walk_params": walk.default_params()._asdict(), "rows": rows}
    (args.out / f"{machine}.json").write_text(json.dumps(summary, indent=1) + "\n")
    lines = [f"# Kick robustness ({args.rollouts} kicks per foot, ball up to {args.offset * 100:g} cm off the kick "
             f"spot, pushes up to {args.push} N s, {args.seconds:g} s each, MuJoCo C engine, {machine})", "",
             f"Kick duration {kick.duration(params):.2f} s. Distance: where the ball came to rest (the largest ball "
             f"speed left at the end: {max(r['ball_speed_at_end_max'] for r in rows):.3f} m/s).", "",
             "| foot | stayed up | distance median m | p10 m | min m | angle mean deg | abs max deg | within 10 deg "
             "| >= 3 m | kicked >= 3 m, within 10 deg, up | robot turned, mean deg |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['foot']} | {r['stayed_up_rate']:.0%} | {r['distance_median']:.2f} | {r['distance_p10']:.2f} "
                     f"| {r['distance_min']:.2f} | {r['angle_mean_deg']:+.1f} | {r['angle_abs_max_deg']:.1f} "
                     f"| {r['within_10_deg_rate']:.0%} | {r['at_least_3_m_rate']:.0%} | {r['kicked_and_up_rate']:.0%} "
                     f"| {r['robot_turn_mean_deg']:+.1f} |")
    (args.out / f"{machine}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
