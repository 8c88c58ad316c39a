"""The planner as a library call: validated input in, a plain typed plan out.

`Planner` binds a configuration and an effect table, checks both eagerly and
compiles the vectorised search once per batch shape.  `plan` is a shortcut that
keeps one `Planner` per configuration.  For your own `jit`/`vmap`, use
`nao_plan.search` directly.
"""

from __future__ import annotations

import collections
import concurrent.futures
import dataclasses
import functools
import math
import os
import time
from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from nao_plan import schema as schema_lib
from nao_plan import layered
from nao_plan.checks import finite_number
from nao_plan.effects import CURVE_RADII, EffectModel, action_set, effect_table, table_for, turns_towards, vary
from nao_plan.propositions import NAMES as PROPOSITIONS
from nao_plan.propositions import Tolerances
from nao_plan.scenario import Field, Scenario, ScenarioBatch, as_batch, validate

MAX_CAPACITY = 1 << 16
WIDENING = 4  # each search again of a truncated answer keeps this many times the nodes of the last (`widen_to`)
# Scenarios per call of the passes after a batch's first (the shared pool's cuts, the truncated answers widened) at
# least, always as many padded: one compiled shape, which `warm_up` compiles, rather than one per power of two of
# however many there are.  More where a first pass's call holds the slots of more (`Planner.chunk_size`): a GPU's
# call costs its launches whatever its size (calls of 64 made a GPU's second pass 20-50x slower, 2026-12-21).
SECOND_PASS_CHUNK = 64
# Those calls hold this share of a first-pass call's node slots: they mostly search few scenarios, and a call pays
# for its slots whatever it holds.
ROOM_SHARE = 1 / 4
# `PlannerConfig.chunk`'s default by platform: on a CPU 1 024 (a batch of 10 000 then spreads over two cores'
# devices); elsewhere 65 536, where an H100 planned a sweep 12x faster than in calls of 1 024 (17 400 against
# 211 000 scenarios/s, 2026-12-21/22, the README's "Sweeps").
CPU_CHUNK, ACCELERATOR_CHUNK = 1024, 1 << 16
# `PlannerConfig.probe`'s and `.pool`'s defaults by platform, measured against each other in one process on the
# same random scenarios (paper set, the `nao` table; `experiments/probe.py`, `results/probe/`, 2026-12-25).  On a
# CPU a probe of 16 and 64 slots: the probe's limits leave the pass after it fewer and smaller trees, so that more
# of its layers fit the quarter of the pool that `layered.search` expands alone; 2.31x the scenarios/s of no probe
# and 128 slots at 100 000 on this project's 2-core CPU, 2.05-2.45x at 10 000, 1.59-1.84x at 1 000, 1.23-1.27x at
# 100 (two runs), the full set 1.22-1.23x at 10 000 and 1.37-1.59x at 1 000 (64 slots without the probe
# 0.88-1.41x; the probe with 128 1.14-1.75x).  A one-off sweep pays for the probe's compile: 100 000 end to end in
# 50.5 s against 48.3.  On a GPU no probe and 128 slots: a layer's time there follows its slots and launches, not
# its nodes, and the probe's pass and the smaller pool's cuts cost more than they save (one H200: the probe with 64
# slots 0.65-0.84x, with 128 0.72-0.78x, at 10 000 to 1 000 000).  128 slots hold every random scenario of the
# paper set in one pass (1.30x the batches of 32 on an H100, 1.40x on an H200, 2026-12-22; `docs/measurements.md`,
# "Planner on a GPU").
CPU_PROBE, CPU_POOL, ACCELERATOR_POOL = 16, 64, 128
NO_PREVIOUS = layered.NO_ACTION  # `previous` of a robot that stands as its plan starts
# Bytes of XLA's temporary buffers per node slot of a compiled search: a slot's own, each action's child, each layer
# of the tree.  Fitted to `Compiled.memory_analysis()` of the batch search on this project's CPU (jax 0.10.2; 6-16
# actions, depth 5-20, 2 048 slots: within 1.5 % of each); `tests/test_planner_memory.py` checks them against it.
SLOT_BYTES, CHILD_BYTES, LAYER_BYTES = 180, 35, 35
MEMORY_SHARE = 0.8  # the share of a device's memory (a CPU's: the host's, which its devices share) a search may take
# Memory maps a compile of a search takes on a CPU: XLA's CPU backend maps three regions for each kernel it compiles
# and unmaps them only with the program, about 1 300 a search (2 677 for a planner of depth 6 warmed up for a batch,
# both its passes; this project's CPU, jax 0.10.2, 2026-12-21); a compile past Linux's `vm.max_map_count` crashes
# the process.
MAPS_PER_SEARCH = 1_500


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    depth: int = 10  # most actions in a plan (the paper: 10 actions of 1 s)
    capacity: int = 256  # nodes kept per layer and scenario; see `nao_plan.layered`
    # Every scenario of a batch is first searched keeping this many nodes a layer (those of the smallest bounds: a
    # beam), and only what that leaves truncated is searched with `capacity`, no plan longer than the one the beam
    # found: its proven answers are final (half of the paper set's random scenarios, most of them `no_plan`), and
    # the length of its plan keeps every node whose bound admits only longer plans out of the searches after it.
    # 0, or a probe at or above the capacity: none.  None: by the devices' platform, `CPU_PROBE` (16) on a CPU and
    # none on an accelerator (where it made batches 0.72-0.84x as fast).  Its program is one more to compile (a CPU's
    # warm-up for four batch sizes 70 s against 45, 2026-12-25).  A single plan never probes.
    probe: int | None = None
    # Node slots per layer and scenario in the pool that the scenarios of a batch share: each uses what it needs,
    # up to `capacity`.  A scenario whose answer the shared pool may have cut is searched again with room for its
    # whole capacity, so a proven answer's length and time are those of `capacity` alone; where the capacity alone
    # truncates, the pool's dropping of nodes that cannot lead to a shorter or faster plan can leave a later layer
    # room for a better answer (then proven: 1-4 of 10 000 random scenarios with 64 slots, none with 32 or 128,
    # `experiments/benchmark_pools.py`, 2026-12-22).  0, or a pool at or above the capacity: none shared, that room
    # for all in one pass, as a single scenario always has (it shares with nobody, and one pass keeps its latency
    # predictable).  None: by the devices' platform, `CPU_POOL` (64) on a CPU, `ACCELERATOR_POOL` (128) elsewhere.
    pool: int | None = None
    # A scenario whose answer the capacity truncated is searched again with `WIDENING` times the capacity, and again
    # wider, up to this many nodes a layer, until its answer is proven (`planned` or `no_plan`); what is still
    # truncated at this capacity is returned so.  None, or a capacity at or above it: no widening, an answer of
    # `capacity` alone (a single plan's time then bounded by one search of that capacity).  16 384: 99.7 % of random
    # scenarios proven with the full set, from 59.9 % at 256; the paper set 100 %, from 95.5 % (the nao table,
    # 2026-12-22, this project's CPU; `experiments/widening.py`, `docs/measurements.md`, "Proven answers").
    widen_to: int | None = 16384
    actions: str | tuple[str, ...] | None = "paper"  # an action set, primitive names, or None: the whole table
    # The actions' curves of these radii instead (m, each in `effects.CURVE_RADII`), and each walk held `quantum`
    # times as long (`effects.vary`): a sweep over the primitives themselves.  None: the actions as named.
    curve_radii: tuple[float, ...] | None = None
    quantum: float | None = None
    schema: str | schema_lib.Schema = "relaxed"
    tolerances: Tolerances = Tolerances()
    field: Field = Field()
    pruning: layered.Pruning = layered.Pruning()  # the search's bounds and duplicate pruning (`nao_plan.Pruning`)
    # Scenarios per device and compiled call when planning a batch; a batch of fewer runs on one device.  None:
    # `CPU_CHUNK` or `ACCELERATOR_CHUNK` by the devices' platform (a GPU's call costs its launches whatever its size,
    # a CPU's grows with it), halved until a call fits the device's memory.
    chunk: int | None = None

    def __post_init__(self):
        def integer(name, lo, hi):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and lo <= v <= hi):
                raise ValueError(f"{name}: must be an integer in [{lo}, {hi}] (got {v!r})")

        for name, cls in (("tolerances", Tolerances), ("field", Field), ("pruning", layered.Pruning)):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{name}: must be a {cls.__name__} (got {type(getattr(self, name)).__name__})")
        integer("depth", 1, layered.MAX_DEPTH)
        integer("capacity", 1, MAX_CAPACITY)
        if self.probe is not None:
            integer("probe", 0, MAX_CAPACITY)
        if self.chunk is not None:
            integer("chunk", 1, 1 << 20)
        if self.pool is not None:
            integer("pool", 0, MAX_CAPACITY)
        if self.widen_to is not None:
            integer("widen_to", 1, MAX_CAPACITY)
        if self.actions is not None:
            names = action_set(self.actions)  # raises on an unknown action set
            if not isinstance(self.actions, str):
                object.__setattr__(self, "actions", names)
        self._check_variation()
        schema_lib.get(self.schema)

    def _check_variation(self) -> None:
        number = lambda v: isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and (
            math.isfinite(v))
        if self.curve_radii is not None:
            radii = tuple(self.curve_radii) if isinstance(self.curve_radii, (list, tuple)) else ()
            lo, hi = CURVE_RADII
            if not (radii and all(number(r) and lo <= r <= hi for r in radii) and len(set(radii)) == len(radii)):
                raise ValueError(f"curve_radii: must be None or distinct radii in [{lo:g}, {hi:g}] m "
                                 f"(got {self.curve_radii!r})")
            object.__setattr__(self, "curve_radii", tuple(float(r) for r in radii))
        if self.quantum is not None:
            if not (number(self.quantum) and self.quantum > 0):
                raise ValueError(f"quantum: must be None or a factor > 0 of every walk's time (got {self.quantum!r})")
            object.__setattr__(self, "quantum", float(self.quantum))
        varied = [k for k in ("curve_radii", "quantum") if getattr(self, k) is not None]
        if varied and self.actions is None:
            raise ValueError(f"{varied[0]}: varies an action set (actions), not the whole table (actions is None)")
        self.action_names()  # raises, naming the field, on primitives the variation cannot vary or make

    def action_names(self) -> tuple[str, ...] | None:
        """The primitives planned with: the action set, varied by `curve_radii` and `quantum` (None: the table's)."""
        if self.actions is None:
            return None
        return vary(action_set(self.actions), self.curve_radii, self.quantum)


@dataclasses.dataclass(frozen=True)
class Step:
    action: str
    duration: float  # s
    pose: tuple[float, float, float]  # predicted pose after the action
    ball: tuple[float, float]  # predicted ball after the action
    propositions: dict  # HaBall, BallDir, BallTarg after the action
    # A kick's foot where the plan names it, 'left' or 'right' (the physics search's: the foot its rollout kicked
    # with, which a replay must use to come out the same); None: the robot kicks with the foot on the ball's side.
    foot: str | None = None


@dataclasses.dataclass(frozen=True)
class Plan:
    """The plan of one scenario."""

    status: str  # 'planned', 'no_plan' or 'truncated' (capacity dropped nodes that might have mattered)
    found: bool  # a plan is given (a truncated search may still have found one, maybe not the best)
    actions: tuple[str, ...]
    durations: tuple[float, ...]
    steps: tuple[Step, ...]
    start: tuple[float, float, float]
    depth: int  # actions in the plan; for no plan, the deepest layer searched
    duration: float  # s; inf for no plan
    success_probability: float  # product of (1 - fall rate) over the plan's primitives
    nodes_expanded: int
    nodes_generated: int
    falls: int = 0  # rollouts of the search whose robot fell (the physics-built search; the table model has none)

    def describe(self) -> str:
        """The status, the actions and the nodes, and for a plan found its `table`."""
        head = f"status: {self.status}"
        if self.found:
            head += f", {self.depth} actions, {self.duration:.2f} s: " + " -> ".join(self.actions)
        else:
            head += f" (searched {self.depth} layers)"
        return head + f"\nnodes expanded: {self.nodes_expanded}, generated: {self.nodes_generated}\n" + (
            self.table() if self.found else "")

    def table(self) -> str:
        """The plan as the paper's Table II: the pose and time before each action; the propositions after it."""
        lines = ["| # | action | x (m) | y (m) | theta (rad) | t (s) | HaBall after | BallDir after | BallTarg after |",
                 "|---|---|---|---|---|---|---|---|---|"]
        x, y, th = self.start
        elapsed = 0.0
        for i, step in enumerate(self.steps, 1):
            p = step.propositions
            lines.append(f"| {i} | {step.action} | {x:.3f} | {y:.3f} | {th:.3f} | {elapsed:.2f} | "
                         f"{p['HaBall']:d} | {p['BallDir']:d} | {p['BallTarg']:d} |")
            (x, y, th), elapsed = step.pose, elapsed + step.duration
        lines.append(f"| end | | {x:.3f} | {y:.3f} | {th:.3f} | {elapsed:.2f} | | | |")
        return "\n".join(lines)


@dataclasses.dataclass(frozen=True, eq=False)
class PlanBatch:
    """Plans of B scenarios as arrays with a leading batch axis (numpy, on the host)."""

    PLANNED, NO_PLAN, TRUNCATED = 0, 1, 2
    STATUS_NAMES = ("planned", "no_plan", "truncated")
    FOOT_NAMES = (None, "left", "right")  # `Step.foot`: unnamed (a walk, or a kick with the ball's side), named

    action_names: tuple[str, ...]
    start: np.ndarray  # [B, 3]
    status: np.ndarray  # [B] int8, one of PLANNED, NO_PLAN, TRUNCATED
    found: np.ndarray  # [B] bool: a plan is returned (truncated ones may have one)
    depth: np.ndarray  # [B] int32
    duration: np.ndarray  # [B] s, inf without a plan
    actions: np.ndarray  # [B, D] int32, -1 past the plan
    poses: np.ndarray  # [B, D+1, 3]; index 0 is the start
    ball: np.ndarray  # [B, D+1, 2]
    props: np.ndarray  # [B, D+1, P] bool
    elapsed: np.ndarray  # [B, D+1]
    success_probability: np.ndarray  # [B]
    nodes_expanded: np.ndarray  # [B]
    nodes_generated: np.ndarray  # [B]
    falls: np.ndarray  # [B] rollouts whose robot fell (the physics-built search; zero for the table model)
    feet: np.ndarray  # [B, D] int8: each step's kick foot as the plan names it, an index into FOOT_NAMES

    @property
    def solved(self) -> np.ndarray:
        return self.found

    @staticmethod
    def bytes_per_plan(depth: int, props: int = 3) -> int:
        """The bytes of one scenario's row of a batch of plans of `depth` (its arrays as `Planner` fills them)."""
        return (3 * 4 + 1 + 1 + 4 + 4 + depth * 4 + (depth + 1) * (3 * 4 + 2 * 4 + props + 4) + 4 + 4 + 4 + 4
                + depth)

    def __len__(self) -> int:
        return len(self.status)

    def __getitem__(self, i: int) -> Plan:
        n = int(self.depth[i]) if self.found[i] else 0
        # Each row read as Python numbers in one call (`tolist`): element by element it was the largest part of the
        # host's time for a single plan.  The durations are the float32 differences, as the arrays hold them.
        acts = tuple(self.action_names[a] for a in self.actions[i, :n].tolist())
        durations = tuple(np.diff(self.elapsed[i, :n + 1]).tolist())
        poses, balls = self.poses[i, 1:n + 1].tolist(), self.ball[i, 1:n + 1].tolist()
        props, feet = self.props[i, 1:n + 1].tolist(), self.feet[i, :n].tolist()
        steps = tuple(Step(acts[k], durations[k], tuple(poses[k]), tuple(balls[k]), dict(zip(PROPOSITIONS, props[k])),
                           self.FOOT_NAMES[feet[k]]) for k in range(n))
        return Plan(status=self.STATUS_NAMES[self.status[i]], found=bool(self.found[i]), actions=acts,
                    durations=durations, steps=steps, start=tuple(self.start[i].tolist()),
                    depth=int(self.depth[i]),
                    duration=float(self.duration[i]), success_probability=float(self.success_probability[i]),
                    nodes_expanded=int(self.nodes_expanded[i]), nodes_generated=int(self.nodes_generated[i]),
                    falls=int(self.falls[i]))

    @staticmethod
    def _array_fields() -> list[str]:
        return [f.name for f in dataclasses.fields(PlanBatch) if f.name != "action_names"]

    @staticmethod
    def concatenate(parts: list["PlanBatch"]) -> "PlanBatch":
        if len(parts) == 1:
            return parts[0]
        return PlanBatch(parts[0].action_names,
                         **{f: np.concatenate([getattr(p, f) for p in parts]) for f in PlanBatch._array_fields()})

    def take(self, rows) -> "PlanBatch":
        """The plans of `rows` (indices, in order)."""
        return PlanBatch(self.action_names, **{f: getattr(self, f)[rows] for f in self._array_fields()})

    def replace_rows(self, rows: np.ndarray, other: "PlanBatch") -> "PlanBatch":
        """This batch with `rows` taken from `other` (one row of `other` per index, in order)."""
        fields = {}
        for f in self._array_fields():
            mine = getattr(self, f).copy()
            mine[rows] = getattr(other, f)
            fields[f] = mine
        return PlanBatch(self.action_names, **fields)


@dataclasses.dataclass(frozen=True)
class Pass:
    """One pass of a search over a batch: its compiled program (`single`: the one-scenario program; else the
    batch's), that program's node slots per scenario and scenarios per device and call, how many of those are the
    batch's (`rows`; the rest padding, solved at the start, which takes no room), the capacity each is searched
    with (an argument of the program, not its shape), and which scenarios it searches: the first pass every one,
    a pass of `pool_cuts` those whose answer the pass before it may have had cut by its shared pool, any other
    those still truncated.  A `probe` pass (`PlannerConfig.probe`) proves a plan only where nothing it dropped
    could have tied it: the tie-break is then among every plan as good, as in a search that drops nothing."""

    single: bool
    slots: int
    scenarios: int
    rows: int
    capacity: int
    pool_cuts: bool = False
    probe: bool = False


class Planner:
    """A configuration and an effect table, checked once; compiled searches cached per batch size."""

    def __init__(self, effects: EffectModel | str | None = None, config: PlannerConfig = PlannerConfig(),
                 devices: Sequence[jax.Device] | None = None):
        """`effects`: an effect table, or a named one ('nao', the default, or 'analytic'; `effects.TABLES`).
        `devices`: where a batch's chunks run, one chunk on each at a time (default: JAX's local devices; on a CPU
        that is one device unless JAX was asked for more, see `use_cpu_cores`)."""
        if not isinstance(config, PlannerConfig):
            raise ValueError(f"config: must be a PlannerConfig (got {type(config).__name__})")
        self.effects = table_for(effects, config.action_names())
        self.config = config
        self.schema = schema_lib.get(config.schema)
        self.options = search_options(config)
        # Raises on a schema without a row for one of the table's kinds.
        tabulated = config.tolerances if config.pruning.table_bound else None  # None: no cost-to-go table
        self.model = layered.make_model(self.effects, self.schema, tabulated, turn_towards=self.options.turn_towards)
        log_survival = log_survival_rates(self.effects)
        self.devices = tuple(devices) if devices is not None else tuple(jax.local_devices())
        if not self.devices:
            raise ValueError("devices: must hold at least one device (got none)")
        self.probe, shared = probe_and_pool(config, self.devices[0].platform)
        # Slots per scenario of the first pass (the shared pool, else room for the capacity) and, last, room for the
        # capacity (the least the passes after it give a scenario).
        self.pools = (shared, config.capacity) if shared else (config.capacity,)
        # Each capacity a scenario may be searched with, in order: the probe's, the configured, the widened ones.
        self.capacities = (self.probe,) * (self.probe > 0) + widening(config.capacity, config.widen_to)
        # A batch's call runs one chunk on each device (the searches of different chunks share nothing, so each
        # device searches its own in its own pool): a single compiled program for all of them.
        mesh = Mesh(np.array(self.devices), ("chunk",))
        self._spread = NamedSharding(mesh, P("chunk"))
        self._arrays = (self.model, log_survival)
        self._arrays_everywhere = jax.device_put(self._arrays, NamedSharding(mesh, P()))
        self.chunk = config.chunk if config.chunk is not None else default_chunk(
            self.devices[0].platform, _device_memory(self.devices[0]),
            lambda chunk: self.memory_estimate(chunk * self.pools[0]))
        # The passes after a batch's first (the pool's cuts with room for the capacity, then the truncated answers
        # wider) share one program: as many scenarios a call as the second pass holds, with room for the widest
        # capacity's search in one call.
        self._room_slots = max(self.pools[-1], -(-self.capacities[-1] // self.chunk_size(1, second=True)))
        static = (config.depth, self.options)
        self._batched = {slots: _compiled("batch", self.devices, slots, *static)
                         for slots in (self.pools[0], self._room_slots)}
        self._probing = _compiled("probe", self.devices, self.probe, *static) if self.probe else None
        # A single scenario runs on the first device alone, a program for each capacity (its pool).
        self._singles = {c: _compiled("single", self.devices[:1], c, *static) for c in self.capacities
                         if c >= config.capacity}
        self._tree = _compiled("tree", self.devices[:1], config.capacity, *static)
        self._checked_shapes: set[tuple] = set()  # (tree, single, slots, scenarios a call) of the passes that passed

    def warm_up(self, *batch_sizes: int) -> None:
        """Compile every pass for batches of each of `batch_sizes` (none given: a single plan), so that no later call
        of those sizes stops to compile (the wider passes otherwise compile the first time a scenario needs them).
        On an accelerator the programs compile side by side, each in a thread of its own (XLA's compiler lets go of
        Python): two passes' on an H100's host in 15.3 s against 20.5 s one after the other; on this project's
        2-core CPU, where XLA's compiles already share the cores, one after the other (threads: 38.7 s against
        35.9 s, 2026-12-22)."""
        for size in batch_sizes:
            if not (isinstance(size, (int, np.integer)) and not isinstance(size, bool) and size >= 1):
                raise ValueError(f"batch_size: must be an integer >= 1 (got {size!r})")
        probe = as_batch(Scenario(robot=(0.0, 0.0, 0.0), ball=(0.25, 0.0), target=(4.0, 0.0)))
        steps = {}
        for size in batch_sizes or (1,):
            self._check_passes(size)
            steps |= {(p.probe, p.single, p.slots, p.scenarios): p for p in self.passes(size)}
        run = lambda step: jax.block_until_ready(self._program(step)(*self._arguments(
            probe.pad_to(self._devices(step) * step.scenarios), NO_PREVIOUS, step)))
        side_by_side = self.devices[0].platform != "cpu"
        with concurrent.futures.ThreadPoolExecutor(len(steps) if side_by_side else 1) as threads:
            list(threads.map(run, steps.values()))  # raises what a compile raised

    def check(self, scenarios) -> ScenarioBatch:
        batch = as_batch(scenarios)
        tol = self.config.tolerances
        validate(batch, self.config.field, tol.target_radius, tol.robot_radius)
        return batch

    def previous_index(self, previous: str | None) -> int:
        """The action index of `previous`, the primitive the robot is doing as the plan starts (None: standing)."""
        if previous is None:
            return NO_PREVIOUS
        if previous not in self.effects.names:
            raise ValueError(f"previous: must be None (standing) or one of {self.effects.names} (got {previous!r})")
        return self.effects.index(previous)

    @staticmethod
    def problems(batch: ScenarioBatch, previous: int = NO_PREVIOUS) -> layered.Problem:
        # Host arrays: the compiled call copies them to its device itself, where a jnp array each is a dispatch
        # of its own (a third of a single plan's time outside the search).
        f32 = lambda v: np.asarray(v, np.float32)
        return layered.Problem(robot=f32(batch.robot), ball=f32(batch.ball), target=f32(batch.target),
                               obstacles=f32(batch.obstacles), previous=np.full(len(batch.robot), previous, np.int32))

    def passes(self, batch_size: int) -> tuple[Pass, ...]:
        """The passes of a batch of `batch_size`, in order: the first over every scenario; for a batch with a
        shared pool, its cuts again with room for the capacity; then, for each wider capacity (`widen_to`), the
        answers still truncated.  A batch is cut into chunks of a power of two (at most `chunk`, so that few shapes
        compile), one on each device per call.  The chunk's size does not depend on how many devices there are
        (only, by default, on their platform), so neither does any answer: a chunk is searched by the same program
        with the same neighbours in its pool on one device or many (among plans of equal time the search keeps the
        first in the pool's order, and that order's arithmetic is the program's).  A batch of fewer than `chunk`
        scenarios therefore runs on one device.  A single scenario shares no pool: one scenario on the first
        device, a program for each capacity."""
        capacity = self.config.capacity
        if batch_size == 1:  # no probe: a second call would cost one plan more than the nodes it saves
            return tuple(Pass(True, c, 1, 1, c) for c in self.capacities if c >= capacity)
        size = self.chunk_size(batch_size)
        room, slots = self.chunk_size(batch_size, second=True), self._room_slots
        # The probe's pool holds its whole capacity: it cuts nothing.  Its calls take the first pass's scenarios
        # (calls of as many slots as the first pass's were 8 % slower on this CPU and no faster on an H100).  A batch
        # of one call probes too (1.59-1.84x at 1 000 on this CPU, `CPU_PROBE`).
        probe = tuple(Pass(False, c, size, size, c, probe=True) for c in self.capacities if c < capacity)
        # A wider capacity's scenarios a call: as many as the call's slots hold whole, the rest of it padding.
        again = [Pass(False, slots, room, min(room, room * slots // c), c, pool_cuts=c == capacity)
                 for c in self.capacities if c >= capacity]
        return probe + (Pass(False, self.pools[0], size, size, capacity),) + tuple(
            again if len(self.pools) > 1 else again[1:])

    def chunk_size(self, batch_size: int, second: bool = False) -> int:
        """The scenarios a device searches per call in a batch of `batch_size` (of the passes after the first:
        `second`, as many as fill `ROOM_SHARE` of a first-pass call's node slots with room for the capacity, a
        power of two, at least `SECOND_PASS_CHUNK`, whatever the batch: one compiled shape)."""
        if not second:
            return min(self.chunk, 1 << (batch_size - 1).bit_length())
        filling = max(1, int(self.chunk * self.pools[0] * ROOM_SHARE) // self.pools[-1])
        return min(self.chunk, max(SECOND_PASS_CHUNK, 1 << (filling.bit_length() - 1)))

    def memory_estimate(self, slots: int) -> int:
        """Bytes a compiled search of `slots` node slots in all (scenarios times slots per scenario) needs."""
        per_slot = SLOT_BYTES + CHILD_BYTES * self.effects.num_actions + LAYER_BYTES * (self.config.depth + 1)
        return slots * per_slot + sum(np.asarray(a).nbytes for a in jax.tree.leaves(self._arrays))

    def _devices(self, step: Pass) -> int:
        return 1 if step.single else len(self.devices)

    def _program(self, step: Pass) -> Callable:
        if step.probe:
            return self._probing
        return self._singles[step.slots] if step.single else self._batched[step.slots]

    def _check_passes(self, batch_size: int, tree: bool = False) -> None:
        """Refuse, before anything is compiled or allocated, the passes of a batch of `batch_size` (with `tree`:
        the explored tree of one scenario) where a search would not fit the devices' memory, or where compiling
        them would take a CPU's process past the memory maps Linux allows it.  Once per shape of a pass: both
        depend on the shape alone, and a plan's call then pays for neither."""
        capacity = self.config.capacity
        passes = (Pass(True, capacity, 1, 1, capacity),) if tree else self.passes(batch_size)
        shapes = {(tree, p.single, p.slots, p.scenarios * self._devices(p)): p for p in passes}
        new = {shape: p for shape, p in shapes.items() if shape not in self._checked_shapes}
        if not new:
            return
        for step in new.values():
            self._check_memory(step)
        if self.devices[0].platform == "cpu":
            maps = memory_maps()
            if maps is not None and maps[0] + MAPS_PER_SEARCH * len(new) > maps[1]:
                raise RuntimeError(
                    f"memory maps: this process holds {maps[0]} of the {maps[1]} Linux allows it (vm.max_map_count) "
                    f"and compiling {len(new)} search(es) takes about {MAPS_PER_SEARCH * len(new)} more, past which "
                    f"the process would crash: drop planners no longer used (their compiled searches go with them), "
                    f"call jax.clear_caches(), or raise vm.max_map_count")
        self._checked_shapes |= new.keys()

    def _check_memory(self, step: Pass) -> None:
        """Refuse, before anything is allocated, a pass whose search would not fit the devices' memory."""
        devices = self._devices(step)
        need = self.memory_estimate(step.scenarios * step.slots)
        cpu = self.devices[0].platform == "cpu"
        have = _device_memory(self.devices[0])
        if have is None:
            return
        total = need * devices if cpu else need  # a CPU's devices share the host's memory
        if total > MEMORY_SHARE * have:
            raise ValueError(
                f"capacity: a search of {step.scenarios * devices} scenarios at a time with {step.slots} node slots "
                f"each needs about {total / 2 ** 30:.1f} GiB; {'this host' if cpu else 'the device'} has "
                f"{have / 2 ** 30:.1f} GiB (a search may take {MEMORY_SHARE:.0%}): lower capacity "
                f"({self.config.capacity}), widen_to ({self.config.widen_to}), pool ({self.pools[0]}), chunk "
                f"({self.chunk}) or depth ({self.config.depth})")

    def _arguments(self, batch: ScenarioBatch, previous: int, step: Pass, limit: np.ndarray | None = None,
                   limit_seconds: np.ndarray | None = None) -> tuple:
        """The program's arguments for `batch`; `limit` [B]: each scenario's most actions (None: the depth);
        `limit_seconds` [B]: the most time a plan of that many actions may take (None: any, inf)."""
        capacity = np.int32(step.capacity)
        problems = dataclasses.replace(self.problems(batch, previous), limit=np.asarray(
            np.full(len(batch), self.config.depth) if limit is None else limit, np.int32), limit_seconds=np.asarray(
            np.full(len(batch), np.inf) if limit_seconds is None else limit_seconds, np.float32))
        if step.single:
            return self._arrays, problems, capacity
        return self._arrays_everywhere, jax.device_put(problems, self._spread), capacity

    def _plan_at(self, batch: ScenarioBatch, previous: int, step: Pass, progress, limit: np.ndarray,
                 limit_seconds: np.ndarray) -> tuple[PlanBatch, np.ndarray]:
        """One pass over `batch`, in calls, each scenario's plan at most `limit` [B] actions long, and one of that
        many no slower than `limit_seconds` [B] (inf: any): the plans, and [B] whether the pool may have cut each
        answer.  `progress(n)` gets the answers of each call that no later pass searches again.  The next call is
        launched before the last one's answers are read, so that the devices do not wait for the host."""
        fn, devices = self._program(step), self._devices(step)
        per_call = step.rows * devices
        last = step.capacity == self.capacities[-1]
        parts, cut, running = [], [], collections.deque()

        def finish():
            part, real, result = running.popleft()
            out, pool_cut = fn.read(result) if step.single else jax.device_get(result)
            of_part = lambda v: np.asarray(v) if real is None else np.asarray(v)[real]  # the part's rows (None: all)
            arrays = {k: of_part(v) for k, v in out.items()}
            plans = PlanBatch(self.effects.names, start=part.robot, falls=np.zeros(len(part), np.int32),
                              feet=np.zeros(arrays["actions"].shape, np.int8), **arrays)
            parts.append(plans)
            cut.append(of_part(pool_cut))
            if progress is not None:
                progress(int((~cut[-1] & ((plans.status != PlanBatch.TRUNCATED) | last)).sum()))

        for start in range(0, len(batch), per_call):
            part = batch.slice(start, start + per_call)
            if step.rows == step.scenarios and len(part) == per_call:
                # A call of the part's own rows in order (one plan, say) takes the part itself: no padding, no copy.
                running.append((part, None, fn(*self._arguments(part, previous, step, limit[start:start + per_call],
                                                                limit_seconds[start:start + per_call]))))
            else:
                # Device d's scenarios of the call: the part's rows d * rows ... (d + 1) * rows - 1, then padding
                # (the index len(part): a scenario solved at the start).
                index = np.arange(devices)[:, None] * step.rows + np.arange(step.scenarios)[None, :]
                index = np.where((np.arange(step.scenarios)[None, :] < step.rows) & (index < len(part)), index,
                                 len(part)).reshape(-1)
                call = part.pad_to(len(part) + 1).take(index)
                call_limit = np.append(limit[start:start + per_call], self.config.depth)[index]
                call_seconds = np.append(limit_seconds[start:start + per_call], np.inf)[index]
                running.append((part, np.flatnonzero(index < len(part)),
                                fn(*self._arguments(call, previous, step, call_limit, call_seconds))))
            if len(running) > 1:
                finish()
        while running:
            finish()
        return PlanBatch.concatenate(parts), np.concatenate(cut)

    def plan_batch(self, scenarios, progress: Callable[[int], None] | None = None,
                   previous: str | None = None, time_budget: float | None = None) -> PlanBatch:
        """Plan every scenario; `progress(n)` is called as the answers of n more scenarios are settled; `previous`:
        the primitive every robot is doing as its plan starts (None: standing), whose sequel the first step is
        where the effect table has `Sequels`.  A scenario searched again (`PlannerConfig.pool`, `widen_to`) has
        the answer of its last search, its nodes counted there.

        `time_budget` (s; None: none): the first pass always runs, and a pass after it (the capacity's after a
        probe, the pool's cuts, each wider capacity) only if the time since the call began plus that pass's estimate
        (the last pass's time scaled by the node slots the two search, `_pass_work`) is within it; what the skipped
        passes would have searched keeps its answer so far, `truncated` unless proven. For a control loop: an answer
        within about the budget, the programs compiled (`warm_up`). The answers then depend on the machine's speed,
        not on the inputs alone."""
        if time_budget is not None:
            finite_number("time_budget", time_budget, allow_minimum=True)
        began = time.perf_counter()
        index = self.previous_index(previous)
        batch = self.check(scenarios)
        passes = self.passes(len(batch))
        self._check_passes(len(batch))
        settled = 0

        def settle(n: int) -> None:
            nonlocal settled
            settled += n
            if progress is not None:
                progress(n)

        plans, cut = self._plan_at(batch, index, passes[0], settle, np.full(len(batch), self.config.depth),
                                   np.full(len(batch), np.inf))
        last = (passes[0], len(batch), time.perf_counter() - began)  # the pass, its scenarios, its seconds
        cut_rows = np.flatnonzero(cut)
        for step in passes[1:]:
            # The pool's cuts with room for the capacity (where the pass before shared a pool); else what is still
            # truncated, each time wider.
            again = cut_rows if step.pool_cuts else np.flatnonzero(plans.status == PlanBatch.TRUNCATED)
            if not again.size and not step.pool_cuts:  # nothing truncated: no wider pass has anything to search
                break
            cut_rows = again[:0]
            if again.size:
                if time_budget is not None and time.perf_counter() - began + last[2] * self._pass_work(
                        step, again.size) / self._pass_work(*last[:2]) > time_budget:
                    break
                pass_began = time.perf_counter()
                # A plan found so far bounds the search's length and, at that length, its time: only a shorter or
                # as long and faster one is new.
                limit = np.where(plans.found[again], plans.depth[again], self.config.depth)
                limit_seconds = np.where(plans.found[again], plans.duration[again], np.inf)
                wider, cut = self._plan_at(batch.take(again), index, step, settle, limit, limit_seconds)
                # A search that found nothing keeps the plan found before (truncated, as that search must have been:
                # the plan's nodes are within its limit).
                better = wider.found | ~plans.found[again]
                plans = plans.replace_rows(again[better], wider.take(np.flatnonzero(better)))
                cut_rows = again[cut]
                last = (step, again.size, time.perf_counter() - pass_began)
        if progress is not None and settled < len(batch):  # what the passes the budget skipped would have settled
            progress(len(batch) - settled)
        return plans

    def plan(self, scenario, previous: str | None = None, time_budget: float | None = None):
        """A `Plan` for a `Scenario`; a `PlanBatch` for a batch or a list of them (`previous`, `time_budget`: see
        `plan_batch`)."""
        if isinstance(scenario, Scenario):
            return self.plan_batch(scenario, previous=previous, time_budget=time_budget)[0]
        return self.plan_batch(scenario, previous=previous, time_budget=time_budget)

    def _pass_work(self, step: Pass, scenarios: int) -> int:
        """The node slots a pass over `scenarios` scenarios searches, its calls' padding included: what its time
        follows (a layer costs its slots, occupied or not)."""
        return -(-scenarios // (step.rows * self._devices(step))) * step.scenarios * self._devices(step) * step.slots

    def explore(self, scenario: Scenario, previous: str | None = None) -> layered.SearchResult:
        """The whole search of one scenario at the configured capacity (not widened), explored tree included (for
        plots and inspection)."""
        index = self.previous_index(previous)
        batch = self.check(scenario)
        if len(batch) != 1:  # the tree of one search; a batch's would answer for its first scenario only
            raise ValueError(f"scenario: explore searches one scenario (got a batch of {len(batch)})")
        self._check_passes(1, tree=True)
        result = jax.device_get(self._tree(self.model, self.problems(batch, index), pool=self.config.capacity))
        # The tree is the pool of a batch of one; the answers lose their batch axis.
        answers = jax.tree.map(lambda x: x[0], dataclasses.replace(result, tree=None))
        return dataclasses.replace(answers, tree=result.tree)


def probe_and_pool(config: PlannerConfig, platform: str) -> tuple[int, int]:
    """The probe's nodes a layer and the shared pool's slots a scenario of `config` on `platform` ('cpu', 'gpu', ...),
    a field left None by the platform's default (`CPU_PROBE`, `CPU_POOL`, `ACCELERATOR_POOL`); 0: no probe, no pool
    shared (either at or above the capacity is none)."""
    cpu = platform == "cpu"
    probe = config.probe if config.probe is not None else CPU_PROBE if cpu else 0
    pool = config.pool if config.pool is not None else CPU_POOL if cpu else ACCELERATOR_POOL
    return (probe if probe < config.capacity else 0), (pool if pool < config.capacity else 0)


def widening(capacity: int, widen_to: int | None) -> tuple[int, ...]:
    """The capacities an answer is searched with until proven: `capacity`, then `WIDENING` times the last, the
    last `widen_to` (None: `capacity` alone)."""
    capacities = [capacity]
    while widen_to is not None and capacities[-1] < widen_to:
        capacities.append(min(capacities[-1] * WIDENING, widen_to))
    return tuple(capacities)


def search_options(config: PlannerConfig) -> layered.SearchOptions:
    """The search's static options of a configuration."""
    return layered.SearchOptions(tolerances=config.tolerances, pruning=config.pruning,
                                 turn_towards=turns_towards(config.actions))


def log_survival_rates(effects: EffectModel) -> jax.Array:
    """[A] log(1 - fall rate) of each primitive."""
    return jnp.asarray(np.log1p(-np.minimum(effects.fall_rate, 1 - 1e-12)), jnp.float32)


def plan_arrays(result: layered.SearchResult, log_survival) -> dict:
    """A batch's plans (the `PlanBatch` fields but the start and the falls) from its `SearchResult`."""
    survival = jnp.where(result.actions >= 0, log_survival[jnp.maximum(result.actions, 0)], 0.0).sum(-1)
    status = jnp.where(result.exact, jnp.where(result.found, PlanBatch.PLANNED, PlanBatch.NO_PLAN),
                       PlanBatch.TRUNCATED).astype(jnp.int8)
    duration = jnp.where(result.found, jnp.take_along_axis(result.elapsed, result.depth[:, None], 1)[:, 0], jnp.inf)
    return dict(status=status, found=result.found, depth=result.depth, duration=duration, actions=result.actions,
                poses=result.poses, ball=result.ball, props=result.props, elapsed=result.elapsed,
                success_probability=jnp.exp(survival), nodes_expanded=result.nodes_expanded,
                nodes_generated=result.nodes_generated)


def _plans(arrays, problems, capacity, *, depth: int, slots: int, options: layered.SearchOptions,
           ties_kept: bool = False):
    """The plans of a batch (`slots` node slots per scenario, each keeping at most `capacity` nodes a layer, a
    traced int32) as arrays, and [B] whether the pool may have cut each answer; `arrays`: the table model and the
    log survival rate of each action; `ties_kept`: a plan proven only where no dropped node could have tied it
    (`Pass.probe`).  The tree stays on the device."""
    model, log_survival = arrays
    result = layered.search(model, problems, depth=depth, capacity=capacity, pool=slots * problems.robot.shape[0],
                            options=options)
    if ties_kept:
        result = dataclasses.replace(result, exact=result.exact & (~result.found | (
            result.min_dropped_bound > result.depth)))
    return plan_arrays(result, log_survival), ~result.pool_exact


# Up to eight entries per configuration (a planner's three batch programs, a single plan's for each capacity of
# `widening` and its tree), so the searches of the last four or so configurations are kept.  Not more: each compiled
# search holds memory maps (`MAPS_PER_SEARCH`), and a sweep over many variants must free each variant's programs
# once its planner is dropped.
@functools.lru_cache(maxsize=32)
def _compiled(kind: str, devices: tuple, slots: int, depth: int, options: layered.SearchOptions):
    """The compiled search of a configuration, shared by every planner of it (whatever its effect table and
    capacity: the table's numbers and the capacity are arguments), so that a second planner of a configuration
    compiles nothing.  `kind`: 'batch' (one chunk on each of `devices`, `slots` node slots per scenario), 'probe'
    (the same, for `Pass.probe`), 'single' (one scenario, `slots` slots) or 'tree' (the whole `SearchResult` at
    capacity `slots`, its pool static, for `explore`)."""
    if kind == "tree":
        return jax.jit(functools.partial(layered.search, depth=depth, capacity=slots, options=options),
                       static_argnames="pool")
    run = functools.partial(_plans, depth=depth, slots=slots, options=options, ties_kept=kind == "probe")
    if kind == "single":
        return _PackedProgram(run)
    mesh = Mesh(np.array(devices), ("chunk",))
    return jax.jit(jax.shard_map(run, mesh=mesh, in_specs=(P(), P("chunk"), P()), out_specs=P("chunk"),
                                 check_vma=False))


class _PackedAnswers(NamedTuple):
    """A `_PackedProgram` call's answers on the device: `buffer` the bytes of the arrays `layout` describes."""

    buffer: jax.Array
    layout: object  # the tree of ShapeDtypeStructs of the program's outputs


class _PackedProgram:
    """A compiled `run` whose answers come back to the host as one array of bytes: each array read back is a
    transfer of its own (about 15 us on a CPU), and a plan's 13 were a sixth of one plan's time."""

    def __init__(self, run: Callable):
        self._run = jax.jit(run)
        self._packed = jax.jit(lambda *args: _packed(self._run(*args)))
        self._layouts = {}  # the input shapes -> `run`'s outputs as ShapeDtypeStructs

    def __call__(self, *args) -> _PackedAnswers:
        buffer = self._packed(*args)
        shapes = tuple(leaf.shape for leaf in jax.tree.leaves(args))  # not np.shape: 1.3 us a leaf
        if shapes not in self._layouts:  # from the trace the call made (cached: no second trace)
            self._layouts[shapes] = self._run.trace(*args).out_info
        return _PackedAnswers(buffer, self._layouts[shapes])

    @staticmethod
    def read(answers: _PackedAnswers):
        """The outputs of the call, as numpy arrays."""
        # np.asarray: `jax.device_get` costs a CPU's plan about 45 us more for the one array (2026-12-23).
        return _unpacked(np.asarray(answers.buffer), answers.layout)

    def _cache_size(self) -> int:
        return self._packed._cache_size()


def _packed(tree) -> jax.Array:
    """Every array of `tree` in order as the bytes of one uint8 array (a bool as one byte)."""
    as_bytes = lambda v: jax.lax.bitcast_convert_type(v.astype(jnp.uint8) if v.dtype == bool else v, jnp.uint8)
    return jnp.concatenate([as_bytes(v).reshape(-1) for v in jax.tree.leaves(tree)])


def _unpacked(buffer: np.ndarray, layout):
    """The tree of numpy arrays `_packed` made `buffer` of; `layout`: the tree's ShapeDtypeStructs.  The arrays are
    views of one copy of `buffer`, not a copy each (13 arrays a plan)."""
    leaves, treedef = jax.tree.flatten(layout)
    buffer = np.array(buffer)
    arrays, at = [], 0
    for leaf in leaves:
        dtype = np.dtype(np.uint8 if leaf.dtype == bool else leaf.dtype)
        count = math.prod(leaf.shape)
        values = np.frombuffer(buffer, dtype, count, at).reshape(leaf.shape)
        arrays.append(values.view(bool) if leaf.dtype == bool else values)  # a bool was packed as 0 or 1
        at += count * dtype.itemsize
    return jax.tree.unflatten(treedef, arrays)


def default_chunk(platform: str, memory: int | None, call_bytes: Callable[[int], int]) -> int:
    """`PlannerConfig.chunk`'s default: `CPU_CHUNK` where the devices' `platform` is a CPU (whose devices share the
    host's memory, which `_check_memory` guards), else `ACCELERATOR_CHUNK` halved while a call of that many
    scenarios (`call_bytes(chunk)` bytes) would take more than `MEMORY_SHARE` of a device's `memory` (None:
    unknown)."""
    chunk = CPU_CHUNK if platform == "cpu" else ACCELERATOR_CHUNK
    if platform != "cpu" and memory is not None:
        while chunk > 1 and call_bytes(chunk) > MEMORY_SHARE * memory:
            chunk //= 2
    return chunk


def _device_memory(device) -> int | None:
    """Bytes of memory `device` has (a CPU device: the host's physical memory), None where it does not say."""
    if device.platform == "cpu":
        try:
            return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
        except (ValueError, OSError, AttributeError):
            return None
    stats = device.memory_stats() or {}
    return stats.get("bytes_limit")


def memory_maps() -> tuple[int, int] | None:
    """(memory maps this process holds, the most Linux lets a process hold), or None where /proc does not say."""
    try:
        with open("/proc/sys/vm/max_map_count", "rb") as f:
            limit = int(f.read())
        with open("/proc/self/maps", "rb") as f:
            held = sum(1 for _ in f)
    except (OSError, ValueError):
        return None
    return held, limit


def use_cpu_cores(count: int | None = None) -> int:
    """Ask JAX for `count` CPU devices (default: one per core) and return the count.

    JAX's CPU backend is one device unless asked; a `Planner` runs a batch's
    chunks on every device at once, so on a CPU this spreads a batch over the
    cores (1.1-1.9x the scenarios per second in repeated runs on 2 cores; a
    single plan is unchanged).
    JAX fixes its devices when it first computes: call this right after
    importing jax, before anything else uses it.
    """
    count = (os.cpu_count() or 1) if count is None else count
    if not (isinstance(count, int) and not isinstance(count, bool) and count >= 1):
        raise ValueError(f"count: must be an integer >= 1 (got {count!r})")
    try:
        jax.config.update("jax_num_cpu_devices", count)
    except RuntimeError as e:
        raise RuntimeError(f"use_cpu_cores: JAX has started already and keeps its {len(jax.devices('cpu'))} CPU "
                           f"device(s); call it before the first JAX computation") from e
    return count


def default_effects() -> EffectModel:
    """The effect table `plan` uses unless given one: 'nao', the calibration of the shipped NAO (`effects.TABLES`)."""
    return effect_table(None)


@functools.lru_cache(maxsize=16)
def _cached_planner(effects: str | None, config: PlannerConfig) -> Planner:
    return Planner(effects, config)


def plan(scenarios, effects: EffectModel | str | None = None, config: PlannerConfig | None = None, **overrides):
    """Plan a `Scenario` (returns a `Plan`) or a batch (returns a `PlanBatch`).

    `effects`: an effect table, or a named one ('nao', the default, or 'analytic'); `overrides` replace fields of
    `config` (default `PlannerConfig()`), e.g. ``plan(s, depth=8)``.  With a named table the planner is built once
    per table and configuration and kept.
    """
    if config is not None and not isinstance(config, PlannerConfig):
        raise ValueError(f"config: must be a PlannerConfig or None (got {type(config).__name__})")
    config = dataclasses.replace(config or PlannerConfig(), **overrides)
    named = effects is None or isinstance(effects, str)
    planner = _cached_planner(effects, config) if named else Planner(effects, config)
    return planner.plan(scenarios)
