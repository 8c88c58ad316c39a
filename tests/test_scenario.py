import math

import jax
import numpy as np
import pytest

import nao_plan
from nao_plan import Scenario


@pytest.fixture(scope="module")
def planner():
    return nao_plan.Planner(config=nao_plan.PlannerConfig(depth=2, capacity=8))


BASE = dict(robot=(-1.0, 0.0, 0.0), ball=(0.0, 0.0), target=(5.0, 0.0))


@pytest.mark.parametrize("change,match", [
    (dict(robot=(math.nan, 0.0, 0.0)), r"robot: must be finite"),
    (dict(ball=(0.0, math.inf)), r"ball: must be finite"),
    (dict(robot=(11.0, 0.0, 0.0)), r"robot: must lie on the field, \|x\| <= 10.5 m"),
    (dict(target=(0.0, 7.5)), r"target: must lie on the field"),
    (dict(target=(0.5, 0.0)), r"target: must be more than target_radius=1 m from the ball"),
    (dict(obstacles=((-1.0, 0.05, 0.2),)), r"obstacles\[0\]: the robot's start"),
    (dict(obstacles=((2.0, 0.0, -0.2),)), r"obstacles\[0\]: radius must be in \(0, 5\]"),
])
def test_bad_scenarios_are_refused_naming_the_field(planner, change, match):
    with pytest.raises(ValueError, match=match):
        planner.plan(Scenario(**{**BASE, **change}))


def test_wrong_arity_is_refused():
    with pytest.raises(ValueError, match="robot: must be 3 numbers"):
        Scenario(robot=(0.0, 0.0), ball=(1.0, 0.0), target=(3.0, 0.0))


def test_empty_batch_is_refused(planner):
    with pytest.raises(ValueError, match="empty"):
        planner.plan(nao_plan.ScenarioBatch(np.zeros((0, 3)), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 0, 3))))
    with pytest.raises(ValueError, match="non-empty list"):
        planner.plan([])


def test_batch_error_names_the_scenario(planner):
    batch = nao_plan.ScenarioBatch(np.zeros((3, 3)), np.array([[1, 0], [1, 0], [1, 0]]),
                                   np.array([[5, 0], [5, 0], [1.2, 0]]), np.zeros((3, 0, 3)))
    with pytest.raises(ValueError, match="scenario 2: target"):
        planner.plan(batch)


def test_field_is_configurable(planner):
    beyond_2011 = Scenario(robot=(12.75, 0.0, math.pi), ball=(12.0, 0.0), target=(9.0, 0.0))
    with pytest.raises(ValueError, match=r"robot: must lie on the field, \|x\| <= 10.5 m"):
        planner.plan(beyond_2011)
    wide = nao_plan.Planner(config=nao_plan.PlannerConfig(depth=2, capacity=8, field=nao_plan.Field(30.0, 20.0)))
    plan = wide.plan(beyond_2011)  # 2012's field: one straight walk puts the ball in the kick zone
    assert plan.status == "planned" and plan.actions == ("straight", "kick")


@pytest.mark.parametrize("value,field", [(0, "depth"), (25, "depth"), (0, "capacity"), (2.5, "depth")])
def test_bad_config_is_refused(value, field):
    with pytest.raises(ValueError, match=field):
        nao_plan.PlannerConfig(**{field: value})


def test_random_scenarios_are_reproducible_and_valid():
    a = nao_plan.random_scenarios(jax.random.key(3), 500)
    b = nao_plan.random_scenarios(jax.random.key(3), 500)
    c = nao_plan.random_scenarios(jax.random.key(4), 500)
    np.testing.assert_array_equal(a.robot, b.robot)
    assert not np.array_equal(a.robot, c.robot)
    nao_plan.scenario.validate(a, nao_plan.Field(), 1.0, 0.15)
    gap = np.hypot(*(a.robot[:, :2] - a.ball).T)
    assert gap.min() >= 0.5 - 1e-5 and gap.max() <= 5.0 + 1e-5


def test_an_obstacle_of_radius_zero_is_refused_not_taken_as_padding():
    with pytest.raises(ValueError, match=r"obstacles\[1\]: radius"):
        Scenario(robot=(0.0, 0.0, 0.0), ball=(1.0, 0.0), target=(5.0, 0.0),
                 obstacles=((2.0, 2.0, 0.3), (3.0, -2.0, 0.0)))


def test_hostile_arguments_are_refused_naming_the_field(planner):
    with pytest.raises(ValueError, match="robot: must be 3 numbers, not a string"):
        Scenario(robot="123", ball=(0.0, 0.0), target=(3.0, 0.0))
    with pytest.raises(ValueError, match="key: must be a JAX random key"):
        nao_plan.random_scenarios(0, 3)
    with pytest.raises(ValueError, match="tolerances.heading"):
        nao_plan.Tolerances(heading=True)
    with pytest.raises(ValueError, match="batch_size: must be an integer >= 1"):
        planner.warm_up(-3)
    with pytest.raises(ValueError, match="effects: must be an EffectModel or one of"):
        nao_plan.Planner("nope")
    with pytest.raises(ValueError, match="previous: must be None"):
        planner.plan(Scenario(**BASE), previous="moonwalk")
    # A numpy integer is an integer; a legacy key is a key.
    assert len(nao_plan.random_scenarios(jax.random.PRNGKey(1), np.int64(3))) == 3


def test_many_random_scenarios_are_drawn_a_chunk_at_a_time(monkeypatch):
    from nao_plan import scenario as scenario_module

    key = jax.random.key(4)
    monkeypatch.setattr(scenario_module, "RANDOM_CHUNK", 4)
    many = scenario_module.random_scenarios(key, 10)
    first = scenario_module.random_scenarios(jax.random.fold_in(key, 0), 4)
    last = scenario_module.random_scenarios(jax.random.fold_in(key, 2), 2)
    assert len(many) == 10
    np.testing.assert_array_equal(many.robot[:4], first.robot)
    np.testing.assert_array_equal(many.target[8:], last.target)
