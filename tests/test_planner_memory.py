"""The planner's memory estimate (`Planner.memory_estimate`) against XLA's own account of a compiled search, the
refusal of a search that would not fit, before anything is allocated, and of a compile that would take the process
past the memory maps Linux allows it."""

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
    fn = planner_module._compiled("batch", planner.devices, pool, 6, planner.options)
    batch = as_batch([Scenario(robot=(0.0, 0.0, 0.0), ball=(0.25, 0.0), target=(4.0, 0.0))] * size)
    first = planner_module.Pass(single=False, slots=pool, scenarios=size, rows=size, capacity=32)
    compiled = fn.lower(*planner._arguments(batch, planner_module.NO_PREVIOUS, first)).compile()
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
    for step in small.passes(10):  # the defaults' passes fit, the probe's first
        small._check_memory(step)


def test_a_compile_past_the_memory_maps_linux_allows_is_refused_before_it_runs(monkeypatch):
    """Where compiling a pass would take the process past `vm.max_map_count` (where XLA's compile crashes it), every
    entry refuses by name before it compiles; a pass compiled already is not checked again (no cost per plan)."""
    planner = nao_plan.Planner("analytic", nao_plan.PlannerConfig(depth=4))
    scenarios = nao_plan.random_scenarios(jax.random.key(0), 10)
    planner.plan(scenarios[0])
    traced = []
    monkeypatch.setattr(planner_module, "memory_maps", lambda: (65000, 65530))
    monkeypatch.setattr(planner, "_plan_at", lambda *a, **k: traced.append(a))
    for call in (lambda: planner.plan_batch(scenarios), lambda: planner.warm_up(10),
                 lambda: planner.explore(scenarios[0])):
        with pytest.raises(RuntimeError, match=r"memory maps: this process holds 65000 of the 65530 Linux allows it "
                                               r"\(vm.max_map_count\) and compiling \d search\(es\) takes about"):
            call()
    assert not traced
    monkeypatch.undo()
    monkeypatch.setattr(planner_module, "memory_maps", lambda: (65000, 65530))
    assert planner.plan(scenarios[1]).status in ("planned", "no_plan", "truncated")  # its pass compiled already


_FILLED_MAPS = """
import ctypes, mmap
import nao_plan
from nao_plan.planner import MAPS_PER_SEARCH, memory_maps
planner = nao_plan.Planner("analytic", nao_plan.PlannerConfig(depth=4, pruning=nao_plan.Pruning(table_bound=False)))
libc = ctypes.CDLL(None, use_errno=True)
libc.mmap.restype = ctypes.c_void_p
libc.mmap.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_long]
libc.mprotect.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int]
held, limit = memory_maps()
pages = limit - held - MAPS_PER_SEARCH // 2  # leave half a search's maps free: read-only every other page
base = libc.mmap(None, pages * 4096, mmap.PROT_READ | mmap.PROT_WRITE, mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS, -1, 0)
for k in range(1, pages, 2):
    assert libc.mprotect(base + k * 4096, 4096, mmap.PROT_READ) == 0
assert memory_maps()[0] > limit - MAPS_PER_SEARCH, memory_maps()
try:
    planner.plan(nao_plan.Scenario(robot=(-1.0, 0.0, 0.0), ball=(0.0, 0.0), target=(4.0, 0.0)))
except RuntimeError as e:
    print(e)
"""


@pytest.mark.skipif(planner_module.memory_maps() is None, reason="no /proc: memory maps are Linux's")
def test_a_process_near_its_memory_maps_limit_gets_the_refusal_not_a_crash():
    """In a process of its own whose memory maps are filled by hand to half a search's short of the limit, a plan
    that would compile gets the refusal and the process ends normally (unchecked, XLA's compile crashes it)."""
    import subprocess
    import sys

    run = subprocess.run([sys.executable, "-c", _FILLED_MAPS], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "memory maps: this process holds" in run.stdout, run.stdout + run.stderr[-2000:]
