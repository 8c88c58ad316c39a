"""Physics throughput of the NAO soccer scene: MJX batches and MuJoCo's C engine on one thread, in one run.

The robot holds its standing pose under its position servos (the walk engine is not written yet), with a
small random perturbation of the joints per batch member so that the batch is not one state repeated.

    python experiments/benchmark_physics.py [--batches 1,8,64,512] [--steps 100]

Writes experiments/results/benchmark_physics/<device>.md and .json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx

from nao_plan.envs.nao import model as nao_model

OUT = Path(__file__).parent / "results" / "benchmark_physics"


def c_engine_steps_per_s(model, seconds: float = 3.0) -> float:
    data = nao_model.standing_data(model)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for _ in range(500):
            mujoco.mj_step(model, data)
        steps += 500
    return steps / (time.perf_counter() - start)


def mjx_steps_per_s(model, batch: int, steps: int, seed: int = 0) -> tuple[float, float]:
    """(physics steps per second over the batch, compile seconds)."""
    mx = mjx.put_model(model)
    base = mjx.put_data(model, nao_model.standing_data(model))
    joints = jnp.asarray(nao_model.joint_qpos_index(model))
    noise = 0.01 * jax.random.normal(jax.random.key(seed), (batch, joints.shape[0]))
    data = jax.vmap(lambda n: base.replace(qpos=base.qpos.at[joints].add(n)))(noise)

    @jax.jit
    def rollout(d):
        return jax.lax.fori_loop(0, steps, lambda _, s: jax.vmap(mjx.step, in_axes=(None, 0))(mx, s), d)

    start = time.perf_counter()
    out = jax.block_until_ready(rollout(data))
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    out = jax.block_until_ready(rollout(out))
    elapsed = time.perf_counter() - start
    assert bool(jnp.all(jnp.isfinite(out.qpos))), "NaN in the MJX rollout"
    return batch * steps / elapsed, compile_s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--batches", default="1,8,64,512")
    ap.add_argument("--steps", type=int, default=100)
    args = ap.parse_args()
    model = nao_model.load_model()
    device = jax.devices()[0]
    machine = {"platform": platform.platform(), "cpus": os.cpu_count(), "jax": jax.__version__,
               "mujoco": mujoco.__version__, "device": device.device_kind, "date": time.strftime("%Y-%m-%d")}
    results = {"machine": machine, "timestep_s": model.opt.timestep, "steps_per_rollout": args.steps,
               "c_engine_steps_per_s": c_engine_steps_per_s(model), "mjx": {}}
    print(f"MuJoCo C, one thread: {results['c_engine_steps_per_s']:.0f} steps/s")
    OUT.mkdir(parents=True, exist_ok=True)
    name = device.device_kind.replace(" ", "_").lower()
    for b in (int(v) for v in args.batches.split(",")):
        rate, compile_s = mjx_steps_per_s(model, b, args.steps)
        results["mjx"][b] = {"steps_per_s": rate, "compile_s": compile_s,
                             "vs_c_engine": rate / results["c_engine_steps_per_s"]}
        print(f"MJX batch {b}: {rate:.0f} steps/s ({rate / results['c_engine_steps_per_s']:.2f}x C; "
              f"compile {compile_s:.0f} s)")
        # Written after every batch, so that a run cut short keeps what it measured.
        (OUT / f"{name}.json").write_text(json.dumps(results, indent=1) + "\n")
        lines = [f"Measured {machine['date']} on {machine['device']} ({machine['cpus']} CPUs, {machine['platform']}), "
                 f"jax {machine['jax']}, mujoco {machine['mujoco']}; timestep {model.opt.timestep} s, standing "
                 f"robot, {args.steps} steps per rollout.", "",
                 "| engine | batch | physics steps/s | vs C engine |", "|---|---|---|---|",
                 f"| MuJoCo C, 1 thread | 1 | {results['c_engine_steps_per_s']:.0f} | 1.00 |"]
        lines += [f"| MJX | {k} | {v['steps_per_s']:.0f} | {v['vs_c_engine']:.2f} |" for k, v in results["mjx"].items()]
        (OUT / f"{name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
