"""The kicked ball's goal test under the kick's direction spread (`propositions.goal_probability`)."""

import dataclasses
import math

import jax.numpy as jnp
import numpy as np
import pytest

import nao_plan
from nao_plan import propositions


@pytest.mark.parametrize("distance,offset,sd", [(3.0, 0.0, 0.15), (5.0, 0.1, 0.2), (2.0, -0.3, 0.1), (6.0, 0.0, 0.0)])
def test_goal_probability_is_the_share_of_sampled_kicks_that_pass_within_the_radius(distance, offset, sd):
    rng = np.random.default_rng(0)
    direction = offset + sd * rng.standard_normal(200_000)
    target = np.array([distance, 0.0])
    # Rays from the origin: the closest approach to the target is d |sin e| where the ray points towards it.
    passes = (np.cos(direction) > 0) & (distance * np.abs(np.sin(direction)) <= 1.0)
    got = float(propositions.goal_probability(0.0, 0.0, math.cos(offset), math.sin(offset), target[0], target[1],
                                              1.0, sd))
    assert got == pytest.approx(passes.mean(), abs=0.005)


def test_a_likely_miss_is_no_goal():
    """A kick whose mean path enters the target's radius but whose spread makes that unlikely does not reach
    BallTarg; with a lower level it does."""
    kicked = lambda level, sd: propositions.kicked_ball(
        jnp.float32(0.0), jnp.float32(0.0), jnp.float32(1.0), jnp.float32(0.0), jnp.float32(8.0), jnp.float32(6.0),
        jnp.float32(0.9), nao_plan.Tolerances(goal_probability=level), jnp.float32(sd))
    # At 6 m the target's half-angle is 0.17 rad; the mean path passes 0.9 m from its centre, inside the radius.
    assert np.allclose(kicked(0.5, 0.0), (6.0, 0.0), atol=1e-5)  # no spread: the mean path decides
    assert np.allclose(kicked(0.5, 0.2), (8.0, 0.0), atol=1e-5)  # P = 0.31: rolls on
    assert np.allclose(kicked(0.25, 0.2), (6.0, 0.0), atol=1e-5)
    with pytest.raises(ValueError, match="tolerances.goal_probability"):
        nao_plan.Tolerances(goal_probability=1.0)


def test_the_planner_kicks_only_where_its_spread_allows():
    """A kick along the heading with a direction spread of 0.09 rad (the calibrated kick's from standing before the
    robot aimed its kicks): a target whose edge the mean path passes (0.8 m off its centre, 4.6 m away: P = 0.69) is a
    goal at the default level and not at 0.8."""
    analytic = nao_plan.analytic_effects("full")
    kick_cov = analytic.kick_cov.copy()
    kick_cov[analytic.index("kick")] = np.diag([0.0, 0.09 ** 2])
    spread = dataclasses.replace(analytic, kick_cov=kick_cov)
    scenario = nao_plan.Scenario(robot=(-0.3, 0.0, 0.0), ball=(0.0, 0.0), target=(4.5, 0.8))
    at = lambda level: nao_plan.plan(scenario, spread, actions="full", depth=1,
                                     tolerances=dataclasses.replace(nao_plan.Tolerances(), goal_probability=level))
    assert at(0.5).actions == ("kick",)
    assert at(0.8).status == "no_plan"
