"""The planner's executions beside the reactive baseline's (`reactive`), on the same scenarios in the same physics:
what each scored, how often the robot fell, and how long each took to kick.

Every scenario counts for both: one the planner has no plan for is its `no_plan`, a failure, as a behaviour that
never kicks is the baseline's `gave_up`.  The times to kick are compared on the scenarios that both scored (paired),
and given for each over all it scored.
"""

from __future__ import annotations

import collections
import dataclasses
import math

import numpy as np

from nao_plan.envs.nao import reactive
from nao_plan.envs.nao.execute import OUTCOMES, Execution, execute
from nao_plan.planner import Planner
from nao_plan.scenario import ScenarioBatch

CONTENDERS = ("planner", "reactive")


@dataclasses.dataclass(frozen=True)
class Run:
    """One execution, as the comparison keeps it."""

    outcome: str  # `Execution.outcome`
    time_to_kick: float  # s; nan where no kick ended
    replans: int

    @classmethod
    def of(cls, execution: Execution) -> "Run":
        return cls(execution.outcome, float(execution.time_to_kick), execution.replans)


@dataclasses.dataclass(frozen=True)
class Summary:
    """One contender's runs summed up."""

    outcomes: dict[str, int]
    success_rate: float  # scored / scenarios
    time_to_kick_mean: float  # s, over its scored runs (nan if none)
    time_to_kick_p50: float


@dataclasses.dataclass(frozen=True)
class Comparison:
    runs: dict[str, tuple[Run, ...]]  # contender -> [n] runs, scenario by scenario
    summaries: dict[str, Summary]
    both_scored: int  # scenarios both contenders scored
    paired_time_to_kick: dict[str, float]  # contender -> mean s over the scenarios both scored (nan if none)
    # 1 - planner / reactive of the paired means: how much sooner the planner kicks (nan if none both scored)
    planner_time_saved: float


def summarise(runs: tuple[Run, ...]) -> Summary:
    counts = collections.Counter(r.outcome for r in runs)
    times = np.array([r.time_to_kick for r in runs if r.outcome == "scored" and math.isfinite(r.time_to_kick)])
    return Summary(outcomes={o: counts.get(o, 0) for o in OUTCOMES}, success_rate=counts.get("scored", 0) / len(runs),
                   time_to_kick_mean=float(times.mean()) if len(times) else math.nan,
                   time_to_kick_p50=float(np.median(times)) if len(times) else math.nan)


def compare(scenarios: ScenarioBatch, planner: Planner, params: reactive.ReactiveParams = reactive.ReactiveParams(),
            progress=None) -> Comparison:
    """Plan every scenario (one batch), execute each plan with `execute`'s monitor, run the reactive behaviour from
    the same start, and compare.  `progress()`: called after each scenario."""
    batch = planner.check(scenarios)
    plans = planner.plan_batch(batch)
    runs = {name: [] for name in CONTENDERS}
    radius = planner.config.tolerances.target_radius
    for i in range(len(batch)):
        scenario = batch[i]
        runs["planner"].append(Run.of(execute(scenario, plan=plans[i], planner=planner)))
        runs["reactive"].append(Run.of(reactive.run(scenario, params, target_radius=radius)))
        if progress is not None:
            progress()
    runs = {name: tuple(r) for name, r in runs.items()}
    both = [i for i in range(len(batch)) if all(runs[n][i].outcome == "scored"
                                                and math.isfinite(runs[n][i].time_to_kick) for n in CONTENDERS)]
    paired = {n: float(np.mean([runs[n][i].time_to_kick for i in both])) if both else math.nan for n in CONTENDERS}
    return Comparison(runs=runs, summaries={n: summarise(r) for n, r in runs.items()}, both_scored=len(both),
                      paired_time_to_kick=paired,
                      planner_time_saved=1 - paired["planner"] / paired["reactive"] if both else math.nan)
