"""Sweeps as data: a configuration (a TOML file or the command line's flags), its grid of variations, the plans of
every variant written chunk by chunk as Parquet files as they finish, so that a killed sweep resumes where it
stopped with the results of an uninterrupted one, the chunks spread over the processes of a `jax.distributed` run
(each process plans every P-th chunk on its local devices and writes its own files), and a summary with plots.

A configuration file (every key optional; the values shown are the defaults)::

    effects = "nao"          # 'nao', 'analytic', an effect table's JSON file, or 'calibrate' (below)
    calibration_rollouts = 8 # with effects 'calibrate': rollouts per primitive and predecessor
    model = "table"          # 'table' or 'physics' (every layer rolled out in physics: nao_plan.envs)
    engine = "c"             # the physics model's rollouts: 'c' or 'mjx'
    rows_per_chunk = 65536   # scenarios per chunk file
    physics_sample = 0       # the first scenarios (a uniform sample) whose plans each variant runs in physics
    physics_check = "monitor"  # how: 'monitor' (each plan in MuJoCo's C engine with the monitor, which re-plans,
                             # a plan per core), or open loop as one batch (nao_plan.envs.replay_batch) in the C
                             # engine ('c') or in MJX ('mjx', for an accelerator)

    [scenarios]              # nao_plan.random_scenarios
    n = 10000
    seed = 0
    robot_distance = [0.5, 5.0]
    target_distance = [1.0, 7.0]

    [planner]                # PlannerConfig fields over the model's defaults, e.g.
    actions = "paper"
    depth = 10
    widen_to = "none"        # TOML has no null: "none" is None for a field that may be None (as --widen-to none)
    [planner.tolerances]     # Tolerances fields, e.g.
    heading = 0.3
    [planner.pruning]        # Pruning fields (the search's bounds), e.g.
    table_bound = true

    [grid]                   # each key a list: the sweep runs every combination
    actions = ["paper", "paper_left"]
    "tolerances.heading" = [0.2, 0.3]
    "pruning.dedup_cell" = ["none", [0.001, 0.001]]
    curve_radii = [[0.5, 1.0, 1.5], [0.4, 0.8, 1.2]]  # the primitives themselves (PlannerConfig.curve_radii,
    quantum = [1.0, 0.5]                              # .quantum: nao_plan.vary)

A variant whose primitives the table lacks (curves of other radii, walks of another time: the calibrated 'nao'
table holds the 16 of `nao_plan.PRIMITIVES`) is refused before anything runs, unless its effects are 'analytic' (the
unicycle table is made for any primitive) or 'calibrate': each variant's own table is then calibrated in physics
(`nao_plan.envs`' calibration, MuJoCo's C engine on every core, `calibration_rollouts` a pair, seed 0) by the first
process, written to `tables/<variant>.json` (a resumed sweep reuses it; the other processes wait for it) and
planned with.

Files under the output folder: `sweep.json` (the configuration; a sweep of another configuration refuses the
folder), `chunks/<variant>/chunk_<i>.parquet` (one row per scenario: its index, robot, ball, target, the status,
found, depth and duration where a plan was found, the actions, nodes expanded, falls; in its metadata the process
that planned it, on which devices, in how many seconds), `summary.md` and `summary.json` (per variant: outcomes,
depths, durations, success and plan length by the robot's distance from the ball and by its angle around the ball,
the planning per process; the summarising process's time per phase, the machine, devices, versions and seed),
`sweep.png` (success and plan length against that distance and that angle, 0 where the robot stands behind the ball
on the kick line), and with a physics sample `physics/<variant>.parquet` (per run: the plan's status and duration,
the outcome in physics as `physics_check` runs it, whether the kick sent the ball to the target, the time to the
kick, the re-plans) and its figures in the summary.

A chunk's rows depend on its scenarios and the configuration alone, not on the devices or processes that plan it
(the planner cuts a batch into chunks of a size that is the same on one device or many, `Planner._call`; where the
configuration leaves that size to the planner, it is the devices' platform's, which each chunk file records): a
sweep resumed, or spread over processes and devices of one platform, gives the rows of one uninterrupted process.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import os
import platform
import time
import tomllib
import typing
from pathlib import Path

import jax
import numpy as np

from nao_plan.effects import DEFAULT_TABLE, TABLES, table_for, table_or_file
from nao_plan.layered import Pruning
from nao_plan.planner import PlanBatch, Planner, PlannerConfig
from nao_plan.propositions import Tolerances
from nao_plan.scenario import random_scenarios

FORMAT = 1  # of sweep.json and the chunk files
MODELS = ("table", "physics")
ENGINES = ("c", "mjx")
PHYSICS_CHECKS = ("monitor",) + ENGINES  # `SweepConfig.physics_check`
MEMORY_SHARE = 0.5  # of the host's memory, for the scenarios and a chunk's plans (the search takes its own share)
BINS = 8  # distance and angle bins of the summary
SCENARIO_KEYS = ("n", "seed", "robot_distance", "target_distance")
TOP_KEYS = ("effects", "model", "engine", "rows_per_chunk", "physics_sample", "physics_check", "calibration_rollouts",
            "scenarios", "planner", "grid")
CALIBRATE = "calibrate"  # the effects of a variant calibrated in physics for its own primitives
PLANNER_KEYS = tuple(f.name for f in dataclasses.fields(PlannerConfig) if f.name != "field")
# The PlannerConfig fields that are configurations of their own: a table each in a TOML file ([planner.tolerances]),
# and a grid key for each of their fields ("tolerances.heading").
NESTED = {"tolerances": Tolerances, "pruning": Pruning}
NESTED_KEYS = {name: tuple(f.name for f in dataclasses.fields(cls)) for name, cls in NESTED.items()}
# The fields that may be None, which a TOML file (it has no null) says with the word "none".
NULLABLE_KEYS = tuple(k for k, hint in typing.get_type_hints(PlannerConfig).items()
                      if k in PLANNER_KEYS and type(None) in typing.get_args(hint)) + tuple(
    f"{name}.{k}" for name, cls in NESTED.items() for k, hint in typing.get_type_hints(cls).items()
    if type(None) in typing.get_args(hint))
GRID_KEYS = ("effects",) + tuple(k for k in PLANNER_KEYS if k not in NESTED) + tuple(
    f"{name}.{k}" for name, keys in NESTED_KEYS.items() for k in keys)


def _fail(name: str, allowed: str, got) -> None:
    raise ValueError(f"{name}: must be {allowed} (got {got!r})")


def _pair(name: str, value) -> tuple[float, float]:
    if not (isinstance(value, (list, tuple)) and len(value) == 2 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0 for v in value)
            and value[0] <= value[1]):
        _fail(name, "[low, high] metres with 0 <= low <= high", value)
    return float(value[0]), float(value[1])


def _check_effects(name: str, value) -> None:
    if value == CALIBRATE:
        return
    if not (isinstance(value, str) and (value in TABLES or Path(value).is_file())):
        _fail(name, f"one of {TABLES}, an effect table's JSON file or {CALIBRATE!r}", value)
    table_or_file(value, name)  # a file that is no effect table: its own line says why


@dataclasses.dataclass(frozen=True)
class Variant:
    """One combination of the grid: its name (a folder name) and the settings it changes."""

    name: str
    effects: str
    planner: tuple[tuple[str, object], ...]  # PlannerConfig fields over the model's defaults; `NESTED` ones as pairs


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    """What a sweep plans (see the module's docstring for each key)."""

    n: int = 10_000
    seed: int = 0
    robot_distance: tuple[float, float] = (0.5, 5.0)
    target_distance: tuple[float, float] = (1.0, 7.0)
    effects: str = DEFAULT_TABLE
    model: str = "table"
    engine: str = "c"
    rows_per_chunk: int = 65_536  # scenarios per chunk file
    # scenarios of each variant whose plans run in physics: the sweep's first ones (its scenarios are drawn at
    # random, so these are a uniform sample), all in the first chunk
    physics_sample: int = 0
    # how the sample runs: 'monitor' (execute: the C engine, re-planning where the world drifts), or open loop as
    # one batch in the C engine ('c') or MJX ('mjx'; `nao_plan.envs.replay_batch`)
    physics_check: str = "monitor"
    calibration_rollouts: int = 8  # with effects 'calibrate': rollouts per primitive and predecessor
    planner: tuple[tuple[str, object], ...] = ()  # PlannerConfig fields over the model's defaults
    grid: tuple[tuple[str, tuple], ...] = ()  # (key of GRID_KEYS, its values)

    def __post_init__(self):
        for name, lo, hi in (("scenarios.n", 1, 2 ** 40), ("scenarios.seed", 0, 2 ** 32 - 1),
                             ("rows_per_chunk", 1, 1 << 22), ("calibration_rollouts", 2, 256)):
            v = getattr(self, name.split(".")[-1])
            if not (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and lo <= v <= hi):
                _fail(name, f"an integer in [{lo}, {hi}]", v)
        first_chunk = min(self.n, self.rows_per_chunk)
        if not (isinstance(self.physics_sample, (int, np.integer)) and not isinstance(self.physics_sample, bool)
                and 0 <= self.physics_sample <= first_chunk):
            _fail("physics_sample", f"an integer in [0, {first_chunk}] (at most the first chunk's scenarios)",
                  self.physics_sample)
        object.__setattr__(self, "robot_distance", _pair("scenarios.robot_distance", self.robot_distance))
        object.__setattr__(self, "target_distance", _pair("scenarios.target_distance", self.target_distance))
        if self.model not in MODELS:
            _fail("model", f"one of {MODELS}", self.model)
        if self.engine not in ENGINES:
            _fail("engine", f"one of {ENGINES}", self.engine)
        if self.physics_check not in PHYSICS_CHECKS:
            _fail("physics_check", f"one of {PHYSICS_CHECKS}", self.physics_check)
        if self.physics_check != SweepConfig.physics_check and not self.physics_sample:
            _fail("physics_check", "left out where physics_sample is 0 (nothing runs in physics)", self.physics_check)
        _check_effects("effects", self.effects)
        for key, _ in self.planner:
            if key not in PLANNER_KEYS:
                _fail(f"planner.{key}", f"a key of {PLANNER_KEYS}", key)
        for key, values in self.grid:
            if key not in GRID_KEYS:
                _fail(f"grid.{key}", f"a key of {GRID_KEYS}", key)
            if not (isinstance(values, tuple) and values and len(set(map(repr, values))) == len(values)):
                _fail(f"grid.{key}", "a list of distinct values", values)
            if key == "effects":
                for value in values:
                    _check_effects("grid.effects", value)
        if self.calibration_rollouts != SweepConfig.calibration_rollouts and not self.calibrates():
            _fail("calibration_rollouts", "left out where no variant's effects are 'calibrate'",
                  self.calibration_rollouts)
        for variant in self.variants():  # every combination must make a planner configuration and find its table
            names = self.planner_config(variant).action_names()
            prefix = "effects" if variant.name == "base" else f"{variant.name}: effects"
            if variant.effects == CALIBRATE:
                if names is None:
                    _fail(prefix, "a table (a named one or a file) where actions is None (the whole table): "
                          "'calibrate' calibrates an action set's primitives", variant.effects)
                continue
            try:
                table_for(table_or_file(variant.effects), names)
            except ValueError as err:
                raise ValueError(f"{prefix} ({variant.effects}): {err}; or sweep with effects 'calibrate'") from None

    @classmethod
    def from_dict(cls, data: dict) -> "SweepConfig":
        """The configuration of a parsed TOML file (unknown keys refused, by name)."""
        unknown = [k for k in data if k not in TOP_KEYS]
        if unknown:
            _fail(unknown[0], f"a key of {TOP_KEYS}", unknown[0])
        scenarios, planner, grid = (data.get(k, {}) for k in ("scenarios", "planner", "grid"))
        for name, table, keys in (("scenarios", scenarios, SCENARIO_KEYS), ("planner", planner, PLANNER_KEYS),
                                  ("grid", grid, GRID_KEYS)):
            if not isinstance(table, dict):
                _fail(name, "a table", table)
            for k in table:
                if k not in keys:
                    _fail(f"{name}.{k}", f"a key of {keys}", k)
        for name, keys in NESTED_KEYS.items():
            if not isinstance(planner.get(name, {}), dict):
                _fail(f"planner.{name}", f"a table of {NESTED[name].__name__} fields", planner[name])
            for k in planner.get(name, {}):
                if k not in keys:
                    _fail(f"planner.{name}.{k}", f"a key of {keys}", k)
        for k, v in grid.items():
            if not isinstance(v, list):
                _fail(f"grid.{k}", "a list of values", v)
        top = {k: data[k] for k in ("effects", "model", "engine", "rows_per_chunk", "physics_sample",
                                    "physics_check", "calibration_rollouts") if k in data}
        return cls(**{k: scenarios[k] for k in SCENARIO_KEYS if k in scenarios}, **top,
                   planner=tuple(sorted((k, _frozen(_planner_value(k, v))) for k, v in planner.items())),
                   grid=tuple((k, tuple(_frozen(_none_word(k, x)) for x in v)) for k, v in grid.items()))

    @classmethod
    def load(cls, path) -> "SweepConfig":
        try:
            with open(path, "rb") as f:
                data = tomllib.load(f)
        except tomllib.TOMLDecodeError as err:
            raise ValueError(f"config: {path} is not TOML ({err})") from None
        return cls.from_dict(data)

    def to_dict(self) -> dict:
        """The configuration as sweep.json holds it (and as `from_dict` reads it back)."""
        return {"effects": self.effects, "model": self.model, "engine": self.engine,
                "rows_per_chunk": self.rows_per_chunk, "physics_sample": self.physics_sample,
                # only where they count: the configurations of sweeps written before them keep their keys
                **({"physics_check": self.physics_check} if self.physics_check != SweepConfig.physics_check else {}),
                **({"calibration_rollouts": self.calibration_rollouts} if self.calibrates() else {}),
                "scenarios": {"n": self.n, "seed": self.seed, "robot_distance": list(self.robot_distance),
                              "target_distance": list(self.target_distance)},
                "planner": {k: _plain(v) for k, v in self.planner},
                "grid": {k: [_plain(x) for x in v] for k, v in self.grid}}

    def calibrates(self) -> bool:
        """Whether a variant's effects are calibrated by the sweep ('calibrate')."""
        return self.effects == CALIBRATE or CALIBRATE in dict(self.grid).get("effects", ())

    def variants(self) -> list[Variant]:
        """Every combination of the grid, in the grid's order (one, 'base', without a grid)."""
        if not self.grid:
            return [Variant("base", self.effects, self.planner)]
        keys = [k for k, _ in self.grid]
        out = []
        for values in itertools.product(*(v for _, v in self.grid)):
            planner = dict(self.planner)
            nested = {name: dict(planner.get(name, ())) for name in NESTED}
            effects = self.effects
            for key, value in zip(keys, values):
                table, _, field = key.partition(".")
                if key == "effects":
                    effects = value
                elif field:  # a field of a `NESTED` one
                    nested[table][field] = value
                else:
                    planner[key] = value
            planner |= {table: tuple(sorted(fields.items())) for table, fields in nested.items() if fields}
            name = "__".join(f"{k}-{_label(v)}" for k, v in zip(keys, values))
            out.append(Variant(name, effects, tuple(sorted(planner.items()))))
        return out

    def planner_config(self, variant: Variant) -> PlannerConfig:
        """The variant's planner configuration: its fields over the model's defaults (raises on a bad value)."""
        fields = dict(variant.planner)
        for name, cls in NESTED.items():
            if name in fields:
                fields[name] = cls(**dict(fields[name]))
        for k in ("actions", "curve_radii"):  # TOML gives lists where the configuration holds tuples
            if isinstance(fields.get(k), list):
                fields[k] = tuple(fields[k])
        base = PlannerConfig()
        if self.model == "physics":
            from nao_plan.envs.nao.physics_planner import PHYSICS_CONFIG

            base = PHYSICS_CONFIG
        return dataclasses.replace(base, **fields)

    def key(self) -> str:
        """A hash of the configuration: a chunk belongs to the sweep of its key."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:16]


def _planner_value(key: str, value):
    """A [planner] entry with its "none" words read (`_none_word`), those of a `NESTED` table's fields too."""
    if key in NESTED:
        return {k: _none_word(f"{key}.{k}", v) for k, v in value.items()}
    return _none_word(key, value)


def _none_word(key: str, value):
    """None for the word "none" as the value of a `NULLABLE_KEYS` field; else `value`."""
    return None if key in NULLABLE_KEYS and isinstance(value, str) and value.lower() == "none" else value


def _frozen(value):
    """TOML values made hashable: lists as tuples, tables as sorted pairs."""
    if isinstance(value, list):
        return tuple(_frozen(v) for v in value)
    if isinstance(value, dict):
        return tuple(sorted((k, _frozen(v)) for k, v in value.items()))
    return value


def _plain(value):
    """`_frozen`'s inverse for JSON: pairs of a table back as a dict, tuples as lists."""
    if isinstance(value, tuple) and value and all(isinstance(v, tuple) and len(v) == 2 and isinstance(v[0], str)
                                                  for v in value):
        return {k: _plain(v) for k, v in value}
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


def _label(value) -> str:
    text = "-".join(map(str, value)) if isinstance(value, tuple) else str(value)
    return "".join(c if c.isalnum() or c in "._" else "_" for c in text)


def make_planner(config: SweepConfig, variant: Variant, effects=None):
    """The variant's planner: the table `Planner`, or the physics one (`nao_plan.envs`), with `effects` (default:
    the variant's)."""
    planner_config = config.planner_config(variant)
    effects = table_or_file(variant.effects) if effects is None else effects
    if config.model == "physics":
        from nao_plan.envs.nao.physics_planner import PhysicsPlanner

        return PhysicsPlanner(planner_config, engine=config.engine, effects=effects)
    return Planner(effects, planner_config)


def _table_path(out: Path, variant: Variant) -> Path:
    return out / "tables" / f"{variant.name}.json"


def variant_effects(config: SweepConfig, variant: Variant, out: Path, process_index: int = 0, bars: bool = False,
                    poll_s: float = 1.0):
    """The variant's effect table: its named table or file; with effects 'calibrate', its own primitives calibrated
    in physics by process 0 into tables/<variant>.json unless written before (the others wait for the file), with
    the calibration's progress bars where `bars`."""
    from nao_plan.effects import EffectModel

    if variant.effects != CALIBRATE:
        return table_or_file(variant.effects)
    path = _table_path(out, variant)
    if not path.exists() and process_index == 0:
        from nao_plan.envs.nao import calibrate

        names = config.planner_config(variant).action_names()
        table, _, _ = calibrate.calibrated_table(names, config.calibration_rollouts, 0, "nao-plan sweep",
                                                 provenance={"sweep": config.key(), "variant": variant.name},
                                                 progress=bars)
        path.parent.mkdir(parents=True, exist_ok=True)
        _write_atomic(path, table.save)
    while not path.exists():
        time.sleep(poll_s)
    return EffectModel.load(path)


def check_memory(config: SweepConfig) -> None:
    """Refuses, before anything is made, a sweep whose scenarios and one chunk's plans would not fit."""
    depth = max(config.planner_config(v).depth for v in config.variants())
    chunk = min(config.rows_per_chunk, config.n)
    need = config.n * 7 * 8 + 2 * chunk * (7 * 8 + PlanBatch.bytes_per_plan(depth))
    host = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    if need > MEMORY_SHARE * host:
        raise ValueError(f"scenarios.n (--n): {config.n} scenarios and a chunk of {chunk} plans need about "
                         f"{need / 2 ** 30:.1f} GiB, more than {MEMORY_SHARE:.0%} of this host's "
                         f"{host / 2 ** 30:.1f} GiB; sweep fewer at a time (other seeds for the rest)")


def chunk_table(scenarios, plans: PlanBatch, first: int, key: str, planned: dict):
    """One chunk's rows as an Arrow table; its metadata: the sweep's key and `planned` (process, devices, seconds,
    the planner's scenarios a call)."""
    import pyarrow as pa

    found = plans.found
    names = np.asarray(plans.STATUS_NAMES)
    columns = {"index": np.arange(first, first + len(plans), dtype=np.int64)}
    for name, values in (("robot", scenarios.robot), ("ball", scenarios.ball), ("target", scenarios.target)):
        for axis, column in zip(("x", "y", "theta"), np.asarray(values, np.float64).T):
            columns[f"{name}_{axis}"] = column
    columns["status"] = names[plans.status]
    columns["found"] = found
    # depth and duration: the plan's; null where there is none (a search's layers are not a plan's length).
    columns["depth"] = pa.array(plans.depth.astype(np.int8), mask=~found)
    columns["duration"] = pa.array(plans.duration.astype(np.float32), mask=~found)
    # The plan's actions as a list of names per row (Arrow's offsets and values: no Python loop over the rows).
    within = found[:, None] & (np.arange(plans.actions.shape[1]) < plans.depth[:, None]) & (plans.actions >= 0)
    offsets = np.concatenate([[0], np.cumsum(within.sum(1))]).astype(np.int32)
    names = pa.array(np.asarray(plans.action_names)[plans.actions[within]]).dictionary_encode()
    columns["actions"] = pa.ListArray.from_arrays(pa.array(offsets), names)
    columns["nodes_expanded"] = plans.nodes_expanded.astype(np.int32)
    columns["falls"] = plans.falls.astype(np.int32)
    return pa.table(columns).replace_schema_metadata({"nao_plan.sweep": key, "format": str(FORMAT),
                                                      "planned": json.dumps(planned)})


def _write_atomic(path: Path, write) -> None:
    """`write(temporary path)`, then renamed: a killed sweep never leaves half a file."""
    part = path.with_name(f".{path.name}.{os.getpid()}.part")
    write(part)
    os.replace(part, path)


def owned_chunks(config: SweepConfig, process_index: int = 0, process_count: int = 1) -> list[int]:
    """The chunks a process plans: every `process_count`-th from `process_index`."""
    return list(range(process_index, -(-config.n // config.rows_per_chunk), process_count))


def chunk_rows(config: SweepConfig, index: int) -> int:
    return min(config.rows_per_chunk, config.n - index * config.rows_per_chunk)


def _chunk_path(out: Path, variant: Variant, index: int) -> Path:
    return out / "chunks" / variant.name / f"chunk_{index:06d}.parquet"


def prepare(config: SweepConfig, out: Path) -> None:
    """Checks the folder (a sweep of another configuration there is refused) and records the configuration."""
    record = out / "sweep.json"
    mine = {"format": FORMAT, "key": config.key(), "config": config.to_dict()}
    if record.exists():
        try:
            theirs = json.loads(record.read_text())
        except (OSError, ValueError):
            theirs = None
        if theirs != mine:
            raise ValueError(f"out: {out} holds another sweep (its sweep.json differs from this configuration); "
                             "give another folder, or this one's configuration to resume it")
        return
    out.mkdir(parents=True, exist_ok=True)
    _write_atomic(record, lambda p: p.write_text(json.dumps(mine, indent=1) + "\n"))


def run(config: SweepConfig, out, progress=None, process_index: int = 0, process_count: int = 1,
        physics_progress=None, calibration_bars: bool = False) -> dict:
    """Plans every variant's chunks that this process owns (chunk i where i % process_count == process_index) and
    are not written yet, writing each as it finishes (with the process, its devices and the planning seconds in the
    file's metadata), and, in the process that owns the first chunk, runs each variant's physics sample
    (`physics_checks`, written to physics/<variant>.parquet) unless written; returns this process's seconds per
    phase.  `progress(scenarios)` is told of each chunk done, skipped chunks included; `physics_progress(1)` of
    each run in physics; a variant calibrated here shows its calibration's bars where `calibration_bars`."""
    import pyarrow.parquet as pq

    out = Path(out)
    check_memory(config)
    prepare(config, out)
    phases = {"scenarios": 0.0, "calibrate": 0.0, "compile": 0.0, "plan": 0.0, "write": 0.0, "physics": 0.0}
    start = time.perf_counter()
    scenarios = random_scenarios(jax.random.key(config.seed), config.n, robot_distance=config.robot_distance,
                                 target_distance=config.target_distance)
    phases["scenarios"] = time.perf_counter() - start
    mine = owned_chunks(config, process_index, process_count)
    devices = [str(d) for d in jax.local_devices()]
    for variant in config.variants():
        todo = [i for i in mine if not _chunk_path(out, variant, i).exists()]
        for i in set(mine) - set(todo):
            if progress:
                progress(chunk_rows(config, i))
        sample = config.physics_sample if 0 in mine and not _physics_path(out, variant).exists() else 0
        if not todo and not sample:
            continue
        clock = time.perf_counter()
        effects = variant_effects(config, variant, out, process_index, calibration_bars)
        phases["calibrate"] += time.perf_counter() - clock
        clock = time.perf_counter()
        planner = make_planner(config, variant, effects)
        if config.model == "table":  # compile every pass for each size of chunk, outside the timing
            planner.warm_up(*sorted({chunk_rows(config, i) for i in todo}))
        phases["compile"] += time.perf_counter() - clock
        folder = out / "chunks" / variant.name
        folder.mkdir(parents=True, exist_ok=True)
        first_plans = None  # the first chunk's plans, where this process plans it now
        for i in todo:
            first = i * config.rows_per_chunk
            part = scenarios.slice(first, first + chunk_rows(config, i))
            clock = time.perf_counter()
            plans = planner.plan_batch(part)
            seconds = time.perf_counter() - clock
            phases["plan"] += seconds
            first_plans = plans if i == 0 else first_plans
            clock = time.perf_counter()
            table = chunk_table(part, plans, first, config.key(),
                                {"process": process_index, "devices": devices, "seconds": seconds,
                                 "chunk": planner.chunk})
            _write_atomic(_chunk_path(out, variant, i), lambda p: pq.write_table(table, p))
            phases["write"] += time.perf_counter() - clock
            if progress:
                progress(len(part))
        if sample:
            clock = time.perf_counter()
            # The first chunk's plans again where it was written before (a resumed sweep): a chunk's plans depend
            # on its scenarios alone, so these are its rows' plans.
            part = scenarios.slice(0, chunk_rows(config, 0))
            plans = first_plans if first_plans is not None else planner.plan_batch(part)
            table = physics_checks(part.slice(0, sample), plans, planner, config.key(), physics_progress,
                                   check=config.physics_check)
            _physics_path(out, variant).parent.mkdir(parents=True, exist_ok=True)
            _write_atomic(_physics_path(out, variant), lambda p: pq.write_table(table, p))
            phases["physics"] += time.perf_counter() - clock
    return phases


def _physics_path(out: Path, variant: Variant) -> Path:
    return out / "physics" / f"{variant.name}.parquet"


def physics_checks(scenarios, plans: PlanBatch, planner, key: str, progress=None, threads: int | None = None,
                   check: str = "monitor"):
    """The plan of each of `scenarios` (the first rows of `plans`) run in physics, as an Arrow table of one row per
    scenario (its metadata: the sweep's key).  `check` 'monitor': in MuJoCo's C engine with the monitor, which
    re-plans with `planner` where the world drifts from the plan (`nao_plan.envs.execute`), on `threads` threads
    (default one per core: MuJoCo steps and XLA runs without the GIL); 'c' or 'mjx': open loop, the plans as one
    batch in that engine (`nao_plan.envs.replay_batch`; no re-plans).  `progress(1)` is told of each run done
    (open loop: `progress(n)` of the batch's n, once done)."""
    import concurrent.futures

    import pyarrow as pa

    from nao_plan.envs import execute, replay_batch

    n = len(scenarios)
    if check == "monitor":
        def one(i: int):
            run = execute(scenarios[i], plan=plans[i], planner=planner)
            if progress:
                progress(1)
            return run

        with concurrent.futures.ThreadPoolExecutor(threads or os.cpu_count() or 1) as pool:
            runs = list(pool.map(one, range(n)))
        outcome, kicked = [r.outcome for r in runs], [r.kicked_to_target for r in runs]
        time_to_kick, replans = np.array([r.time_to_kick for r in runs]), np.array([r.replans for r in runs])
    else:
        replayed = replay_batch(scenarios, plans.take(np.arange(n)), engine=check,
                                tolerances=planner.config.tolerances)
        if progress:
            progress(n)
        outcome, kicked = replayed.outcome.tolist(), replayed.kicked_to_target.tolist()
        time_to_kick, replans = replayed.time_to_kick, np.zeros(n)
    columns = {"index": np.arange(n, dtype=np.int64), "status": np.asarray(plans.STATUS_NAMES)[plans.status[:n]],
               "outcome": outcome, "kicked_to_target": kicked,
               "time_to_kick": pa.array(time_to_kick.astype(np.float32), mask=~np.isfinite(time_to_kick)),
               "planned_duration": pa.array(plans.duration[:n].astype(np.float32), mask=~plans.found[:n]),
               "replans": replans.astype(np.int32)}
    return pa.table(columns).replace_schema_metadata({"nao_plan.sweep": key, "format": str(FORMAT)})


def wait_for_chunks(out, config: SweepConfig, poll_s: float = 1.0) -> None:
    """Returns once every chunk of every variant is written (by whichever process): the summarising process's wait
    for the others.  A process that dies ends the others through `jax.distributed`'s heartbeats."""
    paths = [_chunk_path(Path(out), v, i) for v in config.variants() for i in owned_chunks(config)]
    paths += [_physics_path(Path(out), v) for v in config.variants() if config.physics_sample]
    while not all(p.exists() for p in paths):
        time.sleep(poll_s)


def read_variant(out, config: SweepConfig, variant: Variant):
    """Every chunk of a variant as one Arrow table, in scenario order (raises if one is missing or of another
    sweep)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    tables = []
    for i in owned_chunks(config):
        path = _chunk_path(Path(out), variant, i)
        if not path.exists():
            raise ValueError(f"out: chunk {i} of {variant.name} is missing ({path}); run the sweep again to finish it")
        table = pq.read_table(path)
        if (table.schema.metadata or {}).get(b"nao_plan.sweep") != config.key().encode():
            raise ValueError(f"out: {path} belongs to another sweep")
        tables.append(table)
    return pa.concat_tables(tables)


def geometry_of(table) -> tuple[np.ndarray, np.ndarray]:
    """Each scenario's robot-to-ball distance (m) and the robot's angle around the ball (rad, [0, pi]) from the
    point behind it on the kick line: 0 behind the ball, pi between the ball and the target."""
    col = lambda name: table.column(name).to_numpy()
    dx, dy = col("robot_x") - col("ball_x"), col("robot_y") - col("ball_y")
    behind = np.arctan2(col("ball_y") - col("target_y"), col("ball_x") - col("target_x"))
    angle = np.abs((np.arctan2(dy, dx) - behind + np.pi) % (2 * np.pi) - np.pi)
    return np.hypot(dx, dy), angle


def _binned(values, found, depth, edges) -> dict:
    which = np.clip(np.digitize(values, edges) - 1, 0, len(edges) - 2)
    rate, length = [], []
    for b in range(len(edges) - 1):
        here = which == b
        rate.append(float(found[here].mean()) if here.any() else None)
        solved = here & found
        length.append(float(depth[solved].mean()) if solved.any() else None)
    return {"edges": [float(e) for e in edges], "solved_rate": rate, "mean_actions": length}


def summarise(table, config: SweepConfig, depth_limit: int) -> dict:
    """A variant's figures from its rows (`depth_limit`: its planner's depth)."""
    status = np.asarray(table.column("status").to_pylist())
    found = table.column("found").to_numpy(zero_copy_only=False)
    depth = table.column("depth").to_numpy(zero_copy_only=False)
    depth = np.where(found, np.nan_to_num(depth.astype(float)), 0).astype(int)
    duration = table.column("duration").to_numpy(zero_copy_only=False).astype(float)[found]
    distance, angle = geometry_of(table)
    high = max(config.robot_distance[1], float(distance.max()))
    return {
        "scenarios": len(status), "status": {name: int((status == name).sum()) for name in PlanBatch.STATUS_NAMES},
        "solved_rate": float(found.mean()),
        "depth_histogram": np.bincount(depth[found], minlength=depth_limit + 1).tolist(),
        "duration_s": ({"mean": float(duration.mean()), "p50": float(np.median(duration)),
                        "p95": float(np.percentile(duration, 95)), "max": float(duration.max())}
                       if found.any() else None),
        "nodes_expanded_mean": float(table.column("nodes_expanded").to_numpy().mean()),
        "falls": int(table.column("falls").to_numpy().sum()),
        "by_distance": _binned(distance, found, depth, np.linspace(config.robot_distance[0], high, BINS + 1)),
        "by_angle": _binned(angle, found, depth, np.linspace(0.0, np.pi, BINS + 1)),
    }


def summarise_physics(out, config: SweepConfig, variant: Variant) -> dict:
    """A variant's physics sample: its outcomes, and how often the kick sent the ball to the target, among all its
    runs and among those with a plan."""
    import pyarrow.parquet as pq

    from nao_plan.envs.nao import batch_replay, execute

    outcomes = execute.OUTCOMES if config.physics_check == "monitor" else batch_replay.OUTCOMES
    path = _physics_path(Path(out), variant)
    if not path.exists():
        raise ValueError(f"out: the physics sample of {variant.name} is missing ({path}); run the sweep again")
    table = pq.read_table(path)
    if (table.schema.metadata or {}).get(b"nao_plan.sweep") != config.key().encode():
        raise ValueError(f"out: {path} belongs to another sweep")
    outcome = np.asarray(table.column("outcome").to_pylist())
    scored = (outcome == "scored") & table.column("kicked_to_target").to_numpy(zero_copy_only=False)
    planned = table.column("planned_duration").is_valid().to_numpy(zero_copy_only=False)  # null: no plan found
    return {"runs": len(outcome), "outcomes": {o: int((outcome == o).sum()) for o in outcomes},
            "kicked_to_target_rate": float(scored.mean()),
            "with_a_plan": int(planned.sum()),
            "kicked_to_target_rate_with_a_plan": float(scored[planned].mean()) if planned.any() else None,
            "replans_mean": float(table.column("replans").to_numpy().mean())}


def machine() -> dict:
    import jaxlib
    import mujoco

    from importlib.metadata import version

    return {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(), "python": platform.python_version(),
            "versions": {"nao_plan": version("nao-plan"), "jax": jax.__version__, "jaxlib": jaxlib.__version__,
                         "numpy": np.__version__, "mujoco": mujoco.__version__},
            "devices": [str(d) for d in jax.devices()], "processes": jax.process_count(),
            "date": time.strftime("%Y-%m-%d %H:%M:%S")}


def _planning(out, config: SweepConfig, variant: Variant) -> dict:
    """Per process: the chunks, scenarios and planning seconds of a variant, from its chunks' metadata."""
    import pyarrow.parquet as pq

    processes = {}
    for i in owned_chunks(config):
        planned = json.loads(pq.read_schema(_chunk_path(Path(out), variant, i)).metadata[b"planned"])
        p = processes.setdefault(str(planned["process"]), {"chunks": 0, "scenarios": 0, "seconds": 0.0,
                                                          "devices": planned["devices"],
                                                          "chunk": planned.get("chunk")})
        p["chunks"] += 1
        p["scenarios"] += chunk_rows(config, i)
        p["seconds"] += planned["seconds"]
    return processes


def report(out, config: SweepConfig, phases: dict) -> dict:
    """summary.json, summary.md and sweep.png from every variant's chunks; `phases`: what `run` returned in this
    process."""
    from nao_plan.plotting import plot_sweep

    out = Path(out)
    clock = time.perf_counter()
    variants = {}
    for variant in config.variants():
        variants[variant.name] = summarise(read_variant(out, config, variant), config,
                                           config.planner_config(variant).depth)
        variants[variant.name]["planning"] = _planning(out, config, variant)
        if config.physics_sample:
            variants[variant.name]["physics"] = summarise_physics(out, config, variant)
    phases = dict(phases, summary=time.perf_counter() - clock)
    summary = {"config": config.to_dict(), "key": config.key(), "machine": machine(), "phases_s": phases,
               "variants": variants}
    plot_sweep(out / "sweep.png", variants, f"{config.n} scenarios (seed {config.seed}), {config.model} model")
    summary["phases_s"]["summary"] = time.perf_counter() - clock
    _write_atomic(out / "summary.json", lambda p: p.write_text(json.dumps(summary, indent=1) + "\n"))
    md = summary_markdown(summary)
    _write_atomic(out / "summary.md", lambda p: p.write_text(md))
    return summary


def summary_markdown(summary: dict) -> str:
    config, m = summary["config"], summary["machine"]
    s = config["scenarios"]
    lines = [f"{s['n']} random scenarios (seed {s['seed']}; the robot {s['robot_distance'][0]}-"
             f"{s['robot_distance'][1]} m from the ball, the target {s['target_distance'][0]}-"
             f"{s['target_distance'][1]} m from it), {config['model']} model, effects {config['effects']}, planner "
             f"settings {config['planner'] or 'the defaults'}; {m['date']}, {m['processor']}, {m['cpus']} CPUs, "
             f"{m['processes']} process(es), devices {', '.join(m['devices'])}; " + ", ".join(
                 f"{k} {v}" for k, v in m["versions"].items()) + ".", "",
             "| variant | planned | no_plan | truncated | a plan found | actions, mean "
             "| plan duration mean / p50 / p95 "
             "| planning: scenarios/s, per process |", "|---|---|---|---|---|---|---|---|"]
    for name, v in summary["variants"].items():
        n = v["scenarios"]
        hist = np.array(v["depth_histogram"])
        mean_actions = f"{(hist * np.arange(len(hist))).sum() / hist.sum():.2f}" if hist.sum() else "-"
        d = v["duration_s"]
        durations = f"{d['mean']:.2f} / {d['p50']:.2f} / {d['p95']:.2f} s" if d else "-"
        rate = "; ".join(f"{p['scenarios'] / p['seconds']:.3g} (process {i}: {p['scenarios']} in {p['seconds']:.2f} s)"
                         for i, p in v["planning"].items())
        lines.append(f"| {name} | " + " | ".join(f"{v['status'][k]} ({v['status'][k] / n:.1%})"
                                                  for k in PlanBatch.STATUS_NAMES)
                     + f" | {v['solved_rate']:.1%} | {mean_actions} | {durations} | {rate} |")
    if config["physics_sample"]:
        how = {"monitor": "MuJoCo's C engine with the monitor (re-planning where the world drifts from the plan)",
               "c": "MuJoCo's C engine, open loop (no monitor, no re-plan), as one batch",
               "mjx": "MJX, open loop (no monitor, no re-plan), as one batch"}[config.get("physics_check", "monitor")]
        lines += ["", f"Physics checks: each variant's plans of the first {config['physics_sample']} scenarios run in "
                  f"{how}.", "",
                  "| variant | kicked to the target | of those with a plan | outcomes | re-plans per run |",
                  "|---|---|---|---|---|"]
        for name, v in summary["variants"].items():
            ph = v["physics"]
            with_plan = ph["kicked_to_target_rate_with_a_plan"]
            outcomes = ", ".join(f"{o} {c}" for o, c in ph["outcomes"].items() if c)
            lines.append(f"| {name} | {ph['kicked_to_target_rate']:.1%} of {ph['runs']} | "
                         + (f"{with_plan:.1%} of {ph['with_a_plan']}" if with_plan is not None else "-")
                         + f" | {outcomes} | {ph['replans_mean']:.2f} |")
    phases = ", ".join(f"{k} {v:.2f} s" for k, v in summary["phases_s"].items())
    lines += ["", f"Time per phase (the summarising process, this run): {phases}."]
    return "\n".join(lines) + "\n"
