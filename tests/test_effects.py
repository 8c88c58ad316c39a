import dataclasses
import math

import numpy as np
import pytest

import nao_plan
from nao_plan.effects import PRIMITIVES, EffectModel, analytic_effects, displacement_twist, twist_displacement


def test_paper_action_sets_have_branching_six():
    """The one-way reading: six primitives.  The two-way reading: each curve and the turn both ways, of which the
    rule of `TURNING_TOWARDS` leaves one way at each node, so six apply there too."""
    left = analytic_effects("paper_left")
    assert left.num_actions == 6 and left.kinds.count("curve") == 3 and left.kinds.count("kick") == 1
    both = analytic_effects("paper")
    assert both.num_actions == 10 and both.kinds.count("curve") == 6 and both.kinds.count("turn") == 2
    assert nao_plan.effects.turns_towards("paper") and not nao_plan.effects.turns_towards("paper_left")
    assert not nao_plan.effects.turns_towards(nao_plan.ACTION_SETS["paper"])  # names alone: no rule


def test_straight_walk_is_the_papers_0_6_m_per_second():
    e = analytic_effects(["straight", "kick"])
    np.testing.assert_allclose(e.mean[0], [0.6, 0.0, 0.0])
    assert e.duration[0] == 1.0


@pytest.mark.parametrize("name,radius", [("curve_left_0.5", 0.5), ("curve_left_1.0", 1.0), ("curve_right_1.5", 1.5)])
def test_curves_follow_their_radius(name, radius):
    e = analytic_effects([name, "kick"])
    dx, dy, dth = e.mean[0]
    # On a circle of radius r: dx = r sin(dth), |dy| = r (1 - cos(dth)).
    assert math.isclose(dx, radius * math.sin(abs(dth)), rel_tol=1e-9)
    assert math.isclose(abs(dy), radius * (1 - math.cos(dth)), rel_tol=1e-9)
    assert math.copysign(1, dy) == math.copysign(1, dth)


def test_twist_log_inverts_exp():
    for delta in ([0.3, 0.1, 0.7], [0.5, 0.0, 0.0], [0.0, 0.0, -1.0], [0.2, -0.3, -0.4]):
        np.testing.assert_allclose(twist_displacement(*displacement_twist(np.array(delta)), 1.0), delta, atol=1e-12)


def test_save_load_roundtrip(tmp_path):
    e = analytic_effects("full")
    e.save(tmp_path / "effects.json")
    back = EffectModel.load(tmp_path / "effects.json")
    assert back.names == e.names and back.kinds == e.kinds and back.provenance == e.provenance
    for field in ("duration", "mean", "cov", "fall_rate", "kick", "kick_cov"):
        np.testing.assert_array_equal(getattr(back, field), getattr(e, field))


def _table(**change):
    data = analytic_effects("paper_left").to_json()
    for i, p in enumerate(data["primitives"]):
        p.update({k: v[i] if isinstance(v, list) and len(v) == 6 else v for k, v in change.items()})
    return data


@pytest.mark.parametrize("change,field", [
    (dict(mean=[[0.1, 0.0]] * 6), "effects.mean"),
    (dict(duration=[1.0, 1.0, -1.0, 1.0, 1.0, 1.0]), "effects.duration"),
    (dict(fall_rate=[0.0, 0.0, 1.5, 0.0, 0.0, 0.0]), "effects.fall_rate"),
    (dict(mean=[[float("nan"), 0.0, 0.0]] * 6), "effects.mean"),
    (dict(cov=[[[1.0, 2.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]] * 6), "effects.cov"),
    (dict(kind="hop"), "effects.kinds"),
    (dict(duration=[1e300] * 6), "effects.duration: must be in"),  # (0, 60] s
    (dict(mean=[[1e39, 0.0, 0.0]] * 6), "effects.mean[..., :2]: must be within 25 m"),
    (dict(cov=[[[1e39, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]] * 6), "effects.cov: must be entries within"),
])
def test_malformed_table_names_the_field(change, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.").replace("[", r"\[")):
        EffectModel.from_json(_table(**change))


def test_table_without_kick_is_refused():
    with pytest.raises(ValueError, match="kick"):
        analytic_effects(["straight", "turn_left"])


def test_wrong_format_is_refused():
    with pytest.raises(ValueError, match="effects.format"):
        EffectModel.from_json({"format": "something/2", "primitives": []})


def test_unknown_action_names_are_refused():
    with pytest.raises(ValueError, match="actions"):
        analytic_effects(["straight", "moonwalk", "kick"])
    with pytest.raises(ValueError, match="action"):
        nao_plan.Planner(config=nao_plan.PlannerConfig(actions=("straight", "moonwalk", "kick")))
    with pytest.raises(ValueError, match="actions"):
        nao_plan.PlannerConfig(actions="everything")


def test_every_primitive_has_a_kind_the_relaxed_schema_covers():
    kinds = {s.kind for s in PRIMITIVES.values()}
    for k in kinds:
        nao_plan.RELAXED.row(k)


def _with_sequels(effects: EffectModel) -> EffectModel:
    """`effects` with made-up sequels: each primitive walks (1 + row / 10) times its mean after row's predecessor;
    a kick's row, as every kick's, is the standing row."""
    from nao_plan.effects import Sequels

    a = effects.num_actions
    scale = 1 + np.arange(a + 1) / 10
    kicks = [i for i, k in enumerate(effects.kinds) if k == "kick"]
    scale[kicks] = scale[a]
    mean = scale[:, None, None] * effects.mean[None]
    mean[..., 2] = np.clip(mean[..., 2], -3.0, 3.0)
    duration = np.broadcast_to(effects.duration, (a + 1, a)).copy()
    kick = np.broadcast_to(effects.kick, (a + 1, a, 2)).copy()
    return dataclasses.replace(effects, after=Sequels(mean=mean, cov=np.zeros((a + 1, a, 3, 3)), duration=duration,
                                                      kick=kick, kick_cov=np.zeros((a + 1, a, 2, 2))))


def test_sequels_round_trip_and_select_their_rows(tmp_path):
    e = _with_sequels(analytic_effects("full"))
    e.save(tmp_path / "effects.json")
    back = EffectModel.load(tmp_path / "effects.json")
    for field in ("mean", "cov", "duration", "kick", "kick_cov"):
        np.testing.assert_array_equal(getattr(back.after, field), getattr(e.after, field))
    sub = back.select(("turn_left", "straight", "kick"))
    t, s = e.index("turn_left"), e.index("straight")
    # Rows: turn_left, straight, kick (= standing), standing; columns in the selected order.
    np.testing.assert_array_equal(sub.after.mean[0, 1], e.after.mean[t, s])
    np.testing.assert_array_equal(sub.after.mean[1, 0], e.after.mean[s, t])
    np.testing.assert_array_equal(sub.after.mean[3, 1], e.after.mean[e.num_actions, s])
    np.testing.assert_array_equal(sub.after.mean[2], sub.after.mean[3])
    assert sub.row(None) == sub.row("standing") == sub.row("kick") == 3 and sub.row("straight") == 1
    np.testing.assert_array_equal(sub.means()[1], sub.after.mean[:, 1])


def test_a_table_without_sequels_still_loads(tmp_path):
    data = analytic_effects("paper_left").to_json()
    data["format"] = "nao_plan.effects/1"
    back = EffectModel.from_json(data)
    assert back.after is None and back.means().shape == (6, 1, 3)


def test_the_kick_aim_round_trips_and_older_formats_kick_along_the_heading(tmp_path):
    aimed = dataclasses.replace(analytic_effects("paper_left"), kick_aim="target")
    aimed.save(tmp_path / "effects.json")
    assert EffectModel.load(tmp_path / "effects.json").kick_aim == "target"
    data = aimed.to_json()
    data["format"] = "nao_plan.effects/2"  # before the aim: its kicks went along the heading
    assert EffectModel.from_json(data).kick_aim == "heading"
    for bad in ("goal", None):
        data = aimed.to_json()
        data["kick_aim"] = bad
        with pytest.raises(ValueError, match="effects.kick_aim: must be one of"):
            EffectModel.from_json(data)


@pytest.mark.parametrize("change,field", [
    (lambda p: p[0].pop("after"), r"effects\.primitives\[\]\.after"),
    (lambda p: p[1]["after"].pop("standing"), r"effects\.primitives\[1\]\.after"),
    (lambda p: p[2]["after"]["straight"].update(mean=[0.1, 0.0]), r"effects\.primitives\[2\]\.after\.straight\.mean"),
    (lambda p: p[0]["after"]["standing"].update(duration=-1.0), r"effects\.after\.duration"),
    (lambda p: p[0]["after"]["standing"].update(mean=[0.1, 0.0, 4.0]), r"effects\.after\.mean"),
])
def test_malformed_sequels_name_the_field(change, field):
    data = _with_sequels(analytic_effects("paper_left")).to_json()
    change(data["primitives"])
    with pytest.raises(ValueError, match=field):
        EffectModel.from_json(data)


@pytest.mark.parametrize("text,field", [
    ('{"format": "nao_plan.effects/3", "kick_aim": "heading", "primitives": [1, 2]}', r"effects\.primitives\[0\]"),
    ("[" * 100_000 + "]" * 100_000, "nests its JSON too deeply"),
    ("not json", "is not JSON"),
])
def test_hostile_files_get_one_line_naming_what_is_wrong(tmp_path, text, field):
    path = tmp_path / "effects.json"
    path.write_text(text)
    with pytest.raises(ValueError, match=field):
        EffectModel.load(path)


def test_names_and_provenance_must_be_what_they_say_and_big_files_are_refused(tmp_path, monkeypatch):
    data = analytic_effects("paper_left").to_json()
    data["primitives"][0]["name"] = ["straight"]
    with pytest.raises(ValueError, match="effects.names: must be strings"):
        EffectModel.from_json(data)
    data = analytic_effects("paper_left").to_json()
    data["provenance"] = ["a list"]
    with pytest.raises(ValueError, match="effects.provenance: must be an object"):
        EffectModel.from_json(data)
    analytic_effects("paper_left").save(tmp_path / "effects.json")
    monkeypatch.setattr(nao_plan.effects, "MAX_FILE_BYTES", 1000)
    with pytest.raises(ValueError, match="effects: must be a file of at most"):
        EffectModel.load(tmp_path / "effects.json")
    data = analytic_effects("paper_left").to_json()
    data["primitives"][0]["kind"] = "x" * 100_000
    with pytest.raises(ValueError, match=r"\.\.\. \(100002 characters\)\)$"):  # a long value, cut short
        EffectModel.from_json(data)


def test_varied_primitives_are_what_their_names_say():
    """A curve of another radius follows its circle at the speed of the line through the tabulated curves' speeds;
    a walk held for another time goes as far as its twist takes it in that time; the names of `PRIMITIVES` keep
    their meaning; a name that says nothing known is refused, saying why."""
    assert nao_plan.primitive("curve_left_1.0") == PRIMITIVES["curve_left_1.0"]
    curve = nao_plan.primitive("curve_right_0.8")
    assert curve.kind == "curve" and math.isclose(curve.forward / -curve.turn, 0.8)
    assert PRIMITIVES["curve_right_0.5"].forward < curve.forward < PRIMITIVES["curve_right_1.0"].forward
    e = analytic_effects(["straight_0.25s", "curve_left_0.8", "curve_left_0.8_2.0s", "kick"])
    assert e.names[0] == "straight_0.25s" and e.duration.tolist() == [0.25, 1.0, 2.0, 1.0]
    np.testing.assert_allclose(e.mean[0], [0.15, 0.0, 0.0])
    dx, dy, dth = e.mean[1]
    assert math.isclose(dx, 0.8 * math.sin(dth), rel_tol=1e-9) and math.isclose(dy, 0.8 * (1 - math.cos(dth)),
                                                                                    rel_tol=1e-9)
    assert math.isclose(e.mean[2, 2], 2 * dth)
    for bad, message in [("kick_0.5s", "a kick is not held"), ("straight_9s", r"seconds in \[0.1, 4\] \(got 9\)"),
                         ("curve_left_0.1", "unknown name"), ("curve_up_1.0", "unknown name"),
                         ("straight_-1s", "unknown name"), ("curve_left_nan", "unknown name"),
                         ("straight_1e1s", "unknown name"), (3, "must be a name")]:
        with pytest.raises(ValueError, match=message):
            nao_plan.primitive(bad)


def test_vary_gives_an_action_set_other_curve_radii_and_another_quantum():
    paper = nao_plan.ACTION_SETS["paper"]
    assert nao_plan.vary(paper) == paper and nao_plan.vary(paper, quantum=1.0) == paper
    assert nao_plan.vary(paper, (0.4, 0.8)) == ("straight", "curve_left_0.4", "curve_right_0.4", "curve_left_0.8",
                                                "curve_right_0.8", "turn_left", "turn_right", "kick")
    assert nao_plan.vary(nao_plan.ACTION_SETS["paper_left"], (2.0,), 0.5) == (
        "straight_0.5s", "curve_left_2.0_0.5s", "turn_left_0.5s", "kick")
    assert nao_plan.vary(("straight_half", "kick"), quantum=0.5) == ("straight_half_0.25s", "kick")
    with pytest.raises(ValueError, match="curve_radii: the actions .* have no curve"):
        nao_plan.vary(("straight", "kick"), (1.0,))


def test_a_planner_of_varied_primitives_plans_with_them_and_runs_them():
    """The analytic table is made for a variation's primitives (the paper's two-way reading kept); a table that
    lacks them, the calibrated one, is refused by name, as are variations that mean nothing; the motion
    controller runs a varied primitive's twist."""
    from nao_plan.envs.nao import motion

    config = nao_plan.PlannerConfig(actions="paper", curve_radii=(0.4, 0.8, 1.2), quantum=0.5)
    planner = nao_plan.Planner("analytic", config)
    assert planner.effects.names == config.action_names() and planner.options.turn_towards
    plan = planner.plan(nao_plan.Scenario(robot=(-1.0, 0.5, 0.0), ball=(0.0, 0.0), target=(4.0, 0.0)))
    assert plan.found and {s.action for s in plan.steps} <= set(config.action_names())
    assert all(s.duration == 0.5 for s in plan.steps if s.action != "kick")
    curve = nao_plan.primitive("curve_left_0.8")
    np.testing.assert_allclose(motion.primitive_action("curve_left_0.8_0.5s"), [curve.forward, 0.0, curve.turn, 0.0],
                               rtol=1e-6)
    with pytest.raises(ValueError, match="actions: the effect table has no primitive 'curve_left_0.4'"):
        nao_plan.Planner("nao", nao_plan.PlannerConfig(curve_radii=(0.4,)))
    for fields, message in [({"quantum": 0.05}, r"quantum: primitive: 'straight_0.05s'"),
                            ({"quantum": -1.0}, "quantum: must be None or a factor > 0"),
                            ({"curve_radii": (1.0, 1.0)}, "curve_radii: must be None or distinct radii"),
                            ({"curve_radii": (5.0,)}, r"curve_radii: must be None or distinct radii in \[0.3, 3\]"),
                            ({"actions": None, "curve_radii": (1.0,)}, "curve_radii: varies an action set"),
                            ({"actions": ("straight", "kick"), "curve_radii": (1.0,)}, "curve_radii: the actions")]:
        with pytest.raises(ValueError, match=message):
            nao_plan.PlannerConfig(**fields)
