"""Generated bad input (Hypothesis) against the one-line-error contract: every bad scenario, setting, effect file,
command line and `execute` argument is refused before anything is traced, with one line (a `ValueError`, or the
command line's exit status 2) that names what was wrong; nothing else escapes, nothing bad is accepted.

The examples are drawn deterministically (`derandomize`), so that a CI run is reproducible; together the tests
below draw more than 5 000 of them (`EXAMPLES`).
"""

import contextlib
import io
import json
import math

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import nao_plan
from nao_plan import cli
from nao_plan.envs import Monitor, execute
from nao_plan.envs.nao import reactive

EXAMPLES = {"scenario": 1500, "batch": 600, "config": 1000, "effects": 800, "cli": 500, "execute": 300,
            "random": 400}
GOOD = nao_plan.Scenario(robot=(-1.0, 0.0, 0.0), ball=(0.0, 0.0), target=(4.0, 0.0))
PLANNER = nao_plan.Planner("analytic")  # checks without compiling anything


def _settings(kind: str):
    return settings(max_examples=EXAMPLES[kind], deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


def refused(call, *names) -> str:
    """`call()` raises one ValueError whose one-line message names one of `names`."""
    with pytest.raises(ValueError) as err:
        call()
    message = str(err.value)
    assert "\n" not in message and len(message) <= 600, message
    assert any(name in message for name in names), (names, message)
    return message


# -- bad values ---------------------------------------------------------------------------------------------------

non_finite = st.sampled_from([math.nan, math.inf, -math.inf])
huge = st.floats(min_value=3.5e38, max_value=1e308) | st.floats(min_value=-1e308, max_value=-3.5e38)
not_a_number = st.one_of(st.booleans(), st.none(), st.text(max_size=4), st.complex_numbers(min_magnitude=1e-3,
                         allow_nan=False, allow_infinity=False), st.lists(st.integers(), max_size=2),
                         st.dictionaries(st.text(max_size=2), st.integers(), max_size=1))
off_field_x = st.floats(min_value=10.51, max_value=1e30) | st.floats(min_value=-1e30, max_value=-10.51)
off_field_y = st.floats(min_value=7.01, max_value=1e30) | st.floats(min_value=-1e30, max_value=-7.01)
on_field = st.tuples(st.floats(-10.0, 10.0), st.floats(-6.5, 6.5))


@st.composite
def bad_point(draw, size: int):
    """A point of `size` numbers with something wrong: a bad component, the wrong length, or not a sequence."""
    kind = draw(st.sampled_from(["component", "length", "scalar", "string"]))
    point = [0.5] * size
    if kind == "component":
        point[draw(st.integers(0, size - 1))] = draw(non_finite | huge | not_a_number)
        return tuple(point)
    if kind == "length":
        return tuple([0.5] * draw(st.sampled_from([0, 1, size + 1, size + 3])))
    if kind == "scalar":
        return draw(st.floats(allow_nan=True) | st.none() | st.booleans())
    return draw(st.text(min_size=1, max_size=6))


@st.composite
def off_field_point(draw):
    x, y = draw(on_field)
    if draw(st.booleans()):
        return draw(off_field_x), y
    return x, draw(off_field_y)


# -- scenarios ----------------------------------------------------------------------------------------------------

@_settings("scenario")
@given(st.sampled_from(["robot", "ball", "target", "obstacle"]), st.data())
def test_a_bad_scenario_is_refused_naming_its_field(field, data):
    values = {"robot": (-1.0, 0.0, 0.0), "ball": (0.0, 0.0), "target": (4.0, 0.0), "obstacles": ()}
    kind = data.draw(st.sampled_from(["bad", "off_field"]))
    if field == "obstacle":
        obstacle = data.draw(bad_point(3)) if kind == "bad" else (*data.draw(off_field_point()), 0.5)
        if kind == "bad" and data.draw(st.booleans()):
            obstacle = (2.0, 2.0, data.draw(st.sampled_from([0.0, -1.0, 5.5, 1e9, math.nan])))
        values["obstacles"] = (obstacle,)
        names = ("obstacles[0]",)
    else:
        if kind == "bad":
            values[field] = data.draw(bad_point(3 if field == "robot" else 2))
        else:
            point = data.draw(off_field_point())
            values[field] = (*point, 0.0) if field == "robot" else point
        names = (field,)
    refused(lambda: PLANNER.check(nao_plan.Scenario(**values)), *names)


@_settings("scenario")
@given(st.sampled_from(["on_ball", "in_target"]), st.floats(0.0, 2 * math.pi), st.floats(0.0, 0.99))
def test_a_scenario_that_cannot_start_is_refused(kind, angle, fraction):
    """A robot standing on the ball, a ball already in the target."""
    if kind == "on_ball":
        r = fraction * 0.09
        scenario = nao_plan.Scenario(robot=(r * math.cos(angle), r * math.sin(angle), 0.0), ball=(0.0, 0.0),
                                     target=(4.0, 0.0))
        refused(lambda: PLANNER.check(scenario), "ball: must lie outside the robot")
    else:
        r = fraction * PLANNER.config.tolerances.target_radius
        scenario = nao_plan.Scenario(robot=(-1.0, 0.0, 0.0), ball=(0.0, 0.0),
                                     target=(r * math.cos(angle), r * math.sin(angle)))
        refused(lambda: PLANNER.check(scenario), "target: must be more than target_radius")


@_settings("batch")
@given(st.sampled_from(["robot", "ball", "target", "obstacles"]),
       st.sampled_from(["complex", "bool", "object", "string", "shape", "huge"]), st.integers(1, 4))
def test_a_bad_array_is_refused_naming_its_field(field, kind, n):
    arrays = {"robot": np.zeros((n, 3)), "ball": np.ones((n, 2)), "target": np.full((n, 2), 4.0),
              "obstacles": np.zeros((n, 0, 3))}
    shape = arrays[field].shape if field != "obstacles" else (n, 1, 3)
    arrays[field] = {"complex": lambda: np.ones(shape, complex), "bool": lambda: np.ones(shape, bool),
                     "object": lambda: np.full(shape, None), "string": lambda: np.full(shape, "1"),
                     "shape": lambda: np.ones((n, 5) if field != "obstacles" else (n, 2)),
                     "huge": lambda: np.full(shape, 1e39)}[kind]()
    refused(lambda: PLANNER.check(nao_plan.ScenarioBatch(**arrays)), field)


@pytest.mark.parametrize("scenarios", [None, 3, "scenario", [], [GOOD, "x"], {"robot": (0, 0, 0)}])
def test_what_is_not_a_scenario_is_refused(scenarios):
    refused(lambda: nao_plan.plan(scenarios, "analytic"), "scenarios")


def test_a_huge_heading_plans_as_the_same_heading_wrapped():
    """Headings are wrapped in float64 before the float32 search: 1e6 rad plans as 1e6 mod 2 pi does."""
    wrapped = math.remainder(1e6, 2 * math.pi)
    big = nao_plan.Scenario(robot=(-1.5, 0.5, 1e6), ball=(0.0, 0.0), target=(4.0, 0.0))
    same = nao_plan.Scenario(robot=(-1.5, 0.5, wrapped), ball=(0.0, 0.0), target=(4.0, 0.0))
    assert abs(PLANNER.check(big).robot[0, 2] - wrapped) < 1e-6
    a, b = PLANNER.plan(big), PLANNER.plan(same)
    assert a.actions == b.actions and a.duration == b.duration


# -- settings -----------------------------------------------------------------------------------------------------

bad_integer = st.one_of(st.integers(max_value=0), st.integers(min_value=1 << 21), st.floats(allow_nan=True),
                        st.booleans(), st.none(), st.text(max_size=3))
bad_positive = st.one_of(st.floats(max_value=0.0), non_finite, st.booleans(), st.none(), st.text(max_size=3),
                         st.complex_numbers(min_magnitude=1e-3, allow_nan=False, allow_infinity=False))
SETTINGS = {
    "PlannerConfig": (nao_plan.PlannerConfig, {"depth": bad_integer, "capacity": bad_integer,
                                               "chunk": bad_integer.filter(lambda v: v is not None),
                                               "pool": bad_integer.filter(lambda v: v is not None and v != 0),
                                               "probe": bad_integer.filter(lambda v: v is not None and v != 0),
                                               "actions": st.sampled_from(["bogus", ("straight", "jump"), 7, ""]),
                                               "schema": st.sampled_from(["bogus", 3, ""]),
                                               "tolerances": st.sampled_from(["strict", 1, None, {}]),
                                               "field": st.sampled_from(["fifa", 21.0, None, ()]),
                                               "pruning": st.sampled_from([{"time_bound": False}, None, True, ()]),
                                               "curve_radii": st.sampled_from([(), (0.1,), (1.0, 1.0), "0.5", 0.5,
                                                                               (math.nan,), (5.0,), (True,)]),
                                               "quantum": bad_positive.filter(lambda v: v is not None) | st.floats(
                                                   min_value=4.01, max_value=1e9)}),
    "Tolerances": (nao_plan.Tolerances, {name: bad_positive for name in
                                          ("kick_far", "kick_half_width", "target_radius")}
                   | {"heading": bad_positive | st.floats(min_value=math.pi, max_value=1e9),
                      "goal_probability": st.floats(min_value=1.0, max_value=10.0) | non_finite}),
    "Field": (nao_plan.Field, {"length": bad_positive, "width": bad_positive}),
    "Pruning": (nao_plan.Pruning, {"time_bound": st.sampled_from(["yes", 1, None, 0.5]),
                                   "table_bound": st.sampled_from(["no", 0, None]),
                                   "dedup_cell": st.sampled_from([(0.0, 1e-3), (1e-3,), "1mm", (math.inf, 1e-3),
                                                                  (True, 1e-3), 1e-3])}),
    "Monitor": (Monitor, {name: bad_positive for name in ("ball_moved", "position_drift", "heading_drift",
                                                           "approach_seconds", "max_replans", "max_seconds")}),
    "ReactiveParams": (reactive.ReactiveParams, {name: bad_positive for name in ("forward", "side", "turn",
                                                                                "clearance", "position_gain")}),
}


@_settings("config")
@given(st.sampled_from(sorted(SETTINGS)), st.data())
def test_a_bad_setting_is_refused_naming_it(kind, data):
    cls, fields = SETTINGS[kind]
    name = data.draw(st.sampled_from(sorted(fields)))
    value = data.draw(fields[name])
    if cls is nao_plan.PlannerConfig:  # primitive names are checked against the table a planner is built with
        refused(lambda: nao_plan.Planner("analytic", cls(**{name: value})), name)
    else:
        refused(lambda: cls(**{name: value}), name)


# -- effect files -------------------------------------------------------------------------------------------------

TABLE = json.loads(json.dumps(nao_plan.analytic_effects(nao_plan.action_set("paper")).to_json()))
json_junk = st.one_of(st.none(), st.booleans(), st.integers(-10 ** 40, 10 ** 40), st.floats(allow_nan=False),
                      st.text(max_size=6), st.lists(st.integers(-3, 3), max_size=4),
                      st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, prefix + (i,))


PATHS = [p for p in _paths(TABLE) if p]


@_settings("effects")
@given(st.sampled_from(PATHS), st.sampled_from(["replace", "delete"]), json_junk)
def test_a_mangled_effect_file_loads_or_is_refused_in_one_line(tmp_path_factory, path, how, junk):
    """Any value anywhere in a table replaced by junk, or removed: it loads (the junk was valid) or one line says
    what is wrong; no other exception."""
    doc = json.loads(json.dumps(TABLE))
    node = doc
    for key in path[:-1]:
        node = node[key]
    if how == "delete" and isinstance(node, dict):
        del node[path[-1]]
    else:
        node[path[-1]] = junk
    file = tmp_path_factory.getbasetemp() / "mangled.json"
    file.write_text(json.dumps(doc))
    try:
        nao_plan.EffectModel.load(file)
    except ValueError as err:
        assert "\n" not in str(err) and len(str(err)) <= 600, str(err)


# -- the command line ---------------------------------------------------------------------------------------------

FLAGS = {"--robot": st.sampled_from(["nan,0,0", "1,2", "a,b,c", "1e39,0,0", "30,0,0", "", "1,,2", "inf,0,0"]),
         "--ball": st.sampled_from(["0", "0,0,0", "x,y", "0,8", "nan,0", "-11,0"]),
         "--target": st.sampled_from(["0,0", "0.5,0", "100,0", "1,2,3", ""]),
         "--obstacle": st.sampled_from(["-1,0,0.5", "2,2,0", "2,2,-1", "2,2,9", "40,0,1", "1,2"]),
         "--depth": st.sampled_from(["0", "-1", "25", "1000", "x", "1.5"]),
         "--capacity": st.sampled_from(["0", "-5", "70000", "y", "2.5"]),
         "--pool": st.sampled_from(["-1", "99999999", "z", "2.5"]),
         "--probe": st.sampled_from(["-1", "99999999", "z", ""]),
         "--actions": st.sampled_from(["bogus", "", "PAPER"]),
         "--schema": st.sampled_from(["bogus", ""]),
         "--effects": st.sampled_from(["", "bogus", "/nonexistent.json", "/dev/null"])}
GOOD_ARGS = {"--robot": "-1,0,0", "--ball": "0,0", "--target": "4,0"}


@_settings("cli")
@given(st.sampled_from(sorted(FLAGS)), st.data())
def test_a_bad_command_line_exits_2_with_one_error_line(flag, data):
    values = dict(GOOD_ARGS)
    values[flag] = data.draw(FLAGS[flag])
    argv = ["plan"] + [item for pair in values.items() for item in pair]
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = cli.main(argv)
        except SystemExit as exit_:  # argparse refuses a malformed flag itself
            code = exit_.code
    printed = err.getvalue()
    assert code == 2 and "Traceback" not in printed, (argv, printed)
    errors = [line for line in printed.splitlines() if "error" in line]
    assert len(errors) == 1, (argv, printed)


# -- execute's arguments ------------------------------------------------------------------------------------------

@_settings("execute")
@given(st.sampled_from(["plan", "move_ball", "model", "planner"]), st.data())
def test_bad_execute_arguments_are_refused_before_any_physics(argument, data):
    kwargs = {"planner": PLANNER}
    if argument == "plan":
        kwargs["plan"] = data.draw(st.one_of(st.text(max_size=5), st.integers(), st.lists(st.integers(), max_size=2),
                                             st.just(object())))
    elif argument == "move_ball":
        kwargs["move_ball"] = data.draw(st.one_of(
            st.tuples(st.floats(max_value=-1e-3) | non_finite, on_field),
            st.tuples(st.floats(0, 5), off_field_point()),
            st.tuples(st.floats(0, 5), bad_point(2)), st.floats(allow_nan=True), st.text(max_size=3)))
    elif argument == "model":
        kwargs = {"model": data.draw(st.text(max_size=6).filter(lambda t: t not in ("table", "physics")))}
    else:
        refused(lambda: execute(BATCH, planner=PLANNER), "scenario")  # a batch: execute runs one scenario
        return
    refused(lambda: execute(GOOD, **kwargs), argument)


def _key():
    return jax.random.key(0)


BATCH = nao_plan.random_scenarios(_key(), 2)


# -- random scenarios ---------------------------------------------------------------------------------------------

@_settings("random")
@given(st.sampled_from(["n", "key", "robot_distance", "target_distance", "ball_margin"]), st.data())
def test_bad_random_scenario_arguments_are_refused_naming_them(argument, data):
    kwargs = {"key": _key(), "n": 3}
    bad = {"n": st.one_of(st.integers(max_value=0), st.floats(allow_nan=True), st.booleans(), st.none(),
                          st.text(max_size=2)),
           "key": st.one_of(st.integers(), st.none(), st.text(max_size=2), st.floats(allow_nan=True)),
           "robot_distance": st.one_of(st.tuples(st.floats(max_value=-1e-3), st.floats(0, 5)),
                                       st.tuples(st.floats(2, 5), st.floats(0, 1.9)),
                                       st.tuples(st.floats(0, 1), non_finite), st.text(max_size=3), st.none(),
                                       st.tuples(st.floats(0, 1))),
           "ball_margin": st.one_of(st.floats(max_value=-1e-3), st.floats(min_value=7.0, max_value=1e9), non_finite)}
    bad["target_distance"] = bad["robot_distance"]
    kwargs[argument] = data.draw(bad[argument])
    refused(lambda: nao_plan.random_scenarios(**kwargs), argument)
