"""PPO on the NAO: `brax.training.agents.ppo` on the wrapped `nao_soccer_goal` environment, its environment steps per
second as Brax reports them (`training/sps`, the training epochs alone) and end to end (compiles and evaluations
included), and whether every metric it reports is finite.

Written with the machine's description to experiments/results/ppo/<device>.md and .json.

    python experiments/ppo_throughput.py [--timesteps 65536] [--envs 64] [--episode 128]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import jax
import numpy as np

from nao_plan.envs.nao import soccer

OUT = Path(__file__).parent / "results" / "ppo"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--timesteps", type=int, default=65536, help="environment steps (20 ms ticks) in all")
    ap.add_argument("--envs", type=int, default=64, help="environments stepped at once")
    ap.add_argument("--episode", type=int, default=128, help="ticks per episode")
    ap.add_argument("--unroll", type=int, default=16, help="ticks per rollout before an update")
    ap.add_argument("--evals", type=int, default=3, help="evaluations (the first before training)")
    args = ap.parse_args()
    from brax import envs
    from brax.training.agents.ppo import train as ppo

    if not hasattr(jax, "device_put_replicated"):  # see soccer.device_put_replicated
        jax.device_put_replicated = soccer.device_put_replicated
    reports = []
    start = time.perf_counter()

    def progress(steps, metrics):
        # Printed as it comes, so that a run stopped early shows how far it got (compiling, or past an evaluation).
        reports.append((int(steps), time.perf_counter() - start, metrics))
        print(f"{int(steps)} steps at {reports[-1][1]:.1f} s (training/sps "
              f"{float(metrics.get('training/sps', float('nan'))):.0f})", flush=True)

    ppo.train(environment=envs.get_environment("nao_soccer_goal"), num_timesteps=args.timesteps,
              episode_length=args.episode, num_envs=args.envs, batch_size=args.envs, num_minibatches=4,
              unroll_length=args.unroll, num_updates_per_batch=2, num_evals=args.evals, num_eval_envs=args.envs,
              seed=0, progress_fn=progress)
    wall = time.perf_counter() - start
    last_steps, _, last = reports[-1]
    scalars = {k: float(v) for _, _, m in reports for k, v in m.items() if np.ndim(v) == 0}
    result = {
        "machine": {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                    "cpus": os.cpu_count(), "jax": jax.__version__, "devices": [str(d) for d in jax.devices()],
                    "date": time.strftime("%Y-%m-%d")},
        "settings": vars(args), "steps": last_steps, "seconds": wall, "end_to_end_steps_per_s": last_steps / wall,
        "training_sps": float(last.get("training/sps", float("nan"))),
        "eval_reward": float(last.get("eval/episode_reward", float("nan"))),
        "all_finite": bool(all(np.isfinite(v) for v in scalars.values()))}
    print(f"{last_steps} environment steps in {wall:.1f} s: {result['end_to_end_steps_per_s']:.0f} steps/s end to end, "
          f"{result['training_sps']:.0f} steps/s training (Brax's training/sps); eval reward "
          f"{result['eval_reward']:.3f}; "
          f"every metric finite: {result['all_finite']}")
    OUT.mkdir(parents=True, exist_ok=True)
    name = jax.devices()[0].device_kind.replace(" ", "_").lower()
    (OUT / f"{name}.json").write_text(json.dumps(result, indent=1) + "\n")
    m = result["machine"]
    (OUT / f"{name}.md").write_text(
        f"Measured {m['date']} on {m['processor']}, {m['cpus']} CPUs, JAX devices {', '.join(m['devices'])}, jax "
        f"{m['jax']}: `brax.training.agents.ppo` on `nao_soccer_goal`, {args.envs} environments, episodes of "
        f"{args.episode} ticks, unrolls of {args.unroll}.\n\n| measurement | value |\n|---|---|\n"
        f"| environment steps | {last_steps} in {wall:.1f} s |\n"
        f"| steps/s, end to end (compiles, evaluations) | {result['end_to_end_steps_per_s']:.0f} |\n"
        f"| steps/s, training epochs (Brax's training/sps) | {result['training_sps']:.0f} |\n"
        f"| every reported metric finite | {result['all_finite']} |\n")
    print(f"wrote {OUT}/{name}.md and .json")


if __name__ == "__main__":
    main()
