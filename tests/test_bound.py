"""The bound is admissible: on sampled states it never exceeds the optimal number of actions the recursive reference
finds from there, for both action sets and both effect tables; and the disc it assumes holds every kick pose."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import nao_plan
from nao_plan import Reference, Tolerances, layered, propositions
from nao_plan.envs.nao.execute import EXECUTION_CONFIG
from conftest import near_kick_scenarios, planner

# (action set, effect table, tolerances, depth the reference searches to): the reference's tree grows as b^depth.
CASES = [("paper", "analytic", Tolerances(), 5), ("paper", "calibrated", Tolerances(), 5),
         ("paper_left", "analytic", Tolerances(), 5),
         ("full", "analytic", Tolerances(), 3), ("full", "calibrated", EXECUTION_CONFIG.tolerances, 3)]


def root_bounds(chosen: nao_plan.Planner, scenarios: nao_plan.ScenarioBatch) -> np.ndarray:
    """[B] the search's bound on the actions from each scenario's start (`layered.actions_to_go`)."""
    options = chosen.options

    def one(robot, ball, target):
        c, s = jnp.cos(robot[2]), jnp.sin(robot[2])
        props = propositions.evaluate(robot[0], robot[1], c, s, ball[0], ball[1], target[0], target[1],
                                      options.tolerances)
        _, ux, uy = propositions.ball_to_target(ball[0], ball[1], target[0], target[1])
        return layered.actions_to_go(chosen.model.rules.bound, options, robot[0], robot[1], c, s, ball[0], ball[1],
                                     ux, uy, *props)

    return np.asarray(jax.jit(jax.vmap(one))(jnp.asarray(scenarios.robot), jnp.asarray(scenarios.ball),
                                             jnp.asarray(scenarios.target)))


@pytest.mark.parametrize("actions,table,tolerances,depth", CASES, ids=[f"{a}-{t}" for a, t, _, _ in CASES])
def test_no_bound_exceeds_the_optimal_remaining_depth(actions, table, tolerances, depth):
    chosen = planner(table, actions=actions, tolerances=tolerances, depth=depth)
    scenarios = near_kick_scenarios(100 + len(actions) + len(table), 120, tolerances)
    bounds = root_bounds(chosen, scenarios)
    reference = Reference(chosen.effects, chosen.schema, tolerances, chosen.options.turn_towards)
    tight = solved = 0
    for i in range(len(scenarios)):
        want = reference.plan(scenarios[i], depth)
        if want.found:
            solved += 1
            assert bounds[i] <= want.depth, (i, bounds[i], want.actions)
            tight += bounds[i] == want.depth
        else:  # the bound may only say that no plan exists within the depth where there is none
            assert bounds[i] >= 1, i
    # Not vacuous: many states have plans, and on many of them the bound is exact, so that a bound even one action
    # too high somewhere near the kick poses (a heading tolerance too small, a disc too small) shows.
    assert solved >= 15 and tight >= 10, (solved, tight)


@pytest.mark.parametrize("tolerances", [Tolerances(), EXECUTION_CONFIG.tolerances,
                                        Tolerances(kick_near=0.05, kick_far=0.6, kick_half_width=0.3, heading=0.6)])
def test_every_kick_pose_lies_in_the_disc_of_the_bound(tolerances):
    """A kick pose: the ball anywhere in the kick zone, the heading within the tolerance of the kick line (here the
    +x axis from a ball at the origin). Sampled densely, corners included."""
    rng = np.random.default_rng(5)
    n = 200_000
    u = rng.uniform(tolerances.kick_near, tolerances.kick_far, n)
    v = rng.uniform(-tolerances.kick_half_width, tolerances.kick_half_width, n)
    phi = rng.uniform(-tolerances.heading, tolerances.heading, n)
    corners = np.array([(a, b, c) for a in (tolerances.kick_near, tolerances.kick_far)
                        for b in (-tolerances.kick_half_width, tolerances.kick_half_width)
                        for c in (-tolerances.heading, tolerances.heading)])
    u, v, phi = (np.concatenate([x, corners[:, k]]) for k, x in enumerate((u, v, phi)))
    robot = -np.stack([np.cos(phi) * u - np.sin(phi) * v, np.sin(phi) * u + np.cos(phi) * v], 1)
    gap = np.hypot(robot[:, 0] + tolerances.kick_centre, robot[:, 1])
    assert gap.max() <= tolerances.kick_disc + 1e-12
    # The disc is not much larger than it must be, and the rotation is what it must cover beyond the zone itself.
    half_depth = (tolerances.kick_far - tolerances.kick_near) / 2
    assert gap.max() > math.hypot(half_depth, tolerances.kick_half_width) + 0.5 * (
        tolerances.kick_disc - math.hypot(half_depth, tolerances.kick_half_width))


def test_a_state_in_the_kick_zone_needs_one_kick_and_the_bound_says_one():
    """Heading errors up to the tolerance, both ways: one kick scores (the target 2 m on), and the bound is 1."""
    chosen = planner("analytic", actions="full", depth=3)
    tol = chosen.config.tolerances
    error = np.linspace(-tol.heading + 0.01, tol.heading - 0.01, 9)
    heading = np.linspace(-3.0, 3.0, 9)
    ball = 0.25 * np.stack([np.cos(heading), np.sin(heading)], 1)
    target = ball + 2.0 * np.stack([np.cos(heading - error), np.sin(heading - error)], 1)
    scenarios = nao_plan.ScenarioBatch(np.column_stack([np.zeros((9, 2)), heading]), ball, target,
                                       np.zeros((9, 0, 3)))
    np.testing.assert_array_equal(root_bounds(chosen, scenarios), 1)
    assert all(chosen.plan(scenarios[i]).actions == ("kick",) for i in range(9))
