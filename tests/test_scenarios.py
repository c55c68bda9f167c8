"""Scenario presets (Tables 6-8), the random generator (Sec. 6.1) and the JSON format (docs/model.md)."""

from __future__ import annotations

import copy
import dataclasses
import json
import re

import jax
import numpy as np
import pytest

from apaa_jax.env import scenario_io
from apaa_jax.env.params import EnvParams
from apaa_jax.env.scenario_io import (
    ScenarioError,
    load_scenario,
    params_from_dict,
    params_to_dict,
    resolve_scenario,
    save_scenario,
)
from apaa_jax.env.scenarios import (
    RandomScenarioConfig,
    make_scenario,
    paper_eddy_layout,
    paper_params,
    random_params,
    random_scenario,
)
from tests.trees import assert_trees_close, trees_close

# ---------------------------------------------------------------------------------------------
# Paper scenario: Tables 6-8 and docs/model.md, written out from the tables.

PAPER_SCENARIO = {
    "auv_pos": [[5, 1], [10, 3], [3, 6]],
    "auv_power": [5, 2, 2],
    "auv_speed": [1, 3, 3],
    "auv_energy": [600, 600, 600],
    "target_pos": [[5, 7], [4, 9], [6, 2], [8, 10], [2, 1]],
    "target_weight": [4, 2, 2, 3, 2],
    "target_emergency": [9.7894, 7.3135, 8.66, 7.3227, 8.405],
    "eddy_center": [[3, 3], [7, 7], [2, 8], [8, 2]],
    "eddy_strength": [1.0, -1.0, 0.8, -0.8],
    "eddy_coef": [[1.0, 1.0], [-1.0, -1.0], [0.8, 0.8], [-0.8, -0.8]],
}

PAPER_CONSTANTS = {
    "salvage_radius": 0.5,
    "collision_radius": 0.1,
    "drag": 3.425,
    "decay": 0.01,
    "region": 10.0,
    "dt": 1.0,
    "max_steps": 100,
    "core_radius": 1.0,
    "current_model": "vortex",
}


@pytest.mark.parametrize("field", list(PAPER_SCENARIO))
def test_paper_scenario_tables_6_7(field):
    got = np.asarray(getattr(paper_params().scenario, field))
    assert got.dtype == np.float32
    np.testing.assert_array_equal(got, np.asarray(PAPER_SCENARIO[field], np.float32))


@pytest.mark.parametrize("field", list(PAPER_CONSTANTS))
def test_paper_constants_table_8(field):
    assert getattr(paper_params(), field) == PAPER_CONSTANTS[field]


def test_paper_sizes_max_task_reward_and_overrides():
    p = paper_params()
    assert (p.num_auvs, p.num_targets, p.scenario.num_eddies) == (3, 5, 4)
    # docs/model.md: 3 AUVs x sum(e0) of Table 7 is the paper's "maximum task reward 125".
    assert 3 * float(np.sum(p.scenario.target_emergency)) == pytest.approx(124.5, abs=0.05)
    q = paper_params(decay=0.02, current_model="paper")
    assert (q.decay, q.current_model, q.drag) == (0.02, "paper", 3.425)
    assert_same_params(dataclasses.replace(q, decay=0.01, current_model="vortex"), p)


# ---------------------------------------------------------------------------------------------
# Random scenarios (Sec. 6.1, docs/model.md).

N_DRAWS = 256
RANGES = [  # field, low, high (docs/model.md / RandomScenarioConfig defaults)
    ("auv_pos", 0.0, 10.0),
    ("target_pos", 0.0, 10.0),
    ("eddy_center", 0.0, 10.0),
    ("target_weight", 2.0, 5.0),
    ("target_emergency", 7.0, 10.0),
    ("auv_power", 1.0, 4.0),
    ("auv_speed", 1.0, 3.0),
    ("eddy_strength", 0.5, 1.5),  # |G|
]


@pytest.fixture(scope="module")
def batch():
    keys = jax.random.split(jax.random.PRNGKey(0), N_DRAWS)
    return jax.jit(jax.vmap(random_scenario))(keys), keys


def test_random_is_jittable_and_vmappable(batch):
    sc, keys = batch
    shapes = {"auv_pos": (3, 2), "auv_speed": (3,), "auv_power": (3,), "auv_energy": (3,),
              "target_pos": (5, 2), "target_weight": (5,), "target_emergency": (5,),
              "eddy_center": (4, 2), "eddy_strength": (4,), "eddy_coef": (4, 2)}
    for name, shape in shapes.items():
        assert getattr(sc, name).shape == (N_DRAWS, *shape), name
        assert getattr(sc, name).dtype == np.float32, name
    # The batched, compiled draw equals the eager single draw. Within float32 rounding, not
    # bit for bit: they are different programs, and XLA may contract uniform's
    # ``u * (hi - lo) + lo`` into a fused multiply-add in one and not the other. A wrong key
    # (the neighbouring draw) is far outside that tolerance.
    for i in (0, 17):
        one = random_scenario(keys[i])
        assert_trees_close(jax.tree.map(lambda b, i=i: b[i], sc), one)
        assert not trees_close(jax.tree.map(lambda b, i=i: b[i + 1], sc), one)
    assert_trees_close(jax.jit(random_scenario)(keys[3]), random_scenario(keys[3]))


@pytest.mark.parametrize("field,lo,hi", RANGES, ids=[r[0] for r in RANGES])
def test_random_values_cover_their_range(batch, field, lo, hi):
    x = np.abs(np.asarray(getattr(batch[0], field)))
    assert np.all(np.isfinite(x))
    assert x.min() >= lo and x.max() <= hi
    span = hi - lo  # the draws fill the range rather than sit in a corner of it
    assert x.min() < lo + 0.05 * span and x.max() > hi - 0.05 * span


def test_random_fields_are_drawn_independently(batch):
    sc = batch[0]
    cols = [np.abs(getattr(sc, name)).reshape(N_DRAWS, -1)[:, :2] for name, _, _ in RANGES]
    cols.append(np.sign(np.asarray(sc.eddy_strength))[:, :2])
    corr = np.corrcoef(np.concatenate(cols, axis=1).T)
    assert np.max(np.abs(corr - np.eye(len(corr)))) < 0.3  # about 5 sigma for 256 draws


def test_random_energy_signs_and_coefficients(batch):
    sc = batch[0]
    np.testing.assert_array_equal(np.asarray(sc.auv_energy), 600.0)
    g = np.asarray(sc.eddy_strength)
    assert 0.35 < np.mean(g > 0) < 0.65 and np.all(g != 0)  # both signs, about half each
    np.testing.assert_array_equal(np.asarray(sc.eddy_coef), np.stack([g, g], axis=-1))


def test_random_keys_decide_the_scenario(batch):
    sc, keys = batch
    flat = np.asarray(sc.auv_pos).reshape(N_DRAWS, -1)
    assert len(np.unique(flat, axis=0)) == N_DRAWS
    a, b, a2 = random_scenario(keys[0]), random_scenario(keys[1]), random_scenario(keys[0])
    jax.tree.map(np.testing.assert_array_equal, a, a2)
    for name in ("auv_pos", "auv_speed", "auv_power", "target_pos", "target_weight",
                 "target_emergency", "eddy_center", "eddy_strength"):
        assert np.all(np.asarray(getattr(a, name)) != np.asarray(getattr(b, name))), name


def test_random_config_and_params():
    cfg = RandomScenarioConfig(num_auvs=2, num_targets=7, num_eddies=0, region=20.0)
    p = random_params(jax.random.PRNGKey(5), cfg, decay=0.05)
    assert (p.num_auvs, p.num_targets, p.scenario.num_eddies) == (2, 7, 0)
    assert (p.region, p.decay) == (20.0, 0.05)
    pos = np.concatenate([np.asarray(p.scenario.auv_pos), np.asarray(p.scenario.target_pos)])
    assert pos.min() >= 0 and pos.max() <= 20 and pos.max() > 10


# ---------------------------------------------------------------------------------------------
# JSON round trip and defaults.


def assert_same_params(a: EnvParams, b: EnvParams):
    for f in dataclasses.fields(EnvParams):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "scenario":
            for name in PAPER_SCENARIO:
                u, v = np.asarray(getattr(x, name)), np.asarray(getattr(y, name))
                assert u.dtype == v.dtype == np.float32, name
                np.testing.assert_array_equal(u, v, err_msg=name)
        else:
            assert x == y, f.name


ROUND_TRIP = {
    "paper": paper_params,
    "random": lambda: random_params(jax.random.PRNGKey(7)),
    "random_other": lambda: random_params(
        jax.random.PRNGKey(8), RandomScenarioConfig(num_auvs=4, num_eddies=1, region=12.5)),
    "paper_model": lambda: paper_params(current_model="paper", decay=0.02, max_steps=37, dt=0.5),
}


@pytest.mark.parametrize("name", list(ROUND_TRIP))
def test_json_round_trip_is_exact(tmp_path, name):
    p = ROUND_TRIP[name]()
    path = tmp_path / "scenario.json"
    save_scenario(path, p)
    q = load_scenario(path)
    assert_same_params(p, q)
    assert json.loads(path.read_text()) == params_to_dict(p) == params_to_dict(q)


def test_docstring_example_loads(tmp_path):
    example = scenario_io.__doc__.split("::", 1)[1].split("An eddy", 1)[0]
    path = tmp_path / "example.json"
    path.write_text(example)
    p = load_scenario(path)
    assert (p.num_auvs, p.num_targets, p.scenario.num_eddies) == (1, 1, 1)
    np.testing.assert_array_equal(np.asarray(p.scenario.auv_pos), [[5, 1]])
    np.testing.assert_array_equal(np.asarray(p.scenario.eddy_coef), [[1, 1]])
    assert_same_params(p, dataclasses.replace(p, **PAPER_CONSTANTS))


BASE = {  # a valid scenario with two of everything, so that index paths like auvs[1] exist
    "auvs": [
        {"pos": [5, 1], "speed": 1, "power": 5},
        {"pos": [10, 3], "speed": 3, "power": 2, "energy": 500},
    ],
    "targets": [
        {"pos": [5, 7], "weight": 4, "emergency": 9.7894},
        {"pos": [4, 9], "weight": 2, "emergency": 7.3135},
    ],
    "eddies": [
        {"center": [3, 3], "strength": 1.0},
        {"center": [7, 7], "strength": -0.8, "a": [0.5, -2.0]},
    ],
}


def test_defaults_energy_and_eddy_coefficient():
    p = params_from_dict(copy.deepcopy(BASE))
    defaults = EnvParams(scenario=None)
    for f in dataclasses.fields(EnvParams):
        if f.name != "scenario":
            assert getattr(p, f.name) == getattr(defaults, f.name), f.name
    assert p.current_model == "vortex" and p.max_steps == 100
    sc = p.scenario
    np.testing.assert_array_equal(np.asarray(sc.auv_energy), [600, 500])
    np.testing.assert_array_equal(np.asarray(sc.eddy_strength), np.float32([1.0, -0.8]))
    np.testing.assert_array_equal(np.asarray(sc.eddy_coef), np.float32([[1.0, 1.0], [0.5, -2.0]]))
    np.testing.assert_array_equal(np.asarray(sc.target_pos), [[5, 7], [4, 9]])


DELETE = object()


def mutated(*edits):
    """A deep copy of BASE with ``(path, value)`` edits; value DELETE removes the key."""
    data = copy.deepcopy(BASE)
    for path, value in edits:
        node = data
        for k in path[:-1]:
            node = node[k]
        if value is DELETE:
            del node[path[-1]]
        else:
            node[path[-1]] = value
    return data


ACCEPTED = [  # edits that stay valid, with what they must produce
    ((("current_model",), "paper"), lambda p: p.current_model, "paper"),
    ((("current_model",), "vortex"), lambda p: p.current_model, "vortex"),
    ((("max_steps",), 10.0), lambda p: (p.max_steps, type(p.max_steps)), (10, int)),
    ((("max_steps",), 1), lambda p: p.max_steps, 1),
    ((("decay",), 0), lambda p: p.decay, 0.0),
    ((("decay",), 1), lambda p: p.decay, 1.0),
    ((("drag",), 0), lambda p: p.drag, 0.0),
    ((("region",), 20), lambda p: p.region, 20.0),
    ((("eddies",), []), lambda p: p.scenario.eddy_coef.shape + p.scenario.eddy_center.shape,
     (0, 2, 0, 2)),
    ((("auvs", 0, "pos"), [0, 10]), lambda p: np.asarray(p.scenario.auv_pos).tolist(),
     [[0, 10], [10, 3]]),
    ((("eddies", 0, "strength"), 0), lambda p: np.asarray(p.scenario.eddy_coef)[0].tolist(),
     [0, 0]),
]


@pytest.mark.parametrize("edit,get,expected", ACCEPTED, ids=[str(a[0]) for a in ACCEPTED])
def test_accepted_values(edit, get, expected):
    assert get(params_from_dict(mutated(edit))) == expected


# ---------------------------------------------------------------------------------------------
# Validation: every error is a ScenarioError naming the field.

NAN, INF = float("nan"), float("inf")
INVALID = [
    # unknown keys
    (("bogus",), 1, "unknown field 'bogus'"),
    (("auvs", 1, "colour"), "red", "'auvs[1]' has unknown key 'colour'"),
    (("targets", 0, "size"), 1, "'targets[0]' has unknown key 'size'"),
    (("eddies", 1, "radius"), 1, "'eddies[1]' has unknown key 'radius'"),
    # missing or empty lists, missing entry keys
    (("auvs",), DELETE, "missing field 'auvs'"),
    (("targets",), DELETE, "missing field 'targets'"),
    (("eddies",), DELETE, "missing field 'eddies'"),
    (("auvs",), [], "'auvs' must hold at least one entry"),
    (("targets",), [], "'targets' must hold at least one entry"),
    (("auvs", 1, "speed"), DELETE, "'auvs[1].speed' is missing"),
    (("targets", 1, "weight"), DELETE, "'targets[1].weight' is missing"),
    (("eddies", 0, "center"), DELETE, "'eddies[0].center' is missing"),
    # non-positive values
    (("auvs", 1, "speed"), 0, "'auvs[1].speed' must be > 0"),
    (("auvs", 0, "speed"), -1.5, "'auvs[0].speed' must be > 0"),
    (("auvs", 1, "power"), 0, "'auvs[1].power' must be > 0"),
    (("auvs", 1, "energy"), 0, "'auvs[1].energy' must be > 0"),
    (("auvs", 0, "energy"), -600, "'auvs[0].energy' must be > 0"),
    (("targets", 1, "weight"), -2, "'targets[1].weight' must be > 0"),
    (("targets", 0, "emergency"), 0, "'targets[0].emergency' must be > 0"),
    (("region",), 0, "'region' must be > 0"),
    (("region",), -10, "'region' must be > 0"),
    (("dt",), 0, "'dt' must be > 0"),
    (("salvage_radius",), 0, "'salvage_radius' must be > 0"),
    (("collision_radius",), -0.1, "'collision_radius' must be > 0"),
    (("core_radius",), 0, "'core_radius' must be > 0"),
    # decay, drag
    (("decay",), -0.01, "'decay' must be in [0, 1]"),
    (("decay",), 1.5, "'decay' must be in [0, 1]"),
    (("drag",), -1, "'drag' must be >= 0"),
    # positions outside the region
    (("auvs", 1, "pos"), [10.5, 3], "'auvs[1].pos' must lie in the region"),
    (("targets", 0, "pos"), [-0.1, 2], "'targets[0].pos' must lie in the region"),
    (("eddies", 1, "center"), [3, 11], "'eddies[1].center' must lie in the region"),
    (("region",), 5, "'auvs[1].pos' must lie in the region [0, 5] x [0, 5]"),
    # NaN and inf in dict input
    (("auvs", 0, "speed"), NAN, "'auvs[0].speed' must be finite"),
    (("region",), INF, "'region' must be finite"),
    (("drag",), -INF, "'drag' must be finite"),
    (("targets", 0, "pos"), [1, NAN], "'targets[0].pos[1]' must be finite"),
    (("targets", 1, "emergency"), INF, "'targets[1].emergency' must be finite"),
    (("eddies", 0, "strength"), NAN, "'eddies[0].strength' must be finite"),
    (("eddies", 1, "a"), [INF, 1], "'eddies[1].a[0]' must be finite"),
    (("max_steps",), NAN, "'max_steps' must be an integer"),
    # wrong shapes and types
    (("auvs", 0, "pos"), [1, 2, 3], "'auvs[0].pos' must be a list of 2 numbers"),
    (("auvs", 0, "pos"), 5, "'auvs[0].pos' must be a list of 2 numbers"),
    (("targets", 1, "pos"), "4,9", "'targets[1].pos' must be a list of 2 numbers"),
    (("eddies", 1, "a"), [1], "'eddies[1].a' must be a list of 2 numbers"),
    (("auvs",), {"pos": [5, 1]}, "'auvs' must be a list"),
    (("eddies",), None, "'eddies' must be a list"),
    (("auvs", 0), [5, 1], "'auvs[0]' must be an object"),
    (("auvs", 0, "power"), "5", "'auvs[0].power' must be a number"),
    # booleans where numbers are expected
    (("auvs", 0, "speed"), True, "'auvs[0].speed' must be a number"),
    (("region",), True, "'region' must be a number"),
    (("targets", 0, "pos"), [True, 1], "'targets[0].pos[0]' must be a number"),
    (("eddies", 0, "strength"), False, "'eddies[0].strength' must be a number"),
    (("max_steps",), True, "'max_steps' must be an integer"),
    # max_steps and current_model
    (("max_steps",), 0, "'max_steps' must be an integer >= 1"),
    (("max_steps",), -3, "'max_steps' must be an integer >= 1"),
    (("max_steps",), 2.5, "'max_steps' must be an integer >= 1"),
    (("max_steps",), "10", "'max_steps' must be an integer >= 1"),
    (("current_model",), "lamb", "'current_model' must be one of ['vortex', 'paper']"),
    (("current_model",), "Vortex", "'current_model' must be one of"),
]


@pytest.mark.parametrize("path,value,message", INVALID, ids=[c[2] for c in INVALID])
def test_invalid_dict_raises_naming_the_field(path, value, message):
    with pytest.raises(ScenarioError, match=re.escape(message)):
        params_from_dict(mutated((path, value)))


def test_base_is_valid_and_non_object_rejected():
    assert params_from_dict(mutated()).num_auvs == 2  # so each INVALID case fails for its edit
    with pytest.raises(ScenarioError, match="must be a JSON object"):
        params_from_dict([BASE])


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity"])
@pytest.mark.parametrize("path,field", [
    (("auvs", 1, "speed"), "'auvs[1].speed' must be finite"),
    (("targets", 0, "pos", 0), "'targets[0].pos[0]' must be finite"),
    (("eddies", 1, "center", 1), "'eddies[1].center[1]' must be finite"),
    (("decay",), "'decay' must be finite"),
    (("max_steps",), "'max_steps' must be an integer"),
])
def test_non_finite_json_literals(tmp_path, literal, path, field):
    text = json.dumps(mutated((path, "@X@"))).replace('"@X@"', literal)
    assert literal in text and json.loads(text)  # Python's json reads these literals
    file = tmp_path / "bad.json"
    file.write_text(text)
    with pytest.raises(ScenarioError, match=re.escape(f"{file}: scenario field {field}")):
        load_scenario(file)


@pytest.mark.parametrize("content", [
    b"", b"{", b"{'auvs': []}", b'{"auvs": [1,]}', b"scenario", b"\xff\xfe\x00\x01binary",
])
def test_file_not_valid_json(tmp_path, content):
    file = tmp_path / "bad.json"
    file.write_bytes(content)
    with pytest.raises(ScenarioError, match="is not valid JSON"):
        load_scenario(file)


def test_missing_file_and_bad_spec(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read scenario file .*nope.json"):
        load_scenario(tmp_path / "nope.json")
    with pytest.raises(ScenarioError, match=re.escape(
            "--scenario must be 'paper', 'paper-eddies-K' (K >= 1), 'random' or an existing JSON "
            "file, got 'nonexistent.json'")):
        resolve_scenario("nonexistent.json")


def test_resolve_scenario(tmp_path):
    assert_same_params(resolve_scenario("paper"), paper_params())
    assert_same_params(resolve_scenario("random", seed=3), random_params(jax.random.PRNGKey(3)))
    cfg = RandomScenarioConfig(num_targets=2)
    assert resolve_scenario("random", seed=3, random_config=cfg).num_targets == 2
    file = tmp_path / "s.json"
    file.write_text(json.dumps(mutated((("decay",), 0.03))))
    p = resolve_scenario(str(file))
    assert p.decay == 0.03 and p.num_auvs == 2


def test_eddy_layouts_move_only_the_eddy_centres():
    paper = paper_params()
    assert_same_params(paper_eddy_layout(0), paper)
    one, two = paper_eddy_layout(1), paper_eddy_layout(2)
    for p in (one, two):
        c = np.asarray(p.scenario.eddy_center)
        assert c.shape == (4, 2) and np.all((c >= 0) & (c <= float(paper.region)))
        # Everything else is the paper's: the same params once the centres are put back.
        assert_same_params(p.replace(scenario=p.scenario.replace(
            eddy_center=paper.scenario.eddy_center)), paper)
    # The rule: uniform in [0, region]^2 from PRNGKey(K). Bit for bit: paper_eddy_layout
    # makes this very call (eager, the same shape, dtype and bounds), so the same program.
    np.testing.assert_array_equal(np.asarray(one.scenario.eddy_center), np.asarray(
        jax.random.uniform(jax.random.PRNGKey(1), (4, 2), minval=0.0, maxval=10.0)))
    assert not np.allclose(one.scenario.eddy_center, two.scenario.eddy_center)
    assert not np.allclose(one.scenario.eddy_center, paper.scenario.eddy_center)
    assert_same_params(resolve_scenario("paper-eddies-2"), two)
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="eddy layout must be an integer >= 0"):
            paper_eddy_layout(bad)
    for spec in ("paper-eddies-0", "paper-eddies-x", "paper-eddies-"):
        with pytest.raises(ScenarioError, match="needs an integer layout K >= 1"):
            resolve_scenario(spec)


def test_a_scenario_dicts_arrays_have_one_row_per_entity():
    # One target more than the paper's: every per-entity array has a row per entity.
    data = scenario_io.params_to_dict(paper_params())
    data["targets"] = data["targets"] + [dict(data["targets"][0], pos=[7.0, 8.0])]
    sc = scenario_io.params_from_dict(data).scenario
    n_m, n_e = len(data["targets"]), len(data["eddies"])
    assert sc.target_pos.shape == (n_m, 2) and sc.target_pos[-1].tolist() == [7.0, 8.0]
    assert sc.eddy_center.shape == (n_e, 2) and sc.eddy_coef.shape == (n_e, 2)


def test_an_unknown_entity_key_lists_the_allowed_ones_in_full():
    data = scenario_io.params_to_dict(paper_params())
    data["targets"][2] = dict(data["targets"][2], position=[1.0, 2.0])
    with pytest.raises(ScenarioError) as err:
        scenario_io.params_from_dict(data)
    assert str(err.value) == ("scenario field 'targets[2]' has unknown key 'position' (allowed: "
                              "pos, weight, emergency)")


def test_a_missing_extra_names_its_top_level_package_and_the_alternative():
    from apaa_jax.env import extras

    with pytest.raises(extras.MissingExtra) as err:
        extras.require("apaa_absent_pkg.sub", "ocean", "the thing", alternative="use X instead")
    assert err.value.name == "apaa_absent_pkg" and err.value.extra == "ocean"
    assert str(err.value) == ("the thing needs the 'apaa_absent_pkg' package, which is not "
                              f"installed; {extras.install_hint('ocean')}; use X instead")


def test_make_scenario_takes_one_eddy_as_a_scalar_and_stores_float32():
    """Integer inputs become float32, and a lone eddy's strength ``G`` may be a scalar: it is
    one eddy, ``eddy_strength`` of shape ``(1,)`` and ``eddy_coef`` ``[[G, G]]``."""
    s = make_scenario(auv_pos=[1, 2], auv_speed=[2], auv_power=[3], auv_energy=[600],
                      target_pos=[[4, 5], [6, 7]], target_weight=[1, 2],
                      target_emergency=[3, 1], eddy_center=[5, 5], eddy_strength=-0.5)
    assert s.eddy_strength.shape == (1,) and s.eddy_strength.tolist() == [-0.5]
    assert s.eddy_coef.tolist() == [[-0.5, -0.5]]
    # Its paper-model coefficients may come flat, ``[a_x, a_y]``.
    flat = make_scenario(auv_pos=[1, 2], auv_speed=[2], auv_power=[3], auv_energy=[600],
                         target_pos=[4, 5], target_weight=[1], target_emergency=[3],
                         eddy_center=[5, 5], eddy_strength=1.0, eddy_coef=[0.25, -0.5])
    assert flat.eddy_coef.tolist() == [[0.25, -0.5]]
    assert s.auv_pos.shape == (1, 2) and s.target_pos.shape == (2, 2)
    assert s.eddy_center.tolist() == [[5.0, 5.0]]
    for leaf in jax.tree.leaves(s):
        assert leaf.dtype == np.float32


def test_random_scenarios_span_their_ranges_and_draw_each_part_independently():
    """Over 2000 draws every part of a random scenario comes near both ends of its range
    (Sec. 6.1's generator: positions on ``[0, L]``, the rest on the config's ranges), most
    scenarios mix eddies of both signs, and no two parts are correlated: each is drawn from
    its own key."""
    config = RandomScenarioConfig()
    sc = jax.jit(jax.vmap(lambda k: random_scenario(k, config)))(
        jax.random.split(jax.random.PRNGKey(11), 2000))
    parts = {"auv_pos": (sc.auv_pos, (0.0, config.region)),
             "auv_speed": (sc.auv_speed, config.speed),
             "auv_power": (sc.auv_power, config.power),
             "target_pos": (sc.target_pos, (0.0, config.region)),
             "target_weight": (sc.target_weight, config.weight),
             "target_emergency": (sc.target_emergency, config.emergency),
             "eddy_center": (sc.eddy_center, (0.0, config.region)),
             "eddy_strength": (np.abs(sc.eddy_strength), config.strength)}
    for name, (x, (lo, hi)) in parts.items():
        x = np.asarray(x)
        assert lo <= x.min() < lo + 0.01 * (hi - lo), (name, x.min())
        assert hi - 0.01 * (hi - lo) < x.max() <= hi, (name, x.max())
    signs = np.sign(np.asarray(sc.eddy_strength))
    mixed = (signs.min(axis=1) < 0) & (signs.max(axis=1) > 0)
    assert abs(mixed.mean() - 7 / 8) < 0.05  # 4 eddies: all of one sign with p = 1/8
    firsts = np.stack([np.asarray(x).reshape(2000, -1)[:, 0] for x, _ in parts.values()]
                      + [signs[:, 0]])
    corr = np.corrcoef(firsts)
    off = corr[~np.eye(len(firsts), dtype=bool)]
    assert np.abs(off).max() < 0.1, corr.round(2)


def test_random_params_like_keeps_the_templates_sizes_region_and_constants():
    """A random scenario like a 2-AUV, 3-target, 1-eddy template on an 8 m region: the same
    sizes (the generator's defaults are 3, 5 and 4 on 10 m), positions inside 8 m, and the
    template's constants and static fields."""
    from apaa_jax.env.scenarios import random_config_like, random_params_like

    template = random_params(jax.random.PRNGKey(0), RandomScenarioConfig(
        num_auvs=2, num_targets=3, num_eddies=1, region=8.0), max_steps=40)
    assert random_config_like(template) == RandomScenarioConfig(
        num_auvs=2, num_targets=3, num_eddies=1, region=8.0)
    like = jax.vmap(lambda k: random_params_like(template, k))(
        jax.random.split(jax.random.PRNGKey(1), 200))
    sc = like.scenario
    assert sc.auv_pos.shape == (200, 2, 2) and sc.target_pos.shape == (200, 3, 2)
    assert sc.eddy_center.shape == (200, 1, 2) and sc.eddy_coef.shape == (200, 1, 2)
    for pos in (sc.auv_pos, sc.target_pos, sc.eddy_center):
        assert float(pos.max()) <= 8.0 and float(pos.max()) > 7.5
    assert like.max_steps == 40 and float(like.region[0]) == 8.0
