"""The calibration measures the primitives after each predecessor in physics and hands the planner a table it can
plan with, whose chains of primitives end where the C engine's do."""

import math

import numpy as np
import pytest

import nao_plan
from nao_plan.effects import STANDING, named_table
from nao_plan.envs.nao import c_engine, calibrate, kick, motion, rollouts

NAMES = ("straight", "turn_left", "kick")


@pytest.fixture(scope="module")
def calibrated():
    jobs = calibrate.jobs(NAMES, rollouts=4, seed=0)
    engine = rollouts.CEngine(threads=2)
    results = calibrate.run(list(jobs), engine)
    engine.close()
    return calibrate.effect_model(NAMES, jobs, results, {"source": "tests/test_calibrate.py"}), jobs, results


def test_jobs_are_reproducible_cover_every_pair_and_balls_lie_in_the_kick_zone():
    a, b = calibrate.jobs(NAMES, 4, seed=3), calibrate.jobs(NAMES, 4, seed=3)
    assert a == b and a != calibrate.jobs(NAMES, 4, seed=4)
    pairs = {(j.name, j.previous) for j in a}
    assert pairs == {(n, p) for n in NAMES for p in ("straight", "turn_left", STANDING)}
    tol = nao_plan.Tolerances()
    for job in a:
        if job.previous == STANDING:  # the primitive starts at once
            assert job.lead_ticks == 0 and job.lead_in == ""
        if job.name == "kick":
            assert tol.kick_near <= job.ball[0] <= tol.kick_far and abs(job.ball[1]) <= tol.kick_half_width
            assert abs(job.aim) <= tol.heading  # the target anywhere a plan may kick towards
        else:
            assert job.aim == 0


def test_walks_measure_their_commands_and_carry_their_predecessor_over(calibrated):
    effects, jobs, results = calibrated
    s, t, standing = effects.index("straight"), effects.index("turn_left"), effects.row(STANDING)
    assert effects.fall_rate[s] == 0 and effects.fall_rate[t] == 0
    after = effects.after.mean
    # From standing the walk accelerates; after a straight it walks on at speed (the shipped calibration: 0.35 m
    # against 0.58 m per second).
    assert 0.25 <= after[standing, s, 0] < after[s, s, 0] - 0.1 and after[s, s, 0] <= 0.75
    assert 0.6 <= after[standing, t, 2] and after[t, t, 2] <= 1.3 and np.hypot(*after[t, t, :2]) < 0.2
    # The marginal table pools the predecessors' rollouts; each pair's mean is its own rollouts'.
    pair = np.array([r["delta"] for j, r in zip(jobs, results) if j.name == "straight" and j.previous == "turn_left"])
    np.testing.assert_allclose(after[t, s], pair.mean(0), rtol=1e-9)
    every = np.array([r["delta"] for j, r in zip(jobs, results) if j.name == "straight"])
    np.testing.assert_allclose(effects.mean[s], every.mean(0), rtol=1e-9)
    np.testing.assert_allclose(effects.cov[s], np.cov(every.T), rtol=1e-9)
    # A kick ends standing: after a kick, as after standing.
    np.testing.assert_array_equal(after[effects.index("kick")], after[standing])


def test_the_kick_sends_the_ball_along_the_line_to_its_target(calibrated):
    """The robot aims during its approach: the ball's direction from the line to the target it aimed at is small and
    spreads little (the shipped calibration: within 0.03 rad, sd 0.04-0.06 rad), whatever the aim."""
    effects, jobs, results = calibrated
    assert effects.kick_aim == "target"
    k = effects.index("kick")
    kicks = [(j, r) for j, r in zip(jobs, results) if j.name == "kick"]
    assert effects.fall_rate[k] == 0 and sum(r["missed"] for _, r in kicks) <= 3
    assert effects.kick[k, 0] >= 3.0 and abs(effects.kick[k, 1]) <= 0.1
    assert all(abs(r["kick"][1]) <= 0.2 for _, r in kicks if not r["missed"])
    assert max(abs(j.aim) for j, r in kicks if not r["missed"]) > 0.1  # kicks that turned to their aims among them
    shortest = kick.duration(kick.default_params())
    assert effects.after.duration[:, k].min() > shortest  # the approach comes first
    assert all(r["ball_at_rest"] for _, r in kicks if not r["missed"])


def test_the_planner_plans_with_the_calibrated_table(calibrated, tmp_path):
    """A kick-ready robot and a target where the calibrated kick (not the analytic one) leaves the ball."""
    effects, _, _ = calibrated
    effects.save(tmp_path / "effects.json")
    loaded = nao_plan.EffectModel.load(tmp_path / "effects.json")
    k = loaded.index("kick")
    distance, offset = loaded.after.kick[loaded.row(None), k]  # the first action follows standing
    ball, line = np.array([0.25, 0.0]), 0.2  # the target 0.2 rad off the heading: the robot aims at it
    target = ball + (distance + 0.5) * np.array([math.cos(line), math.sin(line)])
    planner = nao_plan.Planner(loaded, nao_plan.PlannerConfig(actions=None, depth=3))
    plan = planner.plan(nao_plan.Scenario(robot=(0.0, 0.0, 0.0), ball=tuple(ball), target=tuple(target)))
    assert plan.status == "planned" and plan.actions == ("kick",)
    assert plan.duration == pytest.approx(loaded.after.duration[loaded.row(None), k])
    along = np.asarray(plan.steps[-1].ball) - ball  # caught on the kick's line where it passes the target
    assert abs(math.atan2(along[1], along[0]) - (line + offset)) < 1e-3
    # The robot ends in the frame facing along the line, moved by the kick's displacement.
    dx, dy, dtheta = loaded.after.mean[loaded.row(None), k]
    expected = (dx * math.cos(line) - dy * math.sin(line), dx * math.sin(line) + dy * math.cos(line), line + dtheta)
    np.testing.assert_allclose(plan.steps[-1].pose, expected, atol=1e-4)


def test_the_calibrated_table_ships_with_its_sequels():
    effects = named_table("nao")
    assert effects.names == nao_plan.ACTION_SETS["full"]
    assert "calibrate_effects.py" in dict(effects.provenance)["source"]
    assert effects.after is not None
    k = effects.index("kick")
    assert effects.kick[k, 0] >= 3.0 and effects.fall_rate.max() <= 0.05


def _compose(effects, names):
    """The pose after the primitives `names` from the origin, by the table's sequels and by its marginal means."""
    by_pair, marginal = np.zeros(3), np.zeros(3)
    previous = None
    for name in names:
        a = effects.index(name)
        for pose, delta in ((by_pair, effects.after.mean[effects.row(previous), a]), (marginal, effects.mean[a])):
            c, s = math.cos(pose[2]), math.sin(pose[2])
            pose += [c * delta[0] - s * delta[1], s * delta[0] + c * delta[1], delta[2]]
        previous = name
    return by_pair, marginal


@pytest.mark.parametrize("chain", [("straight",) * 4, ("straight", "curve_left_1.0", "straight", "turn_right"),
                                   ("turn_left", "straight", "straight", "curve_right_0.5", "straight")])
def test_a_chain_of_primitives_ends_where_the_c_engine_ends_it(chain):
    """From standing, the chain composed from the shipped table's pairs ends within its calibrated spread of the C
    engine's run (one C-engine run; the spread summed along the chain), nearer than the marginal means predict."""
    effects = named_table("nao")
    actions = np.concatenate([np.repeat(motion.primitive_action(n)[None], round(nao_plan.PRIMITIVES[n].duration /
                                                                                  0.02), 0) for n in chain])
    trajectory, _ = c_engine.run_actions(actions, ball=(5.0, 5.0))
    assert not math.isfinite(trajectory.fell_at)
    end = trajectory.base[-1]
    by_pair, marginal = _compose(effects, chain)
    previous, spread = None, np.zeros(3)
    for name in chain:
        spread += np.diag(effects.after.cov[effects.row(previous), effects.index(name)])
        previous = name
    sd = np.sqrt(spread)
    error = np.abs(end - by_pair)
    assert error[0] <= 3 * sd[0] + 0.05 and error[1] <= 3 * sd[1] + 0.05 and error[2] <= 3 * sd[2] + 0.05, (
        end, by_pair, sd)
    assert np.hypot(*(end[:2] - by_pair[:2])) < np.hypot(*(end[:2] - marginal[:2])), (end, by_pair, marginal)
