"""The paper's recursive search compiled (C, `compiled_iddfs.c`): the search a soccer-agent developer would write
instead of the vectorised one, and the benchmark's peer.

The model is `nao_plan.reference`'s (effect table with its sequels, schema, tolerances, obstacles, the two-way
reading, aimed kicks), in double precision; the answers are the reference's (tested).  It prunes by one of
`BOUNDS`:

- ``none``: the reference's search, every node up to the optimal depth;
- ``simple``: what a user writes first: the distance from the robot to the ball beyond the kick's reach over the
  longest step, the turn still needed (the long way round where every primitive turns one way) over the largest
  turn, plus the kick;
- ``project``: this project's bounds (`nao_plan.layered.bound.actions_to_go`: the step LP with the travel cone,
  the planning-graph level, the tabulated walks of `cost_to_go`), as the planner with the same `SearchOptions`
  uses them, and a branch and bound on the tabulated seconds within a depth.

The C file is compiled on first use with the system's C compiler (`$CC`, else `cc`) into the cache folder of
`cost_to_go.cache_dir()`, keyed by its source; one scenario runs on one thread, a batch over `threads` threads.
"""

from __future__ import annotations

import concurrent.futures
import ctypes
import dataclasses
import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from nao_plan import layered
from nao_plan.effects import EffectModel
from nao_plan.layered import bound as bound_lib
from nao_plan.layered.cost_to_go import cache_dir, of_table
from nao_plan.layered.table import path_poses
from nao_plan.propositions import NAMES, Tolerances
from nao_plan.scenario import ScenarioBatch, as_batch
from nao_plan.schema import ANY, Schema

BOUNDS = ("none", "simple", "project")
MAX_DEPTH = 32  # compiled_iddfs.c's MAX_DEPTH: the deepest plan it holds
SOURCE = Path(__file__).with_name("compiled_iddfs.c")
_KEPT, _ANY = -1, 2  # compiled_iddfs.c's KEPT and ANY

_i32, _f64, _P = ctypes.c_int32, ctypes.c_double, ctypes.POINTER


class _Model(ctypes.Structure):
    """compiled_iddfs.c's `Model`, field for field."""

    _fields_ = [(n, _i32) for n in ("actions", "rows", "samples")] + [
        (n, _P(_f64)) for n in ("mean", "duration", "kick", "kick_sd", "path")] + [
        (n, _P(_i32)) for n in ("is_kick", "turn_side", "next_row", "pre", "eff")] + [
        (n, _i32) for n in ("turn_towards", "aim_target")] + [
        (n, _f64) for n in ("kick_near", "kick_far", "kick_half_width", "heading", "target_radius",
                            "goal_probability", "robot_radius", "ball_radius", "ball_clearance", "kick_centre",
                            "kick_disc", "tie_seconds", "tie_metres")] + [
        (n, _i32) for n in ("bound", "kick_needs_ball", "kick_needs_heading")] + [
        (n, _f64) for n in ("reach", "longest_step", "largest_turn")] + [
        (n, _i32) for n in ("time_bound", "cone_bound", "graphplan_bound", "table_bound", "vertices")] + [
        ("step_dual", _P(_f64)), ("can_move", _i32), ("can_turn", _i32)] + [
        (n, _f64) for n in ("turn_sign", "cone_low", "cone_high")] + [
        ("goal_level", _i32 * 8)] + [(n, _i32) for n in ("table_rows", "table_headings", "table_cells")] + [
        (n, _f64) for n in ("table_extent", "kick_seconds")] + [
        ("table_steps", _P(ctypes.c_int8)), ("table_seconds", _P(ctypes.c_float))]


class NoCompiler(RuntimeError):
    """No C compiler could build compiled_iddfs.c."""


@functools.cache
def library() -> ctypes.CDLL:
    """compiled_iddfs.c built (once per source and compiler, kept in the cache folder) and loaded."""
    compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not compiler:
        raise NoCompiler("compiled_iddfs: no C compiler found (set CC, or install cc/gcc)")
    flags = ["-O3", "-shared", "-fPIC", "-std=c99", "-D_DEFAULT_SOURCE"]
    source = SOURCE.read_bytes()
    key = hashlib.sha256(source + repr((compiler, flags)).encode()).hexdigest()[:16]
    folder = cache_dir() or Path(tempfile.gettempdir()) / "nao_plan"
    path = folder / f"compiled_iddfs_{key}.so"
    if not path.exists():
        folder.mkdir(parents=True, exist_ok=True)
        # Built aside and renamed: processes building it at once never load half a file.
        with tempfile.NamedTemporaryFile(dir=folder, suffix=".so", delete=False) as f:
            built = Path(f.name)
        run = subprocess.run([compiler, *flags, "-o", str(built), str(SOURCE), "-lm"], capture_output=True, text=True)
        if run.returncode != 0:
            built.unlink(missing_ok=True)
            raise NoCompiler(f"compiled_iddfs: {compiler} could not build {SOURCE.name}: {run.stderr.strip()}")
        os.replace(built, path)
    lib = ctypes.CDLL(str(path))
    pointers = [_P(_f64)] * 4 + [_i32, _P(_i32), _i32, _P(_i32), _P(_i32), _P(_f64), _P(_f64), _P(_i32),
                                 _P(ctypes.c_int64)]
    lib.plan_range.argtypes = [_P(_Model), _i32, _i32] + pointers
    lib.plan_range.restype = ctypes.c_int
    return lib


@dataclasses.dataclass(frozen=True)
class CompiledPlans:
    """A batch's answers, N scenarios."""

    found: np.ndarray  # [N] bool
    depth: np.ndarray  # [N] int32 actions in the plan (the depth limit if none)
    duration: np.ndarray  # [N] s (inf if none)
    miss: np.ndarray  # [N] m, the predicted ball's distance from the target (inf if none)
    actions: np.ndarray  # [N, D] int32 action indices, -1 beyond the plan
    nodes: np.ndarray  # [N] int64 nodes visited over all the deepening iterations


def _pointer(array: np.ndarray, ctype):
    return array.ctypes.data_as(_P(ctype))


def _codes(values: dict, absent: int) -> list[int]:
    """A row's literals as compiled_iddfs.c reads them: 0, 1, ANY, or `absent` for a proposition not named."""
    return [absent if p not in values else _ANY if values[p] is ANY else int(bool(values[p])) for p in NAMES]


class CompiledIDDFS:
    """Iterative deepening over the model of `Reference(effects, schema, tolerances, turn_towards)`, compiled."""

    def __init__(self, effects: EffectModel, schema: Schema, tolerances: Tolerances = Tolerances(),
                 turn_towards: bool = False, bound: str = "simple", options: layered.SearchOptions | None = None):
        """`options`: the `project` bound's switches (`time_bound`, `cone_bound`, `graphplan_bound`,
        `table_bound`; default: all on); its tolerances must be `tolerances`."""
        if bound not in BOUNDS:
            raise ValueError(f"bound: must be one of {BOUNDS} (got {bound!r})")
        options = layered.SearchOptions(tolerances=tolerances) if options is None else options
        if options.tolerances != tolerances:
            raise ValueError(f"options.tolerances: must be `tolerances` {tolerances} (got {options.tolerances})")
        self.effects, self.schema, self.tolerances, self.bound = effects, schema, tolerances, bound
        self.library = library()
        source = effects if effects.after is None else effects.after
        rows = 1 if effects.after is None else effects.num_actions + 1
        a = effects.num_actions
        f64 = lambda v: np.ascontiguousarray(v, np.float64)
        i32 = lambda v: np.ascontiguousarray(v, np.int32)
        mean = f64(np.asarray(source.mean).reshape(rows, a, 3))
        kinds = effects.kinds
        turning = [k in ("curve", "turn") for k in kinds]
        schema_rows = [schema.row(k) for k in kinds]
        kick_pre = dict(schema.row("kick").pre)
        # Kept alive with the model that points into them.
        self._arrays = dict(
            mean=mean, duration=f64(np.asarray(source.duration).reshape(rows, a)),
            kick=f64(np.asarray(source.kick).reshape(rows, a, 2)),
            kick_sd=f64(np.sqrt(np.asarray(source.kick_cov)[..., 1, 1]).reshape(rows, a)),
            path=f64(path_poses(mean)),
            is_kick=i32([k == "kick" for k in kinds]),
            turn_side=i32([int(np.sign(m)) if t else 0 for t, m in zip(turning, effects.mean[:, 2])]),
            next_row=i32([effects.row(n) for n in effects.names]),
            pre=i32([_codes(dict(r.pre), _KEPT) for r in schema_rows]),
            eff=i32([_codes(dict(r.eff), _KEPT) for r in schema_rows]))
        samples = self._arrays["path"].shape[2]
        walking = np.array([k != "kick" for k in kinds])
        reach = bound_lib.Reach.of_table(effects)
        model = _Model(actions=a, rows=rows, samples=samples, turn_towards=int(turn_towards),
                       aim_target=int(effects.kick_aim == "target"), bound=BOUNDS.index(bound),
                       kick_needs_ball=int(kick_pre.get("HaBall") is True),
                       kick_needs_heading=int(kick_pre.get("BallDir") is True),
                       tie_seconds=layered.TIE_SECONDS, tie_metres=layered.TIE_METRES,
                       **{f: float(getattr(tolerances, f)) for f in (
                           "kick_near", "kick_far", "kick_half_width", "heading", "target_radius", "goal_probability",
                           "robot_radius", "ball_radius", "ball_clearance", "kick_centre", "kick_disc")})
        for name in ("mean", "duration", "kick", "kick_sd", "path"):
            setattr(model, name, _pointer(self._arrays[name], _f64))
        for name in ("is_kick", "turn_side", "next_row", "pre", "eff"):
            setattr(model, name, _pointer(self._arrays[name], _i32))
        turn = np.abs(reach.turn).max(1) if walking.any() else np.zeros(0)
        made = bound_lib.make_bound(reach, schema, kinds)
        model.turn_sign = float(made.turn_sign)
        # The simple bound: the farthest ball a kick pose holds, the longest step, the largest turn.
        model.reach = float(np.hypot(tolerances.kick_far, tolerances.kick_half_width))
        model.longest_step = float(reach.step.max()) if walking.any() else 0.0
        model.largest_turn = float(turn.max()) if walking.any() else 0.0
        if bound == "project":
            self._project(model, made, options, tolerances)
        self.model = model

    def _project(self, model: _Model, made: bound_lib.Bound, options: layered.SearchOptions,
                 tolerances: Tolerances) -> None:
        """The `project` bound's constants: `make_bound`'s, and the table of `cost_to_go` where the options use it."""
        dual = np.ascontiguousarray(made.step_dual, np.float64)
        self._arrays["step_dual"] = dual
        pruning = options.pruning
        model.time_bound, model.cone_bound = int(pruning.time_bound), int(pruning.cone_bound)
        model.graphplan_bound = int(pruning.graphplan_bound)
        model.vertices, model.step_dual = len(dual), _pointer(dual, _f64)
        model.can_move, model.can_turn = int(made.can_move), int(made.can_turn)
        model.cone_low, model.cone_high = (float(v) for v in made.travel_cone)
        for i, level in enumerate(np.asarray(made.goal_level)):
            model.goal_level[i] = int(level)
        kick_pre = dict(self.schema.row("kick").pre)
        table = (of_table(self.effects, tolerances, turn_towards=bool(model.turn_towards), schema=self.schema)
                 if pruning.table_bound else None)
        # The table counts the walks up to a kick pose: a bound only if the kick needs the ball in the zone, aligned.
        if table is not None and kick_pre.get("HaBall") is True and kick_pre.get("BallDir") is True:
            steps = np.ascontiguousarray(table.steps, np.int8)
            seconds = np.ascontiguousarray(table.seconds, np.float32)
            self._arrays.update(table_steps=steps, table_seconds=seconds)
            model.table_bound = 1
            model.table_rows, model.table_headings, model.table_cells = (int(n) for n in steps.shape[:3])
            model.table_extent, model.kick_seconds = float(table.extent), float(table.kick_seconds)
            model.table_steps, model.table_seconds = _pointer(steps, ctypes.c_int8), _pointer(seconds, ctypes.c_float)

    @classmethod
    def of_planner(cls, planner, bound: str = "simple") -> "CompiledIDDFS":
        """The peer of a `Planner`: its table, schema, tolerances, reading and (for `project`) bounds."""
        return cls(planner.effects, planner.schema, planner.config.tolerances, planner.options.turn_towards, bound,
                   planner.options)

    def plan(self, scenarios, max_depth: int = 10, previous: str | None = None, threads: int = 1) -> CompiledPlans:
        """Every scenario planned to at most `max_depth` actions, `previous` the primitive the robot is doing (None:
        standing), the batch split over `threads` threads."""
        if not (isinstance(max_depth, (int, np.integer)) and 0 <= max_depth <= MAX_DEPTH):
            raise ValueError(f"max_depth: must be an integer in [0, {MAX_DEPTH}] (got {max_depth!r})")
        if not (isinstance(threads, (int, np.integer)) and threads >= 1):
            raise ValueError(f"threads: must be an integer >= 1 (got {threads!r})")
        batch: ScenarioBatch = as_batch(scenarios)
        n = len(batch.robot)
        f64 = lambda v: np.ascontiguousarray(v, np.float64)
        robot, ball, target, obstacles = (f64(getattr(batch, f)) for f in ("robot", "ball", "target", "obstacles"))
        start = np.full(n, self.effects.row(previous), np.int32)
        found, depth, actions = np.zeros(n, np.int32), np.zeros(n, np.int32), np.full((n, max_depth), -1, np.int32)
        duration, miss, nodes = np.zeros(n), np.zeros(n), np.zeros(n, np.int64)
        args = [_pointer(robot, _f64), _pointer(ball, _f64), _pointer(target, _f64), _pointer(obstacles, _f64),
                obstacles.shape[1], _pointer(start, _i32), max_depth, _pointer(found, _i32), _pointer(depth, _i32),
                _pointer(duration, _f64), _pointer(miss, _f64), _pointer(actions, _i32),
                _pointer(nodes, ctypes.c_int64)]
        model = ctypes.byref(self.model)
        call = lambda lo, hi: self.library.plan_range(model, lo, hi, *args)
        if threads == 1 or n < 2:
            call(0, n)
        else:
            # Small slices handed out in turn: a deep scenario costs a thousand shallow ones.
            step = max(1, n // (threads * 16))
            with concurrent.futures.ThreadPoolExecutor(threads) as pool:
                list(pool.map(lambda lo: call(lo, min(lo + step, n)), range(0, n, step)))
        return CompiledPlans(found.astype(bool), depth, duration, miss, actions, nodes)
