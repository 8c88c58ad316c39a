"""Sweeps as data (`nao_plan.sweep`, `nao-plan sweep CONFIG`): the configuration file and its grid, the chunk
files against planning the same scenarios directly, an interrupted sweep resumed to the uninterrupted one's
results, and a sweep of two `jax.distributed` processes equal to one process's."""

import dataclasses
import json
import os
import re
import socket
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pyarrow.parquet as pq
import pytest

import nao_plan
from nao_plan import Pruning, cli, sweep
from nao_plan.sweep import SweepConfig

CONFIG = """
effects = "analytic"
rows_per_chunk = 16

[scenarios]
n = 40
seed = 7
robot_distance = [0.2, 1.5]

[planner]
depth = 6
pool = 8
[planner.tolerances]
heading = 0.3

[grid]
actions = ["paper", "paper_left"]
"""


def _config(tmp_path, text=CONFIG):
    path = tmp_path / "sweep.toml"
    path.write_text(text)
    return path


def _rows(out, variant):
    """A variant's rows, every chunk in order, as plain Python (the comparisons' form)."""
    files = sorted((out / "chunks" / variant).glob("chunk_*.parquet"))
    return [row for f in files for row in pq.read_table(f).to_pylist()]


def test_the_readme_s_sweep_files_are_accepted(tmp_path):
    """Each TOML file the README shows loads, its grid and settings checked as a sweep checks them before it runs."""
    readme = (Path(__file__).parents[1] / "README.md").read_text()
    files = re.findall(r"```toml\n(.*?)```", readme, re.S)
    assert len(files) == 2
    for i, text in enumerate(files):
        path = tmp_path / f"readme_{i}.toml"
        path.write_text(text)
        config = SweepConfig.load(path)
        assert len(config.variants()) > 1
        for variant in config.variants():
            config.planner_config(variant)


def test_the_configuration_file_and_its_grid(tmp_path):
    config = SweepConfig.load(_config(tmp_path))
    assert [v.name for v in config.variants()] == ["actions-paper", "actions-paper_left"]
    planners = [config.planner_config(v) for v in config.variants()]
    assert [p.actions for p in planners] == ["paper", "paper_left"] and {p.depth for p in planners} == {6}
    assert SweepConfig.from_dict(config.to_dict()) == config and SweepConfig.from_dict(config.to_dict()).key() == \
        config.key()
    grid = SweepConfig.from_dict({"grid": {"tolerances.heading": [0.2, 0.4], "depth": [4, 6]}})
    assert len(grid.variants()) == 4
    assert {grid.planner_config(v).tolerances.heading for v in grid.variants()} == {0.2, 0.4}
    pruned = SweepConfig.from_dict({"planner": {"pruning": {"time_bound": False}},
                                    "grid": {"pruning.dedup_cell": ["none", [1e-3, 1e-3]]}})
    assert [c.pruning for c in map(pruned.planner_config, pruned.variants())] == [
        Pruning(time_bound=False), Pruning(time_bound=False, dedup_cell=(1e-3, 1e-3))]
    assert SweepConfig.from_dict(pruned.to_dict()) == pruned
    # TOML has no null: the word says None where the field may be None, and stays a word where it may not.
    nulls = SweepConfig.from_dict({"planner": {"pool": 8, "chunk": "none"}, "grid": {"widen_to": [1024, "None"]}})
    assert [(c.pool, c.chunk, c.widen_to) for c in map(nulls.planner_config, nulls.variants())] == [
        (8, None, 1024), (8, None, None)]
    assert SweepConfig.from_dict(nulls.to_dict()) == nulls
    with pytest.raises(ValueError, match=r"depth: must be an integer"):
        SweepConfig.from_dict({"planner": {"depth": "none"}})
    for data, message in [({"scenario": {}}, r"scenario: must be a key of"),
                          ({"scenarios": {"count": 3}}, r"scenarios.count: must be a key of"),
                          ({"scenarios": {"n": 0}}, r"scenarios.n: must be an integer in \[1,"),
                          ({"scenarios": {"robot_distance": [3, 1]}},
                           r"scenarios.robot_distance: must be \[low, high\]"),
                          ({"planner": {"depht": 3}}, r"planner.depht: must be a key of"),
                          ({"planner": {"tolerances": {"heading_": 1}}}, r"planner.tolerances.heading_: must be a key"),
                          ({"planner": {"pruning": {"table": False}}}, r"planner.pruning.table: must be a key"),
                          ({"planner": {"pruning": {"table_bound": "no"}}}, r"table_bound: must be True or False"),
                          ({"planner": {"pruning": True}}, r"planner.pruning: must be a table of Pruning fields"),
                          ({"grid": {"radius": [1, 2]}}, r"grid.radius: must be a key of"),
                          ({"grid": {"depth": 5}}, r"grid.depth: must be a list of values"),
                          ({"grid": {"depth": [5, 99]}}, r"depth: must be an integer in \[1, 24\]"),
                          ({"model": "graph"}, r"model: must be one of"),
                          ({"effects": "nowhere.json"}, r"effects: must be one of .*or 'calibrate'"),
                          ({"grid": {"effects": ["analytic", "nowhere.json"]}}, r"grid.effects: must be one of")]:
        with pytest.raises(ValueError, match=message):
            SweepConfig.from_dict(data)
    with pytest.raises(ValueError, match=r"planner.depht: must be a key of"):
        SweepConfig(planner=(("depht", 3),))
    bad = tmp_path / "bad.toml"
    bad.write_text("n = [")
    with pytest.raises(ValueError, match="config: .* is not TOML"):
        SweepConfig.load(bad)


def test_a_sweep_of_a_grid_writes_each_variants_plans_as_planning_them_directly(tmp_path, capsys):
    out = tmp_path / "out"
    assert cli.main(["sweep", str(_config(tmp_path)), "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "| actions-paper |" in printed and "| actions-paper_left |" in printed
    summary = json.loads((out / "summary.json").read_text())
    config = SweepConfig.load(tmp_path / "sweep.toml")
    scenarios = nao_plan.random_scenarios(jax.random.key(7), 40, robot_distance=(0.2, 1.5))
    for variant in config.variants():
        rows = _rows(out, variant.name)
        assert len(list((out / "chunks" / variant.name).glob("*.parquet"))) == 3 and [r["index"] for r in rows] == \
            list(range(40))
        # Chunk by chunk: among plans of equal time the search keeps the first in its pool's order, which depends
        # on the batch a scenario is planned in.
        planner = sweep.make_planner(config, variant)
        plans = [p for first in range(0, 40, 16) for p in (lambda b: [b[j] for j in range(len(b))])(
            planner.plan_batch(scenarios.slice(first, first + 16)))]
        for i, row in enumerate(rows):
            plan = plans[i]
            assert (row["robot_x"], row["ball_y"], row["target_x"]) == (
                scenarios.robot[i, 0], scenarios.ball[i, 1], scenarios.target[i, 0])
            assert row["status"] == plan.status and row["found"] == plan.found
            assert row["actions"] == list(plan.actions)
            # depth and duration only for a plan (a search's layers are not a plan's length)
            assert (row["depth"], row["duration"]) == ((plan.depth, pytest.approx(plan.duration)) if plan.found
                                                       else (None, None))
        figures = summary["variants"][variant.name]
        assert sum(figures["status"].values()) == 40 and len(figures["depth_histogram"]) == 7
        assert figures["solved_rate"] == np.mean([r["found"] for r in rows]) and 0 < figures["solved_rate"] < 1
    assert summary["machine"]["versions"]["jax"] == jax.__version__ and set(summary["phases_s"]) == {
        "scenarios", "calibrate", "compile", "plan", "write", "physics", "summary"}
    assert (out / "sweep.png").stat().st_size > 0
    # Flags beside the file, another sweep in the same folder: refused, each in a line.
    assert cli.main(["sweep", str(tmp_path / "sweep.toml"), "--n", "5", "--out", str(out)]) == 2
    assert "--n: the configuration file" in capsys.readouterr().err
    assert cli.main(["sweep", "--n", "5", "--out", str(out)]) == 2
    assert "holds another sweep" in capsys.readouterr().err
    for flags in (["--processes", "0"], ["--process-id", "1"], ["--processes", "2", "--process-id", "2",
                                                                 "--coordinator", "localhost:1"]):
        assert cli.main(["sweep", "--n", "5", "--out", str(tmp_path / "p"), *flags]) == 2
        assert "--process" in capsys.readouterr().err and not (tmp_path / "p").exists()


def test_an_interrupted_sweep_resumes_to_the_uninterrupted_ones_results(tmp_path):
    """Stopped after two of its six chunks (and with a half-written file left, as a kill mid-write leaves one),
    the sweep plans only the four others when run again, and its rows and summary are the uninterrupted run's."""
    config = SweepConfig(n=48, seed=3, effects="analytic", rows_per_chunk=8, planner=(("depth", 4), ("pool", 8)))
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    sweep.report(whole, config, sweep.run(config, whole))

    class Stop(Exception):
        pass

    done = []

    def stop_after_two(scenarios):
        done.append(scenarios)
        if len(done) == 2:
            raise Stop

    with pytest.raises(Stop):
        sweep.run(config, cut, progress=stop_after_two)
    assert len(list((cut / "chunks" / "base").glob("*.parquet"))) == 2
    (cut / "chunks" / "base" / ".chunk_000002.parquet.99.part").write_bytes(b"PAR1 half a file")
    planned = []
    sweep.report(cut, config, sweep.run(config, cut, progress=planned.append))
    assert planned == [8] * 6  # two skipped, four planned
    assert _rows(cut, "base") == _rows(whole, "base")
    a, b = (json.loads((d / "summary.json").read_text())["variants"]["base"] for d in (whole, cut))
    assert a.pop("planning")["0"]["chunks"] == b.pop("planning")["0"]["chunks"] == 6
    assert a == b


def test_a_physics_sample_runs_the_first_chunks_plans_in_physics_and_resumes_to_the_same_runs(tmp_path):
    """`physics_sample`: the plans of the sweep's first scenarios run in MuJoCo's C engine with the monitor, a row
    per run; the summary counts the outcomes.  Run again without its file (the chunk written), the first chunk's
    plans are made again and run to the same outcomes.  More than the first chunk is refused by name."""
    import pyarrow.parquet as pq

    config = SweepConfig(n=6, seed=11, robot_distance=(0.3, 0.8), target_distance=(2.0, 4.0), rows_per_chunk=4,
                         physics_sample=3, planner=(("depth", 6),))
    out = tmp_path / "out"
    runs = []
    sweep.report(out, config, sweep.run(config, out, physics_progress=runs.append))
    assert runs == [1, 1, 1]
    table = pq.read_table(out / "physics" / "base.parquet").to_pylist()
    rows = _rows(out, "base")[:3]
    assert [t["index"] for t in table] == [0, 1, 2] and [t["status"] for t in table] == [r["status"] for r in rows]
    assert all(t["outcome"] in ("scored", "missed", "no_plan", "fell", "gave_up", "left_field") for t in table)
    assert [t["planned_duration"] is None for t in table] == [not r["found"] for r in rows]
    physics = json.loads((out / "summary.json").read_text())["variants"]["base"]["physics"]
    assert physics["runs"] == 3 and sum(physics["outcomes"].values()) == 3
    kicked = [t["outcome"] == "scored" and t["kicked_to_target"] for t in table]
    assert physics["kicked_to_target_rate"] == pytest.approx(np.mean(kicked))
    assert "Physics checks" in (out / "summary.md").read_text()
    (out / "physics" / "base.parquet").unlink()
    sweep.run(config, out)
    again = pq.read_table(out / "physics" / "base.parquet").to_pylist()
    assert [(t["outcome"], t["replans"]) for t in again] == [(t["outcome"], t["replans"]) for t in table]
    with pytest.raises(ValueError, match=r"physics_sample: must be an integer in \[0, 4\]"):
        SweepConfig(n=6, rows_per_chunk=4, physics_sample=5)


def test_an_open_loop_physics_check_runs_the_sample_as_one_batch(tmp_path):
    """`physics_check = "c"`: the sample's plans run open loop as one batch (`replay_batch`, the C engine here; 'mjx'
    is the same code on MJX's engine), no re-plans; its outcomes are the replay's, its configuration round-trips,
    and a check without a sample, or of an unknown kind, is refused by name."""
    import pyarrow.parquet as pq

    from nao_plan.envs.nao import batch_replay

    config = SweepConfig(n=6, seed=11, robot_distance=(0.3, 0.8), target_distance=(2.0, 4.0), rows_per_chunk=4,
                         physics_sample=3, physics_check="c", planner=(("depth", 6),))
    assert SweepConfig.from_dict(config.to_dict()) == config and config.to_dict()["physics_check"] == "c"
    assert "physics_check" not in dataclasses.replace(config, physics_check="monitor").to_dict()  # older folders
    out = tmp_path / "out"
    runs = []
    sweep.report(out, config, sweep.run(config, out, physics_progress=runs.append))
    assert runs == [3]
    table = pq.read_table(out / "physics" / "base.parquet").to_pylist()
    rows = _rows(out, "base")[:3]
    assert all(t["outcome"] in batch_replay.OUTCOMES and t["replans"] == 0 for t in table)
    assert [t["outcome"] == "no_plan" for t in table] == [not r["found"] for r in rows]
    assert all(t["time_to_kick"] is not None for t in table if t["outcome"] in ("scored", "missed"))
    physics = json.loads((out / "summary.json").read_text())["variants"]["base"]["physics"]
    assert physics["runs"] == 3 and sum(physics["outcomes"].values()) == 3
    assert "open loop" in (out / "summary.md").read_text()
    with pytest.raises(ValueError, match="physics_check: must be left out where physics_sample is 0"):
        SweepConfig(n=6, physics_check="mjx")
    with pytest.raises(ValueError, match="physics_check: must be one of"):
        SweepConfig(n=6, physics_sample=2, physics_check="gpu")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def test_two_jax_distributed_processes_sweep_what_one_does(tmp_path):
    """`--processes 2` on this host through `jax.distributed`: each process plans every other chunk on its own
    devices and writes its own files; process 0 summarises once all are written.  Rows and figures equal one
    process's, and that process's with one JAX device rather than one per core (a chunk's answers, ties among plans
    of equal time included, do not depend on the devices); the chunks' metadata say which process planned them."""
    # One variant: what is compared is the split over processes, and each of the three processes compiles every
    # variant's searches.
    config = _config(tmp_path, CONFIG.replace('actions = ["paper", "paper_left"]', 'actions = ["paper"]'))
    one, two = tmp_path / "one", tmp_path / "two"
    address = f"localhost:{_free_port()}"
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    command = [sys.executable, "-m", "nao_plan.cli", "sweep", str(config), "--quiet", "--out"]
    # The reference: `nao-plan` in a process whose JAX started with one CPU device (it then keeps it).
    one_device = ("import sys, jax; jax.config.update('jax_num_cpu_devices', 1); assert len(jax.devices()) == 1; "
                  "from nao_plan import cli; sys.exit(cli.main(sys.argv[1:]))")
    single = subprocess.run([sys.executable, "-c", one_device, "sweep", str(config), "--quiet", "--out", str(one)],
                            env=env, capture_output=True, text=True, timeout=600)
    assert single.returncode == 0, single.stderr[-2000:]
    procs = [subprocess.Popen(command + [str(two), "--processes", "2", "--process-id", str(i), "--coordinator", address],
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in range(2)]
    outputs = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [o[1][-2000:] for o in outputs]
    assert "| actions-paper |" in outputs[0][0] and outputs[1][0] == ""  # process 0 alone summarises
    rows = _rows(one, "actions-paper")
    assert len(rows) == 40 and _rows(two, "actions-paper") == rows
    a, b = (json.loads((d / "summary.json").read_text()) for d in (one, two))
    assert b["machine"]["processes"] == 2
    for name in a["variants"]:
        assert {p: v["chunks"] for p, v in b["variants"][name].pop("planning").items()} == {"0": 2, "1": 1}
        assert a["variants"][name].pop("planning")["0"]["chunks"] == 3
    assert a["variants"] == b["variants"]
