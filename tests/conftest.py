import jax
import pytest

import nao_plan


@pytest.fixture(scope="session")
def paper_effects():
    return nao_plan.analytic_effects(nao_plan.ACTION_SETS["paper"])


def near_ball_scenarios(seed: int, n: int) -> nao_plan.ScenarioBatch:
    """Scenarios with the robot close to the ball, so that plans of a few actions exist."""
    return nao_plan.random_scenarios(jax.random.key(seed), n, robot_distance=(0.2, 2.5), target_distance=(1.5, 7.0))


def kick_ready(offset=0.25) -> nao_plan.Scenario:
    """The ball right in front of the robot, the target straight ahead: one kick scores."""
    return nao_plan.Scenario(robot=(0.0, 0.0, 0.0), ball=(offset, 0.0), target=(4.0, 0.0))
