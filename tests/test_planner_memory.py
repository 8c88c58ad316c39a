"""The planner's memory estimate (`Planner.memory_estimate`) against XLA's own account of a compiled search, and the
refusal of a search that would not fit, before anything is allocated."""

import jax
import pytest

import nao_plan
from nao_plan import planner as planner_module
from nao_plan.scenario import Scenario, as_batch


def test_the_estimate_is_xlas_count_of_the_compiled_search():
    # One device, whatever this process has (a test before may have asked JAX for one per core): the arguments'
    # sharding and the compiled search's must name the same devices.
    planner = nao_plan.Planner("analytic", nao_plan.PlannerConfig(actions="full", depth=6, capacity=32, pool=32),
                               devices=jax.devices()[:1])
    size, pool = 8, 32
    fn = planner_module._compiled("batch", planner.devices, pool, 6, 32, planner.options)
    batch = as_batch([Scenario(robot=(0.0, 0.0, 0.0), ball=(0.25, 0.0), target=(4.0, 0.0))] * size)
    compiled = fn.lower(*planner._arguments(batch, planner_module.NO_PREVIOUS, single=False)).compile()
    xla = compiled.memory_analysis()
    measured = xla.temp_size_in_bytes + xla.argument_size_in_bytes + xla.output_size_in_bytes
    assert 0.8 < planner.memory_estimate(size * pool) / measured < 1.25


def test_a_search_too_big_for_the_memory_is_refused_before_it_runs(monkeypatch):
    monkeypatch.setattr(planner_module, "_device_memory", lambda device: 2 ** 26)  # a 64 MiB machine
    planner = nao_plan.Planner("analytic", nao_plan.PlannerConfig(actions="full", capacity=65536))
    scenarios = nao_plan.random_scenarios(jax.random.key(0), 10)
    traced = []
    monkeypatch.setattr(planner, "_plan_at", lambda *a, **k: traced.append(a))
    for call in (lambda: planner.plan_batch(scenarios), lambda: planner.plan(scenarios[0]),
                 lambda: planner.warm_up(10), lambda: planner.explore(scenarios[0])):
        with pytest.raises(ValueError, match=r"capacity: a search of .* needs about .* GiB; this host has 0.1 GiB"):
            call()
    assert not traced
    small = nao_plan.Planner("analytic", nao_plan.PlannerConfig(actions="paper"))
    small._check_memory(10, 32, second=False)  # the defaults fit
