import json

import jax
import pytest

from nao_plan import cli, paper


def test_plan_json(capsys):
    assert cli.main(["plan", "--robot", "-2.05,0,0", "--ball", "0,0", "--target", "5,0", "--effects", "analytic",
                     "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "planned" and [s["action"] for s in out["steps"]] == ["straight"] * 3 + ["kick"]


def test_plan_table(capsys):
    assert cli.main(["plan", "--robot", "-2.05,0,0", "--ball", "0,0", "--target", "5,0", "--depth", "5",
                     "--effects", "analytic"]) == 0
    assert "| 4 | kick |" in capsys.readouterr().out
    # Capacity 2 truncates this answer; widened (the default) it is proven, and `none` reaches the planner as None.
    args = ["plan", "--robot", "6.29,5.23,1.76", "--ball", "5.24,5.78", "--target", "1.6,2.43", "--depth", "6",
            "--effects", "analytic", "--capacity", "2", "--json"]
    assert cli.main(args) == 0
    assert json.loads(capsys.readouterr().out)["status"] == "planned"
    assert cli.main(args + ["--widen-to", "none"]) == 0
    assert json.loads(capsys.readouterr().out)["status"] == "truncated"


def test_plan_with_the_calibrated_table(capsys):
    assert cli.main(["plan", "--robot", "-2.05,0,0", "--ball", "0,0", "--target", "5,0", "--effects", "nao",
                     "--actions", "full", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    actions = [s["action"] for s in out["steps"]]
    # The calibrated walk starts slower than the analytic 0.6 m a second (0.35 m from standing): more than the 3 s
    # of straight walking the analytic table needs; and the kick takes its approach's time.
    straight_seconds = sum(s["duration"] for s in out["steps"] if s["action"].startswith("straight"))
    assert out["status"] == "planned" and actions[-1] == "kick" and straight_seconds > 3.0
    assert out["duration"] > sum(s["duration"] for s in out["steps"][:-1]) + 2.0
    # The default table is the calibrated one; with the paper's turns read left-only it has no plan from here:
    # walking from standing veers right (0.10 rad), and only a full turn to the left could align the robot again.
    assert cli.main(["plan", "--robot", "-2.05,0,0", "--ball", "0,0", "--target", "5,0", "--actions", "paper_left",
                     "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["status"] == "no_plan"
    # Read two-way, the paper's set plans it, turning right where the geometry asks.
    assert cli.main(["plan", "--robot", "-2.05,0,0", "--ball", "0,0", "--target", "5,0", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["status"] == "planned"
    assert cli.main(["plan", "--robot", "-2,0,0", "--ball", "0,0", "--target", "5,0", "--effects", "nope.json"]) == 2


def test_bad_input_is_one_line_and_exit_2(capsys):
    assert cli.main(["plan", "--robot", "-2,0,0", "--ball", "0,0", "--target", "0.3,0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("nao-plan: error: target:")
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["plan", "--robot", "1,2", "--ball", "0,0", "--target", "3,0"])
    assert exit_info.value.code == 2
    assert cli.main(["plan", "--robot", "0,0,0", "--ball", "1,0", "--target", "3,0", "--depth", "99"]) == 2
    assert "depth: must be an integer in [1, 24]" in capsys.readouterr().err
    assert cli.main(["plan", "--robot", "0,0,0", "--ball", "1,0", "--target", "3,0", "--widen-to", "0"]) == 2
    assert "widen_to: must be an integer in [1, 65536] (got 0)" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # neither an integer nor 'none': argparse's own one line
        cli.main(["plan", "--robot", "0,0,0", "--ball", "1,0", "--target", "3,0", "--widen-to", "wide"])
    assert "--widen-to: must be an integer or 'none' (got 'wide')" in capsys.readouterr().err


def test_sweep_writes_a_summary(tmp_path, capsys):
    import pyarrow.parquet as pq

    out = tmp_path / "sweep"
    assert cli.main(["sweep", "--n", "40", "--seed", "1", "--out", str(out), "--depth", "6", "--pool", "8",
                     "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    base = summary["variants"]["base"]
    assert base["scenarios"] == 40 and sum(base["status"].values()) == 40
    assert summary["config"]["planner"]["pool"] == 8 and summary["config"]["scenarios"]["seed"] == 1
    rows = pq.read_table(out / "chunks" / "base" / "chunk_000000.parquet").to_pylist()
    assert sum(base["depth_histogram"]) == sum(r["found"] for r in rows) == base["status"]["planned"] + sum(
        1 for r in rows if r["status"] == "truncated" and r["found"])
    assert (out / "sweep.png").stat().st_size > 0 and "| base |" in (out / "summary.md").read_text()


def test_paper_plans_executes_and_reports(tmp_path, capsys):
    """`nao-plan paper --physics table`: the plans of every reading, the `paper` set's plans run in physics with the
    monitor, Table II with the executed positions beside the planned and the paper's, Fig. 8 and 9, and the report."""
    assert cli.main(["paper", "--out", str(tmp_path), "--physics", "table", "--quiet"]) == 0
    table = (tmp_path / "table2.md").read_text()
    plans = json.loads((tmp_path / "plans.json").read_text())
    readings = (*paper.READINGS, "paper_analytic")
    assert set(plans) == {f"{e}/{a}" for e in paper.SCENARIOS for a in readings}
    assert plans["experience_1/full"]["status"] == "planned"
    # The paper's six actions, read two-way, plan both of its experiences within its depth of 10; with the analytic
    # table (the paper's speeds) experience 1 in the paper's six actions.
    assert all(plans[f"{e}/paper"]["found"] and len(plans[f"{e}/paper"]["steps"]) <= 10 for e in paper.SCENARIOS)
    assert len(plans["experience_1/paper_analytic"]["steps"]) == len(paper.TABLE_II)
    # Each plan's positions, as the planner predicted them, are what the tables show.
    for name, plan in plans.items():
        for i, step in enumerate(plan["steps"][:-1], 2):
            x, y, _ = step["pose"]
            assert f"| {i} | {plan['steps'][i - 1]['action']} | {x:.3f} | {y:.3f} |" in table, (name, i)
    assert "| 1 | -1.72624 | -1.11048 |" in table  # beside the paper's own Table II
    assert len(list(tmp_path.glob("fig8_*.png"))) == len(paper.SCENARIOS) * len(readings)
    runs = json.loads((tmp_path / "executions.json").read_text())
    assert set(runs) == {f"{e}/table" for e in paper.SCENARIOS}
    report = (tmp_path / "report.md").read_text()
    for name, run in runs.items():
        experience = name.split("/")[0]
        assert run["outcome"] in ("scored", "missed", "fell", "no_plan", "gave_up")
        assert (tmp_path / f"fig9_{experience}_table.png").stat().st_size > 0
        # The executed steps begin with the first plan's first step, at the robot's start, at time 0.
        first = run["steps"][0]
        assert first["time"] == 0 and first["action"] == plans[f"{experience}/paper"]["steps"][0]["action"]
        assert max(abs(a - b) for a, b in zip(first["planned"], paper.SCENARIOS[experience].robot)) < 1e-5
        assert f"{run['ball_nearest_to_target_m']:.2f} m of the target" in report
    assert "## Why the results differ from the paper's" in report and "| the paper |" in report
    assert "the paper's x, y (m) |" in report  # Table II's column beside experience 1's executed steps
    # Without OpenGL, one line says there is no video (the report says it too); with it, a GIF of each run.
    assert list(tmp_path.glob("fig9_*.gif")) or "nao-plan: no video" in capsys.readouterr().err


def test_executed_steps_follow_the_replans():
    """`paper.executed_steps`: a run's steps in order, each plan's up to the re-plan that cut it, with the pose the
    plan had and the torso's pose at each step's start."""
    import numpy as np

    from nao_plan.planner import Plan, Step

    def plan(start, actions):
        steps, pose = [], start
        for a in actions:
            pose = (pose[0] + 0.5, pose[1], pose[2])
            steps.append(Step(a, 1.0, pose, (0.0, 0.0), {}))
        return Plan("planned", True, tuple(actions), (1.0,) * len(actions), tuple(steps), start, len(actions), 3.0,
                    1.0, 0, 0)

    time = np.arange(1, 301) * 0.02
    base = np.stack([time * 0.4, 0 * time, 0 * time], axis=1)
    first, second = plan((0.0, 0.0, 0.0), ["straight", "straight", "kick"]), plan((0.8, 0.0, 0.0), ["straight", "kick"])
    run = type("Run", (), {"time": time, "base": base, "plans": (first, second), "replan_times": (2.0,)})
    rows = paper.executed_steps(run)
    assert [(r.plan, r.action, r.time) for r in rows] == [(0, "straight", 0.0), (0, "straight", 1.0),
                                                          (1, "straight", 2.0), (1, "kick", 3.0)]
    assert rows[1].planned == (0.5, 0.0, 0.0) and abs(rows[1].executed[0] - 0.4) < 1e-9
    assert rows[2].planned == (0.8, 0.0, 0.0) and abs(rows[3].executed[0] - 1.2) < 1e-9


@pytest.mark.slow
def test_paper_with_the_physics_built_search(tmp_path):
    """The whole job (`--physics all`): the physics-built search's plans of both experiences beside the table's,
    each executed in physics."""
    assert cli.main(["paper", "--out", str(tmp_path), "--quiet"]) == 0
    plans = json.loads((tmp_path / "plans.json").read_text())
    runs = json.loads((tmp_path / "executions.json").read_text())
    assert all(plans[f"{e}/physics"]["found"] for e in paper.SCENARIOS)
    assert set(runs) == {f"{e}/{m}" for e in paper.SCENARIOS for m in ("table", "physics")}
    assert "physics-built search" in (tmp_path / "report.md").read_text()


def test_plan_in_physics(capsys):
    """`--model physics`: the plan rolled out in MuJoCo's C engine (depth and capacity of tests/test_physics_search.py,
    so that its compiled layer is shared), and a physics setting that cannot be refused in one line."""
    args = ["plan", "--robot", "-0.75,0,0", "--ball", "0,0", "--target", "4.5,0", "--model", "physics", "--depth", "2",
            "--capacity", "8", "--json"]
    assert cli.main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert [s["action"] for s in out["steps"]] == ["straight", "kick"] and out["steps"][-1]["propositions"]["BallTarg"]
    assert 0.25 < out["steps"][0]["pose"][0] + 0.75 < 0.5  # a second's walk from standing in physics
    assert cli.main(args + ["--pool", "4"]) == 2
    assert "pool: must be 0 (none shared), None or >= capacity (8)" in capsys.readouterr().err
    assert cli.main(args + ["--widen-to", "32"]) == 2
    assert "widen_to: must be None or <= capacity (8) for the physics planner" in capsys.readouterr().err


def test_execute_runs_the_plan_in_physics_and_render_draws_it_again(tmp_path, capsys):
    """`nao-plan execute`: the plan, the outcome, the re-plans, a trajectory a renderer can replay and a plot;
    `nao-plan render` of that trajectory writes an animated GIF, or says in one line that there is no OpenGL."""
    out = tmp_path / "run"
    assert cli.main(["execute", "--robot", "-1.0,-0.3,0.4", "--ball", "0,0", "--target", "4.5,0", "--out",
                     str(out)]) == 0
    printed = capsys.readouterr().out
    assert "outcome: scored, kicked to the target" in printed and "re-plans: 0" in printed
    record = json.loads((out / "trajectory.json").read_text())
    assert record["outcome"] == "scored" and record["plans"][0]["steps"][-1]["action"] == "kick"
    ticks = len(record["time_s"])
    assert ticks == len(record["torso"]) == len(record["ball"]) == len(record["qpos"]) and ticks > 100
    assert (out / "execution.png").stat().st_size > 0
    gif = tmp_path / "run.gif"
    code = cli.main(["render", str(out / "trajectory.json"), "--out", str(gif)])
    assert (code == 0 and gif.exists()) or (
        code == 1 and "nao-plan: no video: MuJoCo's off-screen renderer" in capsys.readouterr().err)
    (tmp_path / "bad.json").write_text("{}")
    assert cli.main(["render", str(tmp_path / "bad.json")]) == 2
    assert "not a trajectory of `nao-plan execute`" in capsys.readouterr().err


def test_videos_draw_many_runs_in_one_child_while_the_caller_goes_on(tmp_path):
    """`Videos`: a bad run is refused as it is handed over; the GIFs of the good ones are written, in order, once
    `written` is asked, or it says in one line that there is no OpenGL (the GL backend chosen as `nao-plan` does)."""
    import numpy as np

    cli._headless_rendering()

    from nao_plan.envs.nao import model
    from nao_plan.envs.nao.render import NoRenderer, Videos

    standing = np.tile(model.load_model().qpos0, (12, 1))
    walked = standing.copy()
    walked[:, 0] += np.linspace(0.0, 0.3, 12)  # the torso moves 0.3 m along x
    with Videos() as videos:
        with pytest.raises(ValueError, match=r"qpos: must be \[T, \d+\] with T >= 1"):
            videos.draw(tmp_path / "bad.gif", standing[:, :3])
        videos.draw(tmp_path / "standing.gif", standing)
        videos.draw(tmp_path / "walked.gif", walked)
        try:
            written = videos.written()
        except NoRenderer as err:
            print("no OpenGL here:", err)
            assert "MuJoCo's off-screen renderer" in str(err) and not list(tmp_path.glob("*.gif"))
        else:
            assert written == [tmp_path / "standing.gif", tmp_path / "walked.gif"]
            assert all(p.stat().st_size > 0 for p in written) and not (tmp_path / "bad.gif").exists()
            assert written[0].read_bytes() != written[1].read_bytes()


def test_calibrate_refuses_too_few_rollouts_before_any_physics(capsys):
    assert cli.main(["calibrate", "--rollouts", "1", "--out", "unused.json"]) == 2
    assert "rollouts: must be an integer in [2, 256]" in capsys.readouterr().err
    assert cli.main(["calibrate", "--rollouts", "100000", "--out", "unused.json"]) == 2
    assert "rollouts: must be an integer in [2, 256]" in capsys.readouterr().err


@pytest.mark.slow
def test_calibrate_writes_a_table_the_planner_reads(tmp_path, capsys):
    """`nao-plan calibrate` of the one-way paper set, 8 rollouts a pair (about a minute on a 2-core CPU): a table that
    `--effects` plans with."""
    table = tmp_path / "effects.json"
    assert cli.main(["calibrate", "--actions", "paper_left", "--rollouts", "8", "--out", str(table)]) == 0
    assert f"wrote {table}" in capsys.readouterr().out
    assert cli.main(["plan", "--robot", "-0.5,0,0", "--ball", "0,0", "--target", "4,0", "--effects", str(table),
                     "--actions", "paper_left", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["status"] == "planned"


def test_a_seed_out_of_range_is_one_line(capsys):
    with pytest.raises(SystemExit):
        cli.main(["sweep", "--n", "3", "--seed", str(2 ** 70)])
    assert "--seed: must be an integer in [0, 2**32 - 1]" in capsys.readouterr().err


def test_baseline_runs_the_planner_and_the_reactive_behaviour_on_the_same_scenarios(tmp_path, capsys):
    assert cli.main(["baseline", "--n", "2", "--seed", "5", "--out", str(tmp_path), "--quiet"]) == 0
    record = json.loads((tmp_path / "baseline.json").read_text())
    assert set(record["runs"]) == {"planner", "reactive"} and all(len(r) == 2 for r in record["runs"].values())
    for name, runs in record["runs"].items():
        summary = record["summaries"][name]
        assert sum(summary["outcomes"].values()) == 2
        assert summary["success_rate"] == sum(r["outcome"] == "scored" for r in runs) / 2
    printed = capsys.readouterr().out
    assert "| planner |" in printed and "| reactive |" in printed and (tmp_path / "baseline.md").exists()
    assert cli.main(["baseline", "--n", "0", "--out", str(tmp_path)]) == 2
    assert "--n: must be >= 1" in capsys.readouterr().err


def test_a_sweep_that_would_not_fit_in_memory_is_refused_first(tmp_path, capsys):
    assert cli.main(["sweep", "--n", "100000000000", "--out", str(tmp_path / "s")]) == 2
    assert "scenarios.n (--n): 100000000000 scenarios and a chunk of 65536 plans need about" in \
        capsys.readouterr().err
    assert not (tmp_path / "s").exists()  # refused before anything was made


@pytest.mark.parametrize("command", ["execute", "baseline"])
def test_the_help_of_commands_that_execute_gives_executions_defaults(command, capsys):
    from nao_plan.envs.nao.execute import EXECUTION_CONFIG

    with pytest.raises(SystemExit):
        cli.main([command, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert f"(default: {EXECUTION_CONFIG.actions}, as execute plans)" in text
    assert f"(default: {EXECUTION_CONFIG.capacity} with the table model, as execute plans" in text
    assert f"(default {EXECUTION_CONFIG.depth} with the table model, as execute plans" in text


def test_commands_that_execute_plan_to_executions_depth_unless_told():
    from nao_plan.envs.nao.execute import EXECUTION_CONFIG

    given = cli.parser().parse_args(["baseline"])
    assert cli._planner(given, EXECUTION_CONFIG).config.depth == EXECUTION_CONFIG.depth
    told = cli.parser().parse_args(["baseline", "--depth", "9"])
    assert cli._planner(told, EXECUTION_CONFIG).config.depth == 9
    plan = ["plan", "--robot", "0,0,0", "--ball", "1,0", "--target", "4,0"]
    assert cli.parser().parse_args(plan).depth == cli.PlannerConfig.depth  # the others: the planner's


def test_issue_13_cases_stay_fixed(tmp_path, capsys):
    """The hostile-input issue's cases: --chunk 0 refused; a plan not found has no success probability in JSON and
    no depth in the sweep's rows; explore searches one scenario."""
    import pyarrow.parquet as pq

    import nao_plan

    assert cli.main(["sweep", "--n", "4", "--chunk", "0", "--out", str(tmp_path / "c")]) == 2
    assert "chunk: must be an integer in [1," in capsys.readouterr().err
    # Depth 1: no plan from 3 m.
    assert cli.main(["plan", "--robot", "-3,0,0", "--ball", "0,0", "--target", "4,0", "--depth", "1", "--effects",
                     "analytic", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "no_plan" and out["success_probability"] is None and out["duration"] is None
    assert cli.main(["sweep", "--n", "8", "--depth", "1", "--effects", "analytic", "--out", str(tmp_path / "s"),
                     "--quiet"]) == 0
    rows = pq.read_table(tmp_path / "s" / "chunks" / "base" / "chunk_000000.parquet").to_pylist()
    assert rows and all(r["depth"] is None and r["duration"] is None for r in rows if r["status"] == "no_plan")
    planner = nao_plan.Planner("analytic")
    with pytest.raises(ValueError, match="scenario: explore searches one scenario"):
        planner.explore(nao_plan.random_scenarios(jax.random.key(0), 2))
