"""The tuning machinery: the cross-entropy method, and the kick's tuning script end to end on a tiny budget."""

import importlib
import json
from pathlib import Path

import numpy as np
import pytest

from nao_plan.envs import cem
from nao_plan.envs.nao import calibrate, kick, rollouts

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"


def _script(name: str, monkeypatch):
    """An experiment script as a module, importable by name (the C engine's worker processes import it)."""
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    return importlib.import_module(name)


def _quadratic(values, generation):
    scores = -((values["a"] - 0.3) ** 2 + (values["b"] + 0.5) ** 2)
    return scores, {"a": values["a"]}, {}


def test_the_cross_entropy_method_finds_an_optimum_and_repeats_itself():
    search = {"a": (0.0, 1.0), "b": (-1.0, 1.0)}
    runs = [cem.cross_entropy(_quadratic, search, {"a": 0.9, "b": 0.9}, np.random.default_rng(7), population=32,
                              generations=15) for _ in range(2)]
    assert abs(runs[0].values["a"] - 0.3) < 0.03 and abs(runs[0].values["b"] + 0.5) < 0.03
    assert runs[0].values == runs[1].values and len(runs[0].history) == 15
    with pytest.raises(ValueError, match="population >= 2"):
        cem.cross_entropy(_quadratic, search, {"a": 0.5, "b": 0.0}, np.random.default_rng(0), 1, 1)


@pytest.mark.parametrize("engine", ["c", pytest.param("mjx", marks=pytest.mark.slow)])
def test_tune_kick_writes_loadable_parameters_with_provenance(engine, tmp_path, monkeypatch):
    tune_kick = _script("tune_kick", monkeypatch)
    out = tmp_path / "kick_params.json"
    tune_kick.main(["--engine", engine, "--population", "2", "--generations", "1", "--seconds", "1.5",
                    "--out", str(out)])
    params = kick.load_params(out)
    kick.check(params)
    written = json.loads(out.read_text())
    provenance = written["provenance"]
    # The provenance says what ran, and its score is the one the run measured for these parameters.
    assert provenance["engine"] == engine and provenance["script"] == "experiments/tune_kick.py"
    assert (provenance["population"], provenance["generations"], provenance["rollout_seconds"]) == (2, 1, 1.5)
    assert len(provenance["history"]) == 1 and provenance["history"][0]["best_score"] == provenance["score"]
    assert np.isfinite(provenance["score"]) and set(provenance["measured"]) <= set(provenance["history"][0])
    # Every searched parameter lies in its range; the others are the starting values.
    base = kick.default_params()._asdict()
    for name, value in written["params"].items():
        if name in tune_kick.SEARCH:
            low, high = tune_kick.SEARCH[name]
            assert low - 1e-5 <= value <= high + 1e-5, name
        else:
            assert value == pytest.approx(base[name], abs=1e-5), name


def test_tune_kick_after_walks_scores_the_kick_primitive_as_plans_run_it(tmp_path, monkeypatch):
    tune_kick = _script("tune_kick", monkeypatch)
    out = tmp_path / "kick_params.json"
    tune_kick.main(["--starts", "walks", "--population", "2", "--generations", "1", "--kicks", "2",
                    "--out", str(out)])
    provenance = json.loads(out.read_text())["provenance"]
    assert provenance["starts"] == "walks" and provenance["kicks"] == 2 and provenance["engine"] == "c"
    assert provenance["kick_zone"]["kick_near"] == tune_kick.kick_zone().kick_near
    assert np.isfinite(provenance["score"]) and provenance["measured"]["distance"] > 1.0
    kick.load_params(out)
    with pytest.raises(SystemExit):
        tune_kick.main(["--starts", "walks", "--engine", "mjx", "--out", str(out)])


def test_a_kick_for_each_robot_is_the_engines_one_kick_robot_by_robot(monkeypatch):
    """The C engine with a kick per robot (a tuner's population in one batch) runs each robot as an engine with that
    robot's kick for all would."""
    tune_kick = _script("tune_kick", monkeypatch)
    jobs = tune_kick.walk_in_jobs(1, seed=3)
    shipped = kick.default_params()
    weak = shipped._replace(reach=0.06, swing_time=0.15)
    both = kick.KickParams(*(np.array([a, b], np.float32) for a, b in zip(shipped, weak)))
    each = tune_kick.walk_in_kicks(both, jobs)
    engine = rollouts.CEngine(kick_params=shipped)
    try:
        alone = calibrate.run(jobs, engine)[0]
    finally:
        engine.close()
    assert not alone["fell"] and not alone["missed"]
    assert each["roll"][0, 0] == pytest.approx(alone["kick"][0], abs=1e-6)
    assert each["duration"][0, 0] == pytest.approx(alone["duration"])
    assert each["roll"][1, 0] != pytest.approx(each["roll"][0, 0], abs=0.05)  # the weaker kick is its own
    engine = rollouts.CEngine(kick_params=both)
    try:
        three = engine.standing(np.zeros((3, 3)), np.full((3, 2), 5.0))
        with pytest.raises(ValueError, match="one per robot needs 3"):
            engine.tick(three, np.zeros((3, 4)))
    finally:
        engine.close()
