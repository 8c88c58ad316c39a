import atexit
import functools
import gc
import os
import shutil
import tempfile

# The tests compile many searches and MJX rollouts and run each for a moment: XLA's CPU backend without its LLVM
# optimisations compiles them in half the time (the programs' answers are the same; the tests check those, the
# benchmarks in experiments/ measure speed with the default flags).  Set before JAX starts its backend.
if "--xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):  # xdist workers inherit it
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0").strip()
# glibc's own fatal messages (a heap found corrupt, say) to stderr, where the worker's log keeps them, not to the
# terminal: the native crashes this suite has met left no message.
os.environ.setdefault("LIBC_FATAL_STDERR_", "1")
# No persistent compilation cache shared by the workers: with one, a run of a fresh clone lost a worker to a
# segmentation fault inside JAX's write of a compiled executable to it (`compilation_cache.put_executable_and_time`,
# jax 0.10.2 on CPU) in a test that passes alone.
# The bound's tables too (`nao_plan.layered.cost_to_go.cache_dir`): built once per run, shared by the workers, and
# never read from a user's cache.
if "NAO_PLAN_CACHE" not in os.environ:
    os.environ["NAO_PLAN_CACHE"] = tempfile.mkdtemp(prefix="nao_plan_tests_tables_")
    atexit.register(shutil.rmtree, os.environ["NAO_PLAN_CACHE"], ignore_errors=True)

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import nao_plan  # noqa: E402
from nao_plan.planner import memory_maps  # noqa: E402


def pytest_configure(config):
    """One CPU device in every worker, whatever file it runs first (`nao-plan` asks JAX for a device per core where
    JAX has not started, so a worker's device count used to depend on the order of its files).  The tests of several
    devices run in processes of their own, which import this file's helpers: hence a hook, not an import's effect."""
    jax.config.update("jax_num_cpu_devices", 1)
    jax.devices()


@pytest.fixture(scope="module", autouse=True)
def _release_compiled_programs():
    """A test file's compiled programs freed when it ends, once the worker holds a third of the memory maps Linux
    allows a process (`vm.max_map_count`, 65 530 by default; always where /proc does not say).  XLA's CPU backend
    maps three regions for each kernel it compiles and unmaps them only with its program (`planner.MAPS_PER_SEARCH`);
    workers that kept every file's programs reached the limit late in CI runs, and their next compile aborted or
    crashed them inside `backend_compile_and_load`.  A worker that freed every file's programs held at most
    29 831 in a CI-like run (2026-12-21), so one file adds under 30 000 and a worker stays below about 52 000; below
    a third, later files reuse what earlier ones compiled."""
    yield
    maps = memory_maps()
    if maps is None or maps[0] > maps[1] // 3:
        _planner.cache_clear()
        jax.clear_caches()
        gc.collect()


@pytest.fixture(scope="session")
def paper_effects():
    return nao_plan.analytic_effects(nao_plan.ACTION_SETS["paper"])


def planner(table: str = "analytic", **config) -> nao_plan.Planner:
    """The planner of `PlannerConfig(**config)` with the `table` effects ('analytic' or 'calibrated'), one per
    configuration for the whole session: each compiles its searches once, and a compile costs seconds."""
    return _planner(table, tuple(sorted(config.items())))


@functools.cache
def _planner(table: str, config: tuple) -> nao_plan.Planner:
    names = {"calibrated": "nao", "analytic": "analytic"}
    if table not in names:
        raise ValueError(f"table: must be 'analytic' or 'calibrated' (got {table!r})")
    return nao_plan.Planner(names[table], nao_plan.PlannerConfig(**dict(config)))


ORACLE_DEPTH = 6  # the depth of the searches compared with the reference
BATCH = 64  # every batch test plans this many: one compiled shape per configuration


def exact_planner(schema="relaxed", actions="paper", table="analytic", **kw):
    """A planner whose capacity holds every node of the searches of the tests (depth `ORACLE_DEPTH` unless told),
    so that the reference comparisons are exact; one per configuration (see `planner`)."""
    return planner(table, schema=schema, actions=actions, depth=kw.pop("depth", ORACLE_DEPTH),
                   capacity=kw.pop("capacity", 4096), **kw)


def near_ball_scenarios(seed: int, n: int) -> nao_plan.ScenarioBatch:
    """Scenarios with the robot close to the ball, so that plans of a few actions exist."""
    return nao_plan.random_scenarios(jax.random.key(seed), n, robot_distance=(0.2, 2.5), target_distance=(1.5, 7.0))


def near_kick_scenarios(seed: int, n: int, tolerances: nao_plan.Tolerances = nao_plan.Tolerances()):
    """Robots around the kick poses: half of them with the ball in the kick zone or just outside it and the heading
    within 0.6 rad of the kick line, half within 1.5 m of the ball at any heading; plans of 1-3 actions are common,
    and the states where the bound is tight (heading errors near the tolerance, balls at the zone's edges) too."""
    rng = np.random.default_rng(seed)
    ball = rng.uniform([-3.0, -1.0], [3.0, 1.0], (n, 2))
    direction = rng.uniform(-np.pi, np.pi, n)
    # Targets from just beyond the target's radius (1 m): the edge where BallTarg decides everything.
    target = ball + rng.uniform(1.05, 5.0, (n, 1)) * np.stack([np.cos(direction), np.sin(direction)], 1)
    near = np.arange(n) < n // 2
    margin = 0.05
    u = np.where(near, rng.uniform(tolerances.kick_near - margin, tolerances.kick_far + margin, n),
                 rng.uniform(-0.5, 1.5, n))
    v = np.where(near, rng.uniform(-tolerances.kick_half_width - margin, tolerances.kick_half_width + margin, n),
                 rng.uniform(-0.8, 0.8, n))
    heading = direction + np.where(near, rng.uniform(-0.6, 0.6, n), rng.uniform(-np.pi, np.pi, n))
    c, s = np.cos(heading), np.sin(heading)
    robot = ball - np.stack([c * u - s * v, s * u + c * v], 1)  # the ball at (u, v) in the robot's frame
    return nao_plan.ScenarioBatch(np.column_stack([robot, heading]), ball, target, np.zeros((n, 0, 3)))


def kick_ready(offset=0.25) -> nao_plan.Scenario:
    """The ball right in front of the robot, the target straight ahead: one kick scores."""
    return nao_plan.Scenario(robot=(0.0, 0.0, 0.0), ball=(offset, 0.0), target=(4.0, 0.0))
