"""The calibration measures the primitives in physics and hands the planner a table it can plan with."""

import math

import numpy as np
import pytest

import nao_plan
from nao_plan.envs.nao import calibrate, kick


@pytest.fixture(scope="module")
def calibrated():
    names = ("straight", "turn_left", "kick")
    jobs = calibrate.jobs(names, rollouts=3, seed=0)
    results = [calibrate.run(job) for job in jobs]
    by_name = {n: [r for j, r in zip(jobs, results) if j.name == n] for n in names}
    return calibrate.effect_model(names, by_name, {"source": "tests/test_calibrate.py"}), by_name


def test_jobs_are_reproducible_and_balls_lie_in_the_kick_zone():
    a, b = calibrate.jobs(("straight", "kick"), 20, seed=3), calibrate.jobs(("straight", "kick"), 20, seed=3)
    assert a == b and a != calibrate.jobs(("straight", "kick"), 20, seed=4)
    tol = nao_plan.Tolerances()
    for job in a:
        if job.name == "kick":
            assert tol.kick_near <= job.ball[0] <= tol.kick_far and abs(job.ball[1]) <= tol.kick_half_width


def test_walks_measure_their_commands(calibrated):
    effects, by_name = calibrated
    i, t = effects.index("straight"), effects.index("turn_left")
    assert effects.fall_rate[i] == 0 and effects.fall_rate[t] == 0
    # After a random predecessor (here turning or walking): the walk's rate limits carry some of it over.
    assert 0.35 <= effects.mean[i, 0] <= 0.7 and abs(effects.mean[i, 1]) < 0.15 and abs(effects.mean[i, 2]) < 0.3
    assert 0.7 <= effects.mean[t, 2] <= 1.2 and np.hypot(*effects.mean[t, :2]) < 0.2
    # The table's spread is its rollouts' spread; different lead-ins give different effects, as much as the
    # shipped calibration measured over 100 rollouts (straight: 0.08 m, heading changes 0.13-0.26 rad).
    deltas = np.array([r["delta"] for r in by_name["straight"]])
    np.testing.assert_allclose(effects.cov[i], np.cov(deltas.T), rtol=1e-9)
    spread = np.sqrt(np.diag(effects.cov[i]))
    assert 0.002 < spread[0] < 0.2 and spread[2] < 0.4, spread


def test_the_kick_sends_the_ball_along_the_heading(calibrated):
    effects, by_name = calibrated
    k = effects.index("kick")
    assert effects.fall_rate[k] == 0 and not any(r["missed"] for r in by_name["kick"])
    assert effects.kick[k, 0] >= 3.0 and abs(math.degrees(effects.kick[k, 1])) <= 10.0
    assert effects.duration[k] > kick.duration(kick.default_params())  # the approach comes first
    assert all(r["ball_at_rest"] for r in by_name["kick"])


def test_the_planner_plans_with_the_calibrated_table(calibrated, tmp_path):
    """A kick-ready robot and a target where the calibrated kick (not the analytic one) leaves the ball."""
    effects, _ = calibrated
    effects.save(tmp_path / "effects.json")
    loaded = nao_plan.EffectModel.load(tmp_path / "effects.json")
    k = loaded.index("kick")
    distance, offset = loaded.kick[k]
    ball = np.array([0.25, 0.0])
    rest = ball + distance * np.array([math.cos(offset), math.sin(offset)])
    planner = nao_plan.Planner(loaded, nao_plan.PlannerConfig(actions=None, depth=3))
    plan = planner.plan(nao_plan.Scenario(robot=(0.0, 0.0, 0.0), ball=tuple(ball), target=tuple(rest + [0.5, 0.0])))
    assert plan.status == "planned" and plan.actions == ("kick",)
    assert plan.duration == pytest.approx(loaded.duration[k])
    along = np.asarray(plan.steps[-1].ball) - ball  # caught on the kick's line where it passes the target
    assert abs(math.atan2(along[1], along[0]) - offset) < 1e-3


def test_the_calibrated_table_ships():
    effects = calibrate.default_effects()
    assert effects.names == nao_plan.ACTION_SETS["full"]
    assert "calibrate_effects.py" in dict(effects.provenance)["source"]
    k = effects.index("kick")
    assert effects.kick[k, 0] >= 3.0 and effects.fall_rate.max() <= 0.05
