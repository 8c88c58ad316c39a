"""A sweep over the primitives themselves (`PlannerConfig.curve_radii`, `.quantum`): each variant planned with a table
of its own, analytic or calibrated in physics by the sweep.
(A file of its own, which a second worker can run beside the other sweep tests.)"""

import jax
import pyarrow.parquet as pq
import pytest

import nao_plan
from nao_plan import sweep
from nao_plan.sweep import SweepConfig


def _rows(out, variant):
    files = sorted((out / "chunks" / variant).glob("chunk_*.parquet"))
    return [row for f in files for row in pq.read_table(f).to_pylist()]


def test_a_grid_over_the_primitives_plans_each_variant_with_a_table_of_its_own(tmp_path, monkeypatch):
    """Curve radii and the quantum as grid keys: the analytic table is made for each variant's primitives (rows as
    planning them directly); the calibrated table, which lacks them, is refused before anything runs; with effects
    'calibrate' each variant's primitives are calibrated in physics once, planned with (its table's names are the
    variant's), and a resumed sweep reuses the table."""
    from nao_plan.envs.nao import calibrate

    config = SweepConfig(n=12, seed=5, effects="analytic", robot_distance=(0.3, 1.2),
                         planner=(("actions", "paper"), ("depth", 8)),
                         grid=(("curve_radii", ((0.5, 1.0, 1.5), (0.4, 0.8))), ("quantum", (1.0, 0.75))))
    assert [v.name for v in config.variants()] == [
        "curve_radii-0.5_1.0_1.5__quantum-1.0", "curve_radii-0.5_1.0_1.5__quantum-0.75",
        "curve_radii-0.4_0.8__quantum-1.0", "curve_radii-0.4_0.8__quantum-0.75"]
    out = tmp_path / "analytic"
    sweep.run(config, out)
    scenarios = nao_plan.random_scenarios(jax.random.key(5), 12, robot_distance=(0.3, 1.2))
    for variant in config.variants():
        names = config.planner_config(variant).action_names()
        plans = nao_plan.Planner(nao_plan.analytic_effects(names), config.planner_config(variant)).plan(scenarios)
        rows = _rows(out, variant.name)
        assert [r["status"] for r in rows] == [plans.STATUS_NAMES[s] for s in plans.status]
        assert [r["actions"] for r in rows] == [list(plans[i].actions) for i in range(12)]
        assert {a for r in rows for a in r["actions"]} <= set(names)
    assert any(a.endswith("_0.75s") for r in _rows(out, "curve_radii-0.4_0.8__quantum-0.75") for a in r["actions"])
    with pytest.raises(ValueError, match=r"curve_radii-0.4_0.8: effects \(nao\): actions: the effect table has no "
                                         r"primitive 'curve_left_0.4'.*or sweep with effects 'calibrate'"):
        SweepConfig(effects="nao", planner=(("actions", "paper_left"),), grid=(("curve_radii", ((0.4, 0.8),)),))
    with pytest.raises(ValueError, match="effects: must be a table .* where actions is None"):
        SweepConfig(effects="calibrate", planner=(("actions", None),))
    with pytest.raises(ValueError, match="calibration_rollouts: must be left out where no variant's effects"):
        SweepConfig(calibration_rollouts=4)
    assert "calibration_rollouts" not in SweepConfig().to_dict()  # a sweep of before keeps its key

    calibrated = SweepConfig(n=6, seed=5, effects="calibrate", calibration_rollouts=3, rows_per_chunk=6,
                             planner=(("actions", "paper_left"), ("depth", 6), ("curve_radii", (0.8,))))
    out = tmp_path / "calibrated"
    phases = sweep.run(calibrated, out)
    table = nao_plan.EffectModel.load(out / "tables" / "base.json")
    assert table.names == ("straight", "curve_left_0.8", "turn_left", "kick") and table.after is not None
    assert dict(table.provenance)["variant"] == "base" and phases["calibrate"] > 0
    plans = nao_plan.Planner(table, calibrated.planner_config(calibrated.variants()[0])).plan(
        nao_plan.random_scenarios(jax.random.key(5), 6))
    assert [r["actions"] for r in _rows(out, "base")] == [list(plans[i].actions) for i in range(6)]

    def no_second_calibration(*args, **kwargs):
        raise AssertionError("the variant's table was calibrated again")

    monkeypatch.setattr(calibrate, "calibrated_table", no_second_calibration)
    for chunk in (out / "chunks" / "base").glob("*.parquet"):
        chunk.unlink()
    sweep.run(calibrated, out)
    assert [r["actions"] for r in _rows(out, "base")] == [list(plans[i].actions) for i in range(6)]
