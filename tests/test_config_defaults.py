"""Each default is stated once: TrainConfig holds the amendment's and the learners' own
configs as its sections (no field re-declared, no mapping table), and the learners read them."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import json
import re
from pathlib import Path

import pytest

from apaa_jax.amendment import config as amendment_config_module
from apaa_jax.amendment.config import AmendmentConfig
from apaa_jax.learners import defaults
from apaa_jax.learners.defaults import DQNConfig, PERConfig, PPOConfig
from apaa_jax.training import config as config_module
from apaa_jax.training.config import GeneralistConfig, PaperConfig, TrainConfig

PKG = Path(config_module.__file__).resolve().parents[1]


def _defaults(cls) -> dict:
    return {f.name: f.default for f in dataclasses.fields(cls)}


def _default_nodes(source: str, class_name: str) -> dict:
    """``field -> AST node of its default`` in the class ``class_name`` of ``source``."""
    tree = ast.parse(source)
    cls = next(n for n in ast.walk(tree) if isinstance(n, ast.ClassDef) and n.name == class_name)
    return {n.target.id: n.value for n in cls.body
            if isinstance(n, ast.AnnAssign) and n.value is not None}


def test_the_sections_are_the_learners_own_configs():
    assert config_module.SECTIONS == {"dqn": DQNConfig, "per": PERConfig, "ppo": PPOConfig,
                                      "amendment": AmendmentConfig, "paper": PaperConfig,
                                      "generalist": GeneralistConfig}
    config = TrainConfig()
    for name, cls in config_module.SECTIONS.items():
        assert getattr(config, name) == cls()
        assert TrainConfig.__dataclass_fields__[name].type in (cls.__name__, cls)
    # TrainConfig's own body declares the run fields and the sections, no section field.
    own = set(_default_nodes(inspect.getsource(config_module), "TrainConfig"))
    section_fields = {f.name for cls in config_module.SECTIONS.values()
                      for f in dataclasses.fields(cls)}
    assert not own & (section_fields | set(config_module.SHORT_NAMES)), own & section_fields


def test_short_names_cover_every_section_field_once():
    paths = list(config_module.SHORT_NAMES.values())
    assert len(set(paths)) == len(paths)
    assert set(paths) == {(sec, f.name) for sec, cls in config_module.SECTIONS.items()
                          for f in dataclasses.fields(cls)}
    run = {f.name for f in dataclasses.fields(TrainConfig)} - set(config_module.SECTIONS)
    assert not run & set(config_module.SHORT_NAMES)
    # The names these fields had before the sections, spelled out by hand.
    for short, path in {"ppo_lambda": ("ppo", "lam"), "ppo_clip": ("ppo", "clip"),
                        "per_beta_episodes": ("per", "beta_episodes"),
                        "eps_min": ("dqn", "eps_min"),
                        "apaa_terms": ("amendment", "terms"), "apaa_key": ("amendment", "key"),
                        "apam_renormalize": ("amendment", "renormalize"),
                        "episodes": ("paper", "episodes"), "tsm_size": ("amendment", "tsm_size"),
                        "learn_iterations": ("generalist", "learn_iterations")}.items():
        assert config_module.SHORT_NAMES[short] == path


def test_a_field_is_set_by_short_name_section_path_or_old_name():
    a = TrainConfig(algo="ppo", ppo_clip=0.3, episodes=40, num_envs=4)
    b = TrainConfig(algo="ppo", ppo=PPOConfig(clip=0.3), paper=PaperConfig(episodes=40),
                    num_envs=4)
    c = TrainConfig(algo="ppo", num_envs=4, **{"ppo.clip": 0.3, "paper.episodes": 40})
    assert a == b == c and hash(a) == hash(b)
    assert (a.ppo.clip, a.paper.episodes, a.get("ppo_clip"), a.get("paper.episodes")) == (
        0.3, 40, 0.3, 40)
    # dataclasses.replace takes short names on top of the sections it copies.
    d = dataclasses.replace(a, ppo_epochs=2)
    assert (d.ppo.clip, d.ppo.epochs, d.paper.episodes) == (0.3, 2, 40)
    assert a.with_overrides(["ppo.clip=0.25", "episodes=8"]).flat()["ppo_clip"] == 0.25
    g = TrainConfig(network="attention", interface="macro", algo="ppo", ppo_iterations=7)
    assert g.generalist.learn_iterations == 7  # the old name reads as the new
    with pytest.raises(ValueError, match="unknown config field 'ppo.bogus'"):
        TrainConfig(**{"ppo.bogus": 1})
    with pytest.raises(ValueError, match="config section 'ppo' must be a PPOConfig"):
        TrainConfig(ppo=PERConfig())


def test_records_round_trip_sectioned_and_flat():
    config = TrainConfig(algo="apaa", episodes=20, num_envs=4, tsm_size=5, apaa_key="weight",
                         eps_min=0.1, per_beta_episodes=0)
    record = config.to_dict()
    assert record["amendment"]["key"] == "weight" and record["paper"]["episodes"] == 20
    assert record["dqn"]["eps_min"] == 0.1 and "tsm_size" not in record
    assert TrainConfig.from_dict(record) == config
    assert TrainConfig.from_dict(json.loads(json.dumps(record))) == config
    flat = config.flat()
    assert flat["apaa_key"] == "weight" and len(flat) == len(set(flat))
    assert TrainConfig.from_dict(flat) == config  # as records were written before sections
    old = {k: v for k, v in flat.items() if k != "tsm_unique"}
    assert TrainConfig.from_dict(old).amendment.tsm_unique is False  # BEFORE_IT_EXISTED
    with pytest.raises(ValueError, match="unknown config field 'dqn.bogus'"):
        TrainConfig.from_dict({**record, "dqn": {**record["dqn"], "bogus": 1}})


def test_learners_state_no_default_of_their_own():
    """The learners take their defaults from the one source too (no duplicated literal)."""
    read = lambda rel: (PKG / rel).read_text()  # noqa: E731
    ppo = _default_nodes(read("learners/ppo.py"), "PPO")
    for name in ("lam", "clip", "epochs", "minibatches", "ent_coef", "vf_coef"):
        assert isinstance(ppo[name], ast.Attribute) and ppo[name].value.id == "PPOConfig"
    assert "gamma" not in ppo, "gamma comes from TrainConfig.gamma"
    ddqn = _default_nodes(read("learners/ddqn.py"), "DDQN")
    for name in ("per_alpha", "per_beta0", "per_beta1", "per_eps"):
        assert isinstance(ddqn[name], ast.Attribute) and ddqn[name].value.id == "per"
    assert isinstance(ddqn["eps_min"], ast.Name)
    per_src = read("learners/prioritized.py")
    for const, field in (("ALPHA", "alpha"), ("BETA0", "beta0"), ("BETA1", "beta1"),
                         ("PRIORITY_EPS", "eps")):
        assert f"{const} = PERConfig.{field}\n" in per_src
    # Network widths come from TrainConfig (hidden, layers, attention_dim, attention_heads).
    for rel, cls, names in (("learners/networks.py", "MLP", ("hidden", "layers")),
                            ("learners/ppo.py", "ActorCritic", ("num_actions", "hidden", "layers")),
                            ("learners/attention.py", "AllocationNet", ("dim", "heads"))):
        assert not set(names) & set(_default_nodes(read(rel), cls)), (cls, names)
    # No getattr(config, name, default) fallbacks left.
    for rel in ("learners/ppo.py", "learners/ddqn.py", "training/agents.py",
                "amendment/config.py", "training/generalist.py"):
        tree = ast.parse(read(rel))
        calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call)
                 and getattr(n.func, "id", None) == "getattr" and len(n.args) == 3]
        assert not calls, rel


def test_learners_built_from_train_config_read_every_section_field():
    from apaa_jax.learners.ddqn import make_ddqn
    from apaa_jax.learners.ppo import make_ppo
    from apaa_jax.training.agents import make_agent

    cfg = TrainConfig(algo="apaa", tsm_size=3, tsm_unique=False, eta=0.2, w2=0.5, w3=0.6,
                      amend_after=7, apaa_terms="tcr+sr", apaa_momentum=False,
                      apam_renormalize=False, entropy_clip=3.0, apaa_key="weight")
    expected = AmendmentConfig(
        tsm_size=3, tsm_unique=False, eta=0.2, w2=0.5, w3=0.6, amend_after=7, terms="tcr+sr",
        momentum=False, renormalize=False, entropy_clip=3.0, key="weight")
    assert cfg.amendment == expected
    assert make_agent(cfg, obs_dim=4, num_actions=17, num_auvs=2,
                      num_targets=3).amendment == expected
    cfg = TrainConfig(algo="ppo", ppo_lambda=0.5, ppo_clip=0.3, ppo_epochs=2, ppo_minibatches=3,
                      ppo_ent_coef=0.2, ppo_vf_coef=0.4, gamma=0.9)
    ppo = make_ppo(cfg, obs_dim=4, num_actions=17)
    assert (ppo.lam, ppo.clip, ppo.epochs, ppo.minibatches, ppo.ent_coef, ppo.vf_coef,
            ppo.gamma) == (0.5, 0.3, 2, 3, 0.2, 0.4, 0.9)
    cfg = TrainConfig(algo="per", per_alpha=0.5, per_beta0=0.3, per_beta1=0.9, per_eps=1e-3,
                      eps_min=0.1)
    dqn = make_ddqn(cfg, obs_dim=4, num_actions=17)
    assert (dqn.per_alpha, dqn.per_beta0, dqn.per_beta1, dqn.per_eps, dqn.eps_min) == (
        0.5, 0.3, 0.9, 1e-3, 0.1)


def test_default_sources_stay_free_of_jax():
    """``--help`` reads TrainConfig without importing JAX: the sources must not import it."""
    for module in (amendment_config_module, defaults):
        tree = ast.parse(inspect.getsource(module))
        imported = {a.name.split(".")[0] for n in ast.walk(tree)
                    if isinstance(n, (ast.Import, ast.ImportFrom))
                    for a in (n.names if isinstance(n, ast.Import) else [ast.alias(n.module or "")])}
        assert not imported & {"jax", "flax", "optax", "distrax"}, module.__name__


def _docstrings(cls) -> dict:
    body = ast.parse(inspect.getsource(cls)).body[0].body
    return {node.target.id: " ".join(nxt.value.value.split())
            for node, nxt in zip(body, body[1:])
            if isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)}


def test_field_docs_are_every_fields_docstring():
    """The help text's field docs (read with ``tokenize``, which is thread-safe) equal the
    docstrings the syntax tree gives, for every field of the run and of every section, by
    short name; every field has one."""
    from apaa_jax.training.config import SHORT_NAMES, describe_fields, field_docs

    expected = {name: doc for name, doc in _docstrings(TrainConfig).items()
                if name not in config_module.SECTIONS}
    for name, (sec, field) in SHORT_NAMES.items():
        expected[name] = _docstrings(config_module.SECTIONS[sec])[field]
    names = list(TrainConfig().flat())
    assert set(expected) == set(names)
    assert field_docs() == expected
    assert all(expected.values())
    lines = describe_fields().splitlines()
    fields = [line.split(" = ")[0].strip() for line in lines if " = " in line]
    assert fields == names
    assert [line.strip() for line in lines if " = " not in line] == [
        "run:", *(f"{sec} ({cls.__name__}):" for sec, cls in config_module.SECTIONS.items())]
    gamma = next(line for line in lines if line.strip().startswith("gamma = "))
    assert gamma.endswith(expected["gamma"])


# A valid value other than the default for each field the generalist trainer does not read.
NOT_DEFAULT = {"episodes": 10, "eval_every": 7, "hidden": 8, "layers": 1, "l2": 0.0,
               "train_every": 2, "random_scenarios": True, "per_alpha": 0.5, "per_beta0": 0.5,
               "per_beta1": 0.5, "per_eps": 0.1, "per_beta_episodes": 3}
GENERALIST = dict(network="attention", interface="macro", algo="ppo", num_envs=2)
# The same for each field only the generalist trainer reads (valid with GENERALIST).
GENERALIST_NOT_DEFAULT = {"sizes": "2x3", "rollout_steps": 4, "learn_iterations": 3,
                          "imitation_iterations": 2, "expert_iterations": 2, "search_budget": 2,
                          "imitation_mix": 0.7,
                          "imitation_margin": 0.5, "attention_dim": 16, "attention_heads": 2,
                          "reward_task": 0.5, "reward_energy": 0.1, "reward_move": 0.0,
                          "reward_collision": 0.5, "eval_scenarios": 8, "forecast_error": 0.2,
                          "forecast_length": 3.0, "privileged_teacher": False,
                          "init_weights": "learned"}


@pytest.mark.parametrize("name", sorted(config_module.NOT_FOR_ATTENTION))
def test_a_field_the_generalist_does_not_read_is_refused_not_ignored(name):
    assert NOT_DEFAULT[name] != TrainConfig().get(name)
    TrainConfig(**GENERALIST)  # the defaults are fine
    with pytest.raises(ValueError, match=f"config field '{name}' does not apply to "
                                         "network=attention"):
        TrainConfig(**GENERALIST, **{name: NOT_DEFAULT[name]})
    TrainConfig(**{**GENERALIST, "network": "mlp", "interface": "motion"},
                **{name: NOT_DEFAULT[name]})  # the paper trainer reads it


@pytest.mark.parametrize("name", sorted(config_module.NOT_FOR_PAPER))
def test_a_generalist_field_is_refused_by_the_paper_trainer(name):
    value = GENERALIST_NOT_DEFAULT[name]
    with pytest.raises(ValueError, match=f"config field '{name}' does not apply to "
                                         "network=mlp"):
        TrainConfig(**{name: value})
    TrainConfig(**GENERALIST, **{name: value})  # the generalist reads it


def test_the_paper_trainer_reads_none_of_the_generalist_fields():
    sources = "".join(p.read_text() for p in (
        PKG / "training" / "make_train.py", PKG / "training" / "agents.py",
        PKG / "training" / "loop.py", *sorted((PKG / "learners").glob("*.py"))))
    for name in config_module.NOT_FOR_PAPER:
        assert not re.search(rf"\b(config|c|cfg)\.{name}\b", sources), name
    assert set(GENERALIST_NOT_DEFAULT) == set(config_module.NOT_FOR_PAPER)


def test_the_generalist_trainer_reads_none_of_the_refused_fields():
    # What makes the refusal true: no generalist module reads these fields of its config.
    sources = "".join((PKG / "training" / f).read_text() for f in (
        "generalist.py", "generalist_learners.py", "generalist_loop.py"))
    for name in config_module.NOT_FOR_ATTENTION:
        assert not re.search(rf"\bconfig\.{name}\b", sources), name
    assert set(NOT_DEFAULT) == set(config_module.NOT_FOR_ATTENTION)


def test_stored_generalist_records_still_load():
    # Both shipped weights' records and the committed runs', all written flat before the
    # config had sections (ppo_iterations for learn_iterations).
    records = [PKG / "pretrained" / "generalist" / "config.json",
               PKG / "pretrained" / "generalist_v1" / "config.json",
               *sorted((PKG.parent / "docs").glob("**/runs/*/config.json"))]
    assert "ppo_iterations" in json.loads(records[1].read_text())["config"]
    assert len(records) >= 6
    for path in records:
        config = TrainConfig.from_dict(json.loads(path.read_text())["config"])
        assert config.network == "attention", path
        assert TrainConfig.from_dict(config.to_dict()) == config  # and round-trip sectioned


def test_train_refuses_episodes_for_the_generalist_before_writing(capsys, tmp_path):
    from apaa_jax.cli.run import main

    out = tmp_path / "g"
    assert main(["train", "--preset", "generalist", "--episodes", "100", "--out", str(out)]) == 2
    assert "config field 'episodes' does not apply to network=attention" in capsys.readouterr().err
    assert not out.exists()


PAPER = {}
# (field, base config, value at the edge of its range: accepted, value just past it: refused)
EDGES = [
    ("gamma", PAPER, 1.0, 1.0 + 1e-6), ("gamma", PAPER, 0.0, -1e-6),
    ("eps0", PAPER, 1.0, 1.0 + 1e-6), ("eps_decay", PAPER, 1.0, 1.0 + 1e-6),
    ("eps_decay", PAPER, 1e-9, 0.0), ("per_alpha", PAPER, 0.0, -1e-6),
    ("per_beta1", PAPER, 1.0, 1.0 + 1e-6), ("per_eps", PAPER, 1e-12, 0.0),
    ("ppo_lambda", PAPER, 1.0, 1.0 + 1e-6), ("ppo_clip", PAPER, 0.999, 1.0),
    ("ppo_clip", PAPER, 1e-6, 0.0), ("ppo_ent_coef", PAPER, 0.0, -1e-6),
    ("ppo_max_grad_norm", PAPER, 1e-6, 0.0), ("eta", PAPER, 0.999, 1.0), ("w2", PAPER, 1e-6, 0.0),
    ("w3", PAPER, 0.999, 1.0), ("entropy_clip", PAPER, 1e-6, 0.0), ("lr", PAPER, 1e-9, 0.0),
    ("l2", PAPER, 0.0, -1e-9), ("amend_after", PAPER, 0, -1), ("tsm_size", PAPER, 1, 0),
    ("episodes", PAPER, 1, 0), ("updates_per_round", PAPER, 1, 0), ("seed_offset", PAPER, 0, -1),
    ("eps_min", {"eps0": 0.3}, 0.3, 0.3 + 1e-6), ("eps_min", PAPER, 0.0, -1e-6),
    ("imitation_mix", GENERALIST, 1.0, 1.0 + 1e-6), ("imitation_mix", GENERALIST, 0.0, -1e-6),
    ("search_budget", GENERALIST, 1, 0), ("learn_iterations", GENERALIST, 0, -1),
    ("reward_move", GENERALIST, 0.0, -1e-6), ("imitation_margin", GENERALIST, 0.0, -1e-6),
    ("attention_heads", GENERALIST, 1, 0),
]


@pytest.mark.parametrize("name, base, edge, past", EDGES,
                         ids=[f"{e[0]}={e[2]}" for e in EDGES])
def test_a_value_at_the_edge_of_its_range_is_accepted_and_just_past_it_refused(
        name, base, edge, past):
    assert TrainConfig(**base, **{name: edge}).get(name) == edge
    with pytest.raises(ValueError, match=f"config field '{name}' must be"):
        TrainConfig(**base, **{name: past})


def test_a_section_given_as_a_dict_is_built_and_a_wrong_type_is_named():
    # A record stores each section as a nested dict: it is built into its class, with the
    # values it holds and the section's defaults for the rest.
    config = TrainConfig(dqn={"batch_size": 7})
    assert isinstance(config.dqn, DQNConfig)
    assert config.dqn == dataclasses.replace(DQNConfig(), batch_size=7)
    assert config.get("batch_size") == 7
    with pytest.raises(ValueError) as err:
        TrainConfig(ppo=3)
    assert str(err.value) == "config section 'ppo' must be a PPOConfig, got int"


@pytest.mark.parametrize("name, value", [("episodes", 0), ("batch_size", -2), ("hidden", 1.5)])
def test_an_integer_field_out_of_range_states_the_bound_in_full(name, value):
    with pytest.raises(ValueError) as err:
        TrainConfig(**{name: value})
    assert str(err.value) == f"config field '{name}' must be an integer >= 1, got {value!r}"


# Every refusal of TrainConfig.validate, each with one bad value and its message in full
# (a message is the user's only guide to the fix: its field, rule and value all matter).
_F = "config field"
REFUSALS = [
    ({"algo": "sac"}, f"{_F} 'algo' must be one of ['ddqn', 'per', 'ppo', 'apaa'], got 'sac'"),
    ({"seed_offset": -1}, f"{_F} 'seed_offset' must be an integer >= 0, got -1"),
    ({"seed_threads": -1},
     f"{_F} 'seed_threads' must be an integer >= 0 (0: one per CPU core), got -1"),
    ({"per_beta_episodes": -1},
     f"{_F} 'per_beta_episodes' must be an integer >= 0 (0: the run's episodes), got -1"),
    ({"random_scenarios": 1}, f"{_F} 'random_scenarios' must be true or false, got 1"),
    ({"tsm_unique": "yes"}, f"{_F} 'tsm_unique' must be true or false, got 'yes'"),
    ({"log": "wandb"}, f"{_F} 'log' must be one of ['none', 'tensorboard'], got 'wandb'"),
    ({"eta": 1.0}, f"{_F} 'eta' must be in (0, 1), got 1.0"),
    ({"gamma": 1.5}, f"{_F} 'gamma' must be in [0, 1], got 1.5"),
    ({"lr": 0.0}, f"{_F} 'lr' must be > 0, got 0.0"),
    ({"l2": -1.0}, f"{_F} 'l2' must be >= 0, got -1.0"),
    ({"checkpoint_interval_s": -1}, f"{_F} 'checkpoint_interval_s' must be >= 0, got -1"),
    ({"apaa_terms": "e"},
     f"{_F} 'apaa_terms' must be one of ['tcr', 'tcr+e', 'tcr+sr', 'tcr+e+sr'], got 'e'"),
    ({"eps_decay": 0.0}, f"{_F} 'eps_decay' must be in (0, 1], got 0.0"),
    ({"apaa_key": "rank"},
     f"{_F} 'apaa_key' must be one of ['index', 'emergency', 'weight'], got 'rank'"),
    ({"network": "cnn"}, f"{_F} 'network' must be one of ['mlp', 'attention'], got 'cnn'"),
    ({"interface": "joint"}, f"{_F} 'interface' must be one of ['motion', 'macro'], got 'joint'"),
    ({"interface": "macro"},
     f"{_F} 'interface' must be 'motion' unless network=attention, got 'macro'"),
    ({**GENERALIST, "algo": "per"},
     f"{_F} 'algo' must be one of ['ppo', 'ddqn', 'apaa'] with network=attention, got 'per'"),
    ({**GENERALIST, "hidden": 32},
     f"{_F} 'hidden' does not apply to network=attention (the attention network's width is "
     "attention_dim); leave it at its default 64, got 32"),
    ({**GENERALIST, "attention_dim": 30},
     f"{_F} 'attention_dim' must be a multiple of attention_heads=4, got 30"),
    ({"eps0": 0.5, "eps_min": 0.6}, f"{_F} 'eps_min' must be in [0, eps0=0.5], got 0.6"),
    ({**GENERALIST, "algo": "apaa", "apaa_key": "index"},
     f"{_F} 'apaa_key' must be 'emergency' or 'weight' with network=attention (target indices "
     "mean nothing across random scenarios), got 'index'"),
    ({**GENERALIST, "interface": "motion", "imitation_iterations": 1},
     f"{_F} 'imitation_iterations' must be 0 unless interface=macro (the teacher allocates "
     "targets), got 1"),
    ({**GENERALIST, "interface": "motion", "expert_iterations": 1},
     f"{_F} 'expert_iterations' must be 0 unless interface=macro (the teacher improves target "
     "choices), got 1"),
    ({"num_envs": 3, "train_every": 2}, f"{_F} 'num_envs' must be a multiple of train_every=2, got 3"),
]


@pytest.mark.parametrize("fields, message", REFUSALS, ids=[str(r[0]) for r in REFUSALS])
def test_every_refusal_names_its_field_rule_and_value_in_full(fields, message):
    with pytest.raises(ValueError) as err:
        TrainConfig(**fields)
    assert str(err.value) == message


def test_set_parses_each_type_and_names_what_it_cannot_read():
    base = TrainConfig()
    got = base.with_overrides(["random_scenarios = TRUE", "tsm_unique=False", "lr=0.5",
                               "episodes=7"])
    assert (got.get("random_scenarios"), got.get("tsm_unique")) == (True, False)
    assert (got.get("lr"), got.get("episodes")) == (0.5, 7)
    assert base.with_overrides(["tsm_unique=1"]).get("tsm_unique") is True
    assert base.with_overrides(["tsm_unique=0"]).get("tsm_unique") is False
    for items, message in [
        (["lr"], "--set expects name=value, got 'lr'"),
        (["tsm_unique=yes"], "config field 'tsm_unique' expects bool, got 'yes'"),
        (["episodes=2.5"], "config field 'episodes' expects int, got '2.5'"),
        # Only the first '=' splits: the rest is the value, refused by its own rule.
        (["log=none=x"], "config field 'log' must be one of ['none', 'tensorboard'], got 'none=x'"),
    ]:
        with pytest.raises(ValueError) as err:
            base.with_overrides(items)
        assert str(err.value) == message


def test_an_unknown_field_lists_every_known_name():
    with pytest.raises(ValueError) as err:
        TrainConfig().with_overrides(["nope=1"])
    known = ", ".join(sorted(TrainConfig().flat()))
    assert str(err.value) == f"unknown config field 'nope' (known: {known})"


def test_sizes_at_the_edges_of_their_ranges():
    assert config_module.parse_sizes("1x1, 16X24") == ((1, 1), (16, 24))
    for item in ("17x1", "1x25", "0x3", "2x0"):
        with pytest.raises(ValueError) as err:
            config_module.parse_sizes(f"2x3,{item}")
        assert str(err.value) == (f"config field 'sizes': '{item}' needs AUVs in 1..16 and "
                                  "targets in 1..24")


def test_string_literals_lose_their_prefix_and_quotes():
    body = config_module._string_body
    assert body('r"a b"') == "a b" and body("R'x'") == "x" and body('u"y"') == "y"
    assert body('"""three\nlines"""') == "three\nlines" and body("'''q'''") == "q"
