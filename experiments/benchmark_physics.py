"""Physics throughput of the NAO soccer scene: MJX batches and MuJoCo's C engine on one thread, in one run.

Two motions: "stand", the robot holding its standing pose under its position servos (a small random
perturbation of the joints per batch member, so that the batch is not one state repeated), and "walk",
the walk engine in the loop walking straight, each member starting at its own gait phase (what tuning
and calibration run). Two models: the scene, and the scene with a feet-feet contact pair added (a box-box
pair, the most expensive collision in MJX, which the scene leaves out: the walk and the kick never bring
the feet together).

    python experiments/benchmark_physics.py [--batches 1,8,64,512] [--steps 100] [--motions stand,walk]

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

from nao_plan.envs.nao import constants, mjx_engine, model as nao_model, walk

OUT = Path(__file__).parent / "results" / "benchmark_physics"


def c_engine_steps_per_s(model, seconds: float = 3.0) -> float:
    data = nao_model.standing_data(model)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for _ in range(500):
            mujoco.mj_step(model, data)
        steps += 500
    return steps / (time.perf_counter() - start)


def with_feet_pair() -> mujoco.MjModel:
    """The scene with an l_foot-r_foot contact pair."""
    spec = mujoco.MjSpec.from_file(str(constants.SCENE_XML))
    spec.add_pair(geomname1="l_foot", geomname2="r_foot", condim=3, friction=[0.5, 0.5, 0.005, 1e-4, 1e-4])
    return spec.compile()


def _timed(rollout, data):
    """(seconds of the second call, compile seconds, output)."""
    start = time.perf_counter()
    out = jax.block_until_ready(rollout(data))
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    out = jax.block_until_ready(rollout(data))
    return time.perf_counter() - start, compile_s, out


def mjx_steps_per_s(model, batch: int, steps: int, motion: str, seed: int = 0) -> tuple[float, float]:
    """(physics steps per second over the batch, compile seconds) of `steps` physics steps per member."""
    key = jax.random.key(seed)
    if motion == "stand":
        mx = mjx.put_model(model)
        base = mjx.put_data(model, nao_model.standing_data(model))
        joints = jnp.asarray(nao_model.joint_qpos_index(model))
        noise = 0.01 * jax.random.normal(key, (batch, joints.shape[0]))
        data = jax.vmap(lambda n: base.replace(qpos=base.qpos.at[joints].add(n)))(noise)

        @jax.jit
        def rollout(d):
            return jax.lax.fori_loop(0, steps, lambda _, s: jax.vmap(mjx.step, in_axes=(None, 0))(mx, s), d).qpos

        elapsed, compile_s, qpos = _timed(rollout, data)
        done = steps
    else:
        runner = mjx_engine.MjxRunner(model)
        params = walk.default_params()
        ticks = max(1, steps // runner.addresses.substeps)
        delays = jax.random.randint(key, (batch,), 0, round(params.step_period / constants.CONTROL_DT) * 2)

        @jax.jit
        def rollout(delay):
            def one(d):
                commands = jnp.where((jnp.arange(ticks) >= d)[:, None], jnp.array([0.6, 0.0, 0.0]), 0.0)
                return runner.rollout(params, commands).base

            return jax.vmap(one)(delay)

        elapsed, compile_s, qpos = _timed(rollout, delays)
        done = ticks * runner.addresses.substeps
    assert bool(jnp.all(jnp.isfinite(qpos))), "NaN in the MJX rollout"
    return batch * done / elapsed, compile_s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--batches", default="1,8,64,512")
    ap.add_argument("--steps", type=int, default=100, help="physics steps per rollout (a walk: whole ticks)")
    ap.add_argument("--motions", default="stand,walk")
    ap.add_argument("--models", default="scene,with_feet_pair")
    args = ap.parse_args()
    models = {"scene": nao_model.load_model(), "with_feet_pair": with_feet_pair()}
    model = models["scene"]
    device = jax.devices()[0]
    machine = {"platform": platform.platform(), "cpus": os.cpu_count(), "jax": jax.__version__,
               "mujoco": mujoco.__version__, "device": device.device_kind, "date": time.strftime("%Y-%m-%d")}
    results = {"machine": machine, "timestep_s": model.opt.timestep, "steps_per_rollout": args.steps,
               "c_engine_steps_per_s": c_engine_steps_per_s(model), "mjx": []}
    c_rate = results["c_engine_steps_per_s"]
    print(f"MuJoCo C, one thread: {c_rate:.0f} steps/s")
    OUT.mkdir(parents=True, exist_ok=True)
    name = device.device_kind.replace(" ", "_").lower()
    for model_name in args.models.split(","):
        for motion in args.motions.split(","):
            for b in (int(v) for v in args.batches.split(",")):
                rate, compile_s = mjx_steps_per_s(models[model_name], b, args.steps, motion)
                results["mjx"].append({"model": model_name, "motion": motion, "batch": b, "steps_per_s": rate,
                                       "compile_s": compile_s, "vs_c_engine": rate / c_rate})
                print(f"MJX {model_name} {motion} batch {b}: {rate:.0f} steps/s ({rate / c_rate:.2f}x C; "
                      f"compile {compile_s:.0f} s)")
                # Written after every batch, so that a run cut short keeps what it measured.
                (OUT / f"{name}.json").write_text(json.dumps(results, indent=1) + "\n")
                lines = [f"Measured {machine['date']} on {machine['device']} ({machine['cpus']} CPUs, "
                         f"{machine['platform']}), jax {machine['jax']}, mujoco {machine['mujoco']}; timestep "
                         f"{model.opt.timestep} s, {args.steps} physics steps per rollout. C engine: the standing "
                         "robot.", "",
                         "| engine | model | motion | batch | physics steps/s | vs C engine |", "|---|---|---|---|---|---|",
                         f"| MuJoCo C, 1 thread | scene | stand | 1 | {c_rate:.0f} | 1.00 |"]
                lines += [f"| MJX | {r['model']} | {r['motion']} | {r['batch']} | {r['steps_per_s']:.0f} | "
                          f"{r['vs_c_engine']:.2f} |" for r in results["mjx"]]
                (OUT / f"{name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
