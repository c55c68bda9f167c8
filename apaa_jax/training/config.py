"""Training configuration: every default of the learners (docs/training.md, docs/apaa.md) as a documented field."""

from __future__ import annotations

import dataclasses
import functools
import math
import typing
from pathlib import Path

from apaa_jax.amendment.config import AMEND_KEYS, TERMS, AmendmentConfig
from apaa_jax.learners.defaults import DQNConfig, PERConfig, PPOConfig

ALGOS = ("ddqn", "per", "ppo", "apaa")
"""Learners ``--algo`` accepts."""
LOG_MODES = ("none", "tensorboard")
"""Values of :attr:`TrainConfig.log`."""
NETWORKS = ("mlp", "attention")
"""``mlp``: the paper's flat network (Table 3); ``attention``: the size-agnostic generalist."""
INTERFACES = ("motion", "macro")
"""``motion``: the 17 motion actions (Sec. 4.2); ``macro``: pick a target or stay."""
ATTENTION_ALGOS = ("ppo", "ddqn", "apaa")
"""Learners the attention trainer runs (``docs/generalization.md``)."""
NOT_FOR_ATTENTION = {
    "episodes": "its length is imitation_iterations + expert_iterations + learn_iterations "
                "iterations",
    "eval_every": "it evaluates on held-out scenarios after every chunk of iters_per_call",
    "hidden": "the attention network's width is attention_dim",
    "layers": "the attention network's depth is fixed (docs/generalization.md)",
    "l2": "its optimiser has no L2 term",
    "train_every": "it updates once per iteration of rollout_steps steps",
    "random_scenarios": "it always trains on random scenarios",
    **{f"per_{name}": "it has no prioritized replay"
       for name in ("alpha", "beta0", "beta1", "eps", "beta_episodes")},
}
"""Fields the generalist trainer (``network=attention``) does not read, and why: the ``paper``
and ``per`` sections. Set to anything but their default with that network they are refused,
never silently ignored."""

SEARCH_BUDGET = 3
"""``learned-search``'s default budget: the network's best choices tried per AUV at every
decision (``--search-budget``)."""


@dataclasses.dataclass(frozen=True)
class PaperConfig:
    """The paper trainer's section (``network=mlp``): Algorithm 1's episode loop and its MLP."""

    episodes: int = 5000
    """Training episodes per seed (Table 4: EPISODE = 5000)."""
    hidden: int = 64
    """Width of each hidden layer (docs/training.md)."""
    layers: int = 2
    """Hidden layers (Table 3: 2, tanh)."""
    l2: float = 1e-4
    """L2 coefficient added to the gradient of kernels (MATLAB's L2Regularization,
    docs/training.md)."""
    train_every: int = 1
    """``L``: a training round follows every ``L`` episodes (Algorithm 1 line 22)."""
    eval_every: int = 250
    """Greedy evaluation period in episodes (docs/training.md)."""
    random_scenarios: bool = False
    """Draw a fresh random scenario (Sec. 6.1, docs/model.md) at every episode reset, of the
    run scenario's size and region, instead of replaying the run scenario; greedy evaluation
    during training stays on the run scenario. ``train --scenario random`` sets it."""


@dataclasses.dataclass(frozen=True)
class GeneralistConfig:
    """The generalist trainer's section (``network=attention``, docs/generalization.md)."""

    sizes: str = ""
    """Comma-separated scenario sizes ``AUVSxTARGETS`` trained side by side, each with
    ``num_envs`` episodes, e.g. ``2x3,3x5,6x10``; empty = the run scenario's size."""
    rollout_steps: int = 32
    """Steps per environment per iteration (episodes auto-reset to a new random scenario when
    they end)."""
    imitation_iterations: int = 0
    """Warm-start iterations that imitate the coalition allocator (DAgger: labels on the states
    the mixed policy visits; ``macro`` only)."""
    expert_iterations: int = 0
    """Iterations of expert iteration after the imitation warm start: the network's own
    choices, improved by rollouts of itself (``search_budget`` candidates per AUV), label the
    states the mixed policy visits and the network is distilled on them (``macro`` only)."""
    learn_iterations: int = 100
    """Iterations of the learner (PPO, DDQN or APAA) after the distillation phases (called
    ``ppo_iterations`` before this section existed)."""
    search_budget: int = SEARCH_BUDGET
    """Candidates per AUV (the network's best choices) that expert iteration's teacher tries
    at every decision, each scored by a rollout of the network."""
    imitation_mix: float = 0.5
    """Probability that an AUV executes the teacher's action during a distillation phase (the
    rest sample the learner's own policy)."""
    imitation_margin: float = 0.8
    """DDQN/APAA: margin of the large-margin imitation loss of the warm start (DQfD's 0.8): the
    teacher's choice is pulled this far above every other Q-value."""
    attention_dim: int = 64
    """Attention network: embedding width."""
    attention_heads: int = 4
    """Attention network: attention heads (must divide ``attention_dim``)."""
    reward_task: float = 1.0
    """Weight of the completion reward ``r_c`` (Eq. 17) in the training reward; 1, 1, 1, 1 is
    the paper's reward (Eq. 18)."""
    reward_energy: float = 1.0
    """Weight of the energy reward ``r_e`` (Eq. 14)."""
    reward_move: float = 1.0
    """Weight of the move reward ``r_m`` (Eq. 15)."""
    reward_collision: float = 1.0
    """Weight of the collision reward ``r_o`` (Eq. 16)."""
    eval_scenarios: int = 256
    """Held-out random scenarios of the learning curve, per size."""
    forecast_error: float = 0.0
    """Largest RMS speed [m/s] of the forecast error a training episode decides on: each
    episode draws its level uniformly in ``[0, forecast_error]`` and a smooth random error
    field of that RMS around the truth (docs/forecast.md); 0: every episode decides on the
    truth. The learning curve's held-out scenarios keep a perfect forecast."""
    forecast_length: float = 2.0
    """Correlation length [m] of the training episodes' forecast errors."""
    privileged_teacher: bool = True
    """Under forecast error, the distillation teachers (``coalition``; the network improved by
    rollouts) decide in the true field, which the simulator knows, while the network reads
    only the forecast; false: the teachers decide on the forecast too."""
    init_weights: str = ""
    """A generalist's folder (``config.json`` and ``params.msgpack``: a finished run, or
    ``learned`` for the shipped weights) whose weights start the network instead of a random
    initialisation; its attention_dim and attention_heads must be this run's. Empty: random."""

    @property
    def iterations(self) -> int:
        """The generalist trainer's length: its phases' iterations together."""
        return self.imitation_iterations + self.expert_iterations + self.learn_iterations


SECTIONS = {"dqn": DQNConfig, "per": PERConfig, "ppo": PPOConfig, "amendment": AmendmentConfig,
            "paper": PaperConfig, "generalist": GeneralistConfig}
""":class:`TrainConfig`'s sections: the learners' (DDQN, PER, PPO, APAA) and the two
trainers'; every other field is the common run section."""
_PREFIX = {"ppo": "ppo_", "per": "per_"}
_IRREGULAR = {("ppo", "lam"): "ppo_lambda", ("amendment", "terms"): "apaa_terms",
              ("amendment", "momentum"): "apaa_momentum",
              ("amendment", "renormalize"): "apam_renormalize", ("amendment", "key"): "apaa_key"}
"""Short names that are not ``prefix + field``: the names these fields had before the
sections, kept so that ``--set`` and old records read as they did."""
RENAMED = {"ppo_iterations": "learn_iterations"}
"""Short names a field had before; read from old records and ``--set`` as the new name."""
SHORT_NAMES = {_IRREGULAR.get((sec, f.name), _PREFIX.get(sec, "") + f.name): (sec, f.name)
               for sec, cls in SECTIONS.items() for f in dataclasses.fields(cls)}
"""Short (flat) name -> ``(section, field)``: what ``--set name=value``, ``TrainConfig(name=
value)`` and :meth:`TrainConfig.get` accept besides ``section.field``."""
_GENERALIST_ONLY = "only the generalist trainer (network=attention) reads it"
NOT_FOR_PAPER = {name: _GENERALIST_ONLY for name, (sec, _) in SHORT_NAMES.items()
                 if sec == "generalist"}
"""Fields the paper trainer (``network=mlp``) does not read: refused there the same way."""

BEFORE_IT_EXISTED = {"tsm_unique": False}
"""Fields whose default differs from the behaviour runs had before the field existed: the
value a stored record without the field is read with (:meth:`TrainConfig.from_dict`).
``tsm_unique`` arrived with default False and then became True (docs/apaa.md)."""


@dataclasses.dataclass(frozen=True, init=False)
class TrainConfig:
    """One training run (per seed): the common run fields below, then one section per learner
    (:class:`DQNConfig`, :class:`PERConfig`, :class:`PPOConfig`, :class:`AmendmentConfig`) and
    per trainer (:class:`PaperConfig`, :class:`GeneralistConfig`). Field docstrings give the
    paper's table or equation.

    ``TrainConfig(algo="apaa", episodes=500, ppo_clip=0.1)``: besides its fields (sections as
    objects), the constructor takes every section field by its short name
    (:data:`SHORT_NAMES`) or as ``"section.field"``, applied on top of the sections given.
    Code reads the sections: ``config.paper.episodes``, ``config.ppo.clip``.
    """

    algo: str = "ddqn"
    """Learner: ``ddqn`` (Eq. 13), ``per`` (DDQN + prioritized replay), ``ppo`` (PPO-Clip) or
    ``apaa`` (DDQN + automatic policy amendment, Sec. 5)."""
    network: str = "mlp"
    """Policy network and trainer: ``mlp`` (the paper's, Table 3, trained by the paper trainer;
    for reproducing the paper) or ``attention`` (egocentric entity features, attention over
    AUVs and targets, one set of weights for any fleet size; trained by the generalist
    trainer, docs/generalization.md)."""
    interface: str = "motion"
    """Action interface: ``motion`` (the 17 actions of Sec. 4.2) or ``macro`` (each AUV picks
    a target or stays; current-compensated steering drives it). ``macro`` needs
    ``network=attention``."""
    num_envs: int = 1
    """``E``: episodes played side by side per iteration (docs/training.md; 1 = Algorithm 1)."""
    num_seeds: int = 1
    """``S``: independent runs (seeds), run in seed blocks of ``seed_block``."""
    seed: int = 0
    """Base random seed; seed ``s`` of a sweep uses ``fold_in(PRNGKey(seed), s)``."""
    lr: float = 1e-3
    """Adam learning rate (Table 3)."""
    gamma: float = 0.99
    """Discount factor (docs/training.md)."""
    iters_per_call: int = 0
    """``K``: iterations per compiled call; 0 picks ``eval_every / num_envs`` (at least 1)."""
    keep_checkpoints: int = 3
    """Orbax checkpoints kept (the newest ones)."""
    checkpoint_interval_s: float = 60.0
    """Least wall-clock seconds between two checkpoints (0: one after every chunk). A run also
    saves where it ends, at Ctrl-C and at its time limit, so only a crash loses more than this
    and the chunk in flight. It changes no number: a resume from any checkpoint equals the
    uninterrupted run."""
    log: str = "none"
    """Extra per-seed logging beside ``metrics.csv``: ``"none"`` or ``"tensorboard"`` (event
    files under ``tensorboard/seed_<s>/``; needs the ``tensorboard`` extra). It never changes
    the numbers a run produces."""
    seed_offset: int = 0
    """Index of this run's first seed: a sweep worker training seeds ``o..o+S-1`` of a larger
    sweep sets it to ``o``, so each seed is the same run wherever it trains."""
    seed_block: int = 1
    """``B``: seeds per compiled program. Seeds run in canonical blocks ``[kB, (k+1)B)`` of
    global seed indices, each block one call of the same width-``B`` program, so seed ``s``
    gives the same numbers in every run with this ``B`` (alone, in any sweep, on any worker;
    docs/training.md). A run computes whole blocks: with ``B > 1`` a lone seed costs a block."""
    seed_threads: int = 0
    """Threads that run seed blocks side by side (0: one per CPU core). Never changes a number."""
    dqn: DQNConfig = DQNConfig()
    """DDQN's section (also PER's and APAA's)."""
    per: PERConfig = PERConfig()
    """Prioritized replay's section (``algo=per``)."""
    ppo: PPOConfig = PPOConfig()
    """PPO-Clip's section (``algo=ppo``)."""
    amendment: AmendmentConfig = AmendmentConfig()
    """APAA's section (``algo=apaa``, Table 5)."""
    paper: PaperConfig = PaperConfig()
    """The paper trainer's section (``network=mlp``)."""
    generalist: GeneralistConfig = GeneralistConfig()
    """The generalist trainer's section (``network=attention``)."""

    def __init__(self, **names):
        changes: dict[str, dict] = {sec: {} for sec in SECTIONS}
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, names.pop(f.name, f.default))
        for name, value in names.items():
            sec, field = resolve(name)
            changes[sec][field] = value
        for sec, cls in SECTIONS.items():
            section = getattr(self, sec)
            if isinstance(section, dict):  # a record's nested dict
                section = cls(**section)
            if not isinstance(section, cls):
                raise ValueError(f"config section '{sec}' must be a {cls.__name__}, got "
                                 f"{type(section).__name__}")
            object.__setattr__(self, sec, dataclasses.replace(section, **changes[sec]))
        self.validate()

    def validate(self) -> None:
        """Raise ``ValueError`` naming the field (its short name) and the allowed range."""
        v = self.get

        def need(ok: bool, name: str, allowed: str):
            if not ok:
                raise ValueError(f"config field '{name}' must be {allowed}, got {v(name)!r}")

        def integer(name: str, low: int, allowed: str = ""):
            need(isinstance(v(name), int) and v(name) >= low, name,
                 allowed or f"an integer >= {low}")

        need(self.algo in ALGOS, "algo", f"one of {list(ALGOS)}")
        for name in ("episodes", "num_envs", "num_seeds", "hidden", "layers", "batch_size",
                     "buffer_size", "target_period", "train_every", "updates_per_round",
                     "eval_every", "keep_checkpoints", "seed_block", "tsm_size", "ppo_epochs",
                     "ppo_minibatches", "rollout_steps", "attention_dim", "attention_heads",
                     "eval_scenarios", "search_budget"):
            integer(name, 1)
        for name in ("seed_offset", "amend_after", "iters_per_call", "imitation_iterations",
                     "expert_iterations", "learn_iterations"):
            integer(name, 0)
        integer("seed_threads", 0, "an integer >= 0 (0: one per CPU core)")
        integer("per_beta_episodes", 0, "an integer >= 0 (0: the run's episodes)")
        for name in ("random_scenarios", "tsm_unique", "privileged_teacher"):
            need(isinstance(v(name), bool), name, "true or false")
        need(self.log in LOG_MODES, "log", f"one of {list(LOG_MODES)}")
        for name in ("eta", "w2", "w3", "ppo_clip"):
            need(0 < v(name) < 1, name, "in (0, 1)")
        for name in ("per_alpha", "per_beta0", "per_beta1", "ppo_lambda", "gamma", "eps0",
                     "imitation_mix"):
            need(0 <= v(name) <= 1, name, "in [0, 1]")
        for name in ("entropy_clip", "per_eps", "ppo_max_grad_norm", "lr"):
            need(v(name) > 0, name, "> 0")
        for name in ("ppo_ent_coef", "ppo_vf_coef", "l2", "imitation_margin", "reward_task",
                     "reward_energy", "reward_move", "reward_collision", "checkpoint_interval_s"):
            need(v(name) >= 0, name, ">= 0")
        def number(name: str) -> bool:
            x = v(name)
            return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)

        need(number("forecast_error") and v("forecast_error") >= 0, "forecast_error",
             "a finite number >= 0 [m/s]")
        need(number("forecast_length") and v("forecast_length") > 0, "forecast_length",
             "a finite number > 0 [m]")
        need(isinstance(v("init_weights"), str), "init_weights",
             "a folder of a generalist's weights, 'learned' or empty")
        need(self.amendment.terms in TERMS, "apaa_terms", f"one of {list(TERMS)}")
        need(0 < self.dqn.eps_decay <= 1, "eps_decay", "in (0, 1]")
        need(self.amendment.key in AMEND_KEYS, "apaa_key", f"one of {list(AMEND_KEYS)}")
        need(self.network in NETWORKS, "network", f"one of {list(NETWORKS)}")
        need(self.interface in INTERFACES, "interface", f"one of {list(INTERFACES)}")
        refused = NOT_FOR_ATTENTION if self.network == "attention" else NOT_FOR_PAPER
        for name, why in refused.items():
            sec, field = SHORT_NAMES[name]
            default = getattr(SECTIONS[sec](), field)
            if v(name) != default:
                raise ValueError(
                    f"config field '{name}' does not apply to network={self.network} ({why}); "
                    f"leave it at its default {default!r}, got {v(name)!r}")
        g = self.generalist
        need(g.attention_dim % g.attention_heads == 0, "attention_dim",
             f"a multiple of attention_heads={g.attention_heads}")
        need(self.interface == "motion" or self.network == "attention", "interface",
             "'motion' unless network=attention")
        need(self.network == "mlp" or self.algo in ATTENTION_ALGOS, "algo",
             f"one of {list(ATTENTION_ALGOS)} with network=attention")
        need(0 <= self.dqn.eps_min <= self.dqn.eps0, "eps_min", f"in [0, eps0={self.dqn.eps0}]")
        need(not (self.network == "attention" and self.algo == "apaa"
                  and self.amendment.key == "index"),
             "apaa_key", "'emergency' or 'weight' with network=attention (target indices mean "
             "nothing across random scenarios)")
        need(g.imitation_iterations == 0 or self.interface == "macro", "imitation_iterations",
             "0 unless interface=macro (the teacher allocates targets)")
        need(g.expert_iterations == 0 or self.interface == "macro", "expert_iterations",
             "0 unless interface=macro (the teacher improves target choices)")
        if g.sizes:
            parse_sizes(g.sizes)
        need(self.num_envs % self.paper.train_every == 0, "num_envs",
             f"a multiple of train_every={self.paper.train_every}")

    # ---------------------------------------------------------------- by name
    def get(self, name: str):
        """The value of a run field, a short name (:data:`SHORT_NAMES`) or ``section.field``."""
        if name in _RUN_FIELDS:
            return getattr(self, name)
        sec, field = resolve(name)
        return getattr(getattr(self, sec), field)

    def flat(self) -> dict:
        """``{short name: value}`` of every field: the run fields, then each section's."""
        out = {name: getattr(self, name) for name in _RUN_FIELDS}
        out.update({name: getattr(getattr(self, sec), field)
                    for name, (sec, field) in SHORT_NAMES.items()})
        return out

    def to_dict(self) -> dict:
        """The record form (``config.json``): the run fields, and each section as a dict."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> TrainConfig:
        """The config a stored record (``config.json``) describes: sectioned, or flat as
        records were before the sections. A field the record lacks was added after the run:
        it takes :data:`BEFORE_IT_EXISTED`'s value where its default has changed since, else
        its default, so an older run is read as what it was."""
        return cls(**{**BEFORE_IT_EXISTED, **flatten(data)})

    def with_overrides(self, assignments: list[str]) -> TrainConfig:
        """Apply ``name=value`` strings (the CLI's ``--set``; a short name or
        ``section.field``), parsing values by the field's type."""
        updates = {}
        for item in assignments:
            if "=" not in item:
                raise ValueError(f"--set expects name=value, got {item!r}")
            name, raw = (part.strip() for part in item.split("=", 1))
            typ = field_type(name)
            try:
                if typ is bool:
                    value = {"true": True, "false": False, "1": True, "0": False}[raw.lower()]
                elif typ in (int, float):
                    value = typ(raw)
                else:
                    value = raw
            except (KeyError, ValueError):
                raise ValueError(f"config field '{name}' expects {typ.__name__}, got {raw!r}") from None
            updates[name] = value
        return dataclasses.replace(self, **updates)

    # ---------------------------------------------------------------- derived
    @property
    def iterations(self) -> int:
        """Paper trainer iterations per seed: ``ceil(episodes / E)`` (the last may overshoot)."""
        return -(-self.paper.episodes // self.num_envs)

    @property
    def per_beta_iterations(self) -> int:
        """PER: iterations over which ``beta`` anneals, ``ceil(per_beta_episodes / E)`` (0: the
        run's ``episodes``)."""
        return -(-(self.per.beta_episodes or self.paper.episodes) // self.num_envs)

    @property
    def rounds_per_iteration(self) -> int:
        """Training rounds after each iteration (``E / L``, docs/training.md)."""
        return self.num_envs // self.paper.train_every

    @property
    def chunk_iterations(self) -> int:
        """``K``: iterations per compiled host call."""
        if self.iters_per_call:
            return self.iters_per_call
        return max(1, self.paper.eval_every // self.num_envs)


_RUN_FIELDS = tuple(f.name for f in dataclasses.fields(TrainConfig) if f.name not in SECTIONS)
_SHORT_OF = {path: name for name, path in SHORT_NAMES.items()}


def resolve(name: str) -> tuple[str, str]:
    """``(section, field)`` of a short name, an old name (:data:`RENAMED`) or
    ``section.field``; the error lists the known names."""
    name = RENAMED.get(name, name)
    if name in SHORT_NAMES:
        return SHORT_NAMES[name]
    sec, _, field = name.partition(".")
    if sec in SECTIONS and field in {f.name for f in dataclasses.fields(SECTIONS[sec])}:
        return sec, field
    known = sorted((*_RUN_FIELDS, *SHORT_NAMES))
    raise ValueError(f"unknown config field '{name}' (known: {', '.join(known)})")


def short_name(name: str) -> str:
    """The short name of a field named as :meth:`TrainConfig.get` accepts."""
    return name if name in _RUN_FIELDS else _SHORT_OF[resolve(name)]


def field_type(name: str) -> type:
    """The Python type of a field named as :meth:`TrainConfig.get` accepts."""
    if name in _RUN_FIELDS:
        return typing.get_type_hints(TrainConfig)[name]
    sec, field = resolve(name)
    return typing.get_type_hints(SECTIONS[sec])[field]


def flatten(data: dict) -> dict:
    """A record's config dict with short names: a sectioned one's sections spread out, a flat
    (older) one's old names renamed."""
    out = {}
    for key, value in data.items():
        if key in SECTIONS and isinstance(value, dict):
            out.update({short_name(f"{key}.{field}"): item for field, item in value.items()})
        else:
            out[RENAMED.get(key, key)] = value
    return out


def parse_sizes(text: str) -> tuple[tuple[int, int], ...]:
    """``"2x3,3x5"`` -> ``((2, 3), (3, 5))``; errors name the field and the allowed range."""
    sizes = []
    for item in text.split(","):
        try:
            n_u, n_m = (int(x) for x in item.strip().lower().split("x"))
        except ValueError:
            raise ValueError(f"config field 'sizes' entries must look like 3x5 (AUVs x "
                             f"targets), got {item.strip()!r}") from None
        if not (1 <= n_u <= 16 and 1 <= n_m <= 24):
            raise ValueError(f"config field 'sizes': {item.strip()!r} needs AUVs in 1..16 and "
                             "targets in 1..24")
        sizes.append((n_u, n_m))
    return tuple(sizes)


def field_docs() -> dict[str, str]:
    """Each field's docstring (whitespace folded) by short name: the run fields' and every
    section's, read from the source of the module that declares it with :mod:`tokenize`.

    Not with :mod:`ast` or :func:`inspect.getsource`: CPython 3.11's ``ast.parse`` can fail
    with "AST constructor recursion depth mismatch" while another thread builds a syntax tree,
    and the command line builds its help text in processes that have such threads.
    """
    import sys

    docs = {name: doc for name, doc in _class_docs(__file__, "TrainConfig").items()
            if name in _RUN_FIELDS}
    for name, (sec, field) in SHORT_NAMES.items():
        cls = SECTIONS[sec]
        docs[name] = _class_docs(sys.modules[cls.__module__].__file__, cls.__name__)[field]
    return docs


@functools.cache
def _class_docs(path: str, class_name: str) -> dict[str, str]:
    """``{field: docstring}`` of the class ``class_name`` at the top level of ``path``."""
    import io
    import tokenize

    docs: dict[str, str] = {}
    depth, in_class, field, line = 0, False, None, []
    for tok in tokenize.generate_tokens(io.StringIO(Path(path).read_text()).readline):
        if tok.type == tokenize.INDENT:
            depth += 1
        elif tok.type == tokenize.DEDENT:
            depth -= 1
            in_class = in_class and depth > 0
        elif tok.type == tokenize.NEWLINE:
            words = [t for t in line if t.type not in (tokenize.COMMENT, tokenize.NL)]
            if depth == 0:
                in_class = [t.string for t in words[:2]] == ["class", class_name]
            elif in_class and depth == 1:
                if len(words) == 1 and words[0].type == tokenize.STRING and field:
                    docs[field] = " ".join(_string_body(words[0].string).split())
                    field = None
                elif len(words) > 1 and words[0].type == tokenize.NAME and words[1].string == ":":
                    field = words[0].string
                else:
                    field = None
            line = []
        elif tok.type not in (tokenize.NL, tokenize.COMMENT):
            line.append(tok)
    return docs


def _string_body(literal: str) -> str:
    """The text of a plain (optionally ``r``-prefixed) string literal, quotes removed."""
    body = literal.lstrip("rRuU")
    quote = body[:3] if body[:3] in ('"""', "'''") else body[0]
    return body[len(quote):-len(quote)]


def describe_fields() -> str:
    """``name = default: docstring`` per field by short name, a heading per section, for
    ``--help``."""
    docs, defaults = field_docs(), TrainConfig().flat()
    lines, heading = ["  run:"], None
    for name, value in defaults.items():
        sec = SHORT_NAMES.get(name, ("run",))[0]
        if sec != heading and sec != "run":
            heading = sec
            lines.append(f"  {sec} ({SECTIONS[sec].__name__}):")
        lines.append(f"    {name} = {value!r}: {docs.get(name, '')}")
    return "\n".join(lines)
