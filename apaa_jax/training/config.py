"""Training configuration: every default of the learners (docs/training.md, docs/apaa.md) as a documented field."""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path

from apaa_jax.amendment.config import AMEND_KEYS, TERMS, AmendmentConfig
from apaa_jax.learners.defaults import EPS_MIN, PERConfig, PPOConfig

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
    "episodes": "its length is imitation_iterations + expert_iterations + ppo_iterations iterations",
    "eval_every": "it evaluates on held-out scenarios after every chunk of iters_per_call",
    "hidden": "the attention network's width is attention_dim",
    "layers": "the attention network's depth is fixed (docs/generalization.md)",
    "l2": "its optimiser has no L2 term",
    "train_every": "it updates once per iteration of rollout_steps steps",
    "random_scenarios": "it always trains on random scenarios",
    "per_alpha": "it has no prioritized replay", "per_beta0": "it has no prioritized replay",
    "per_beta1": "it has no prioritized replay", "per_eps": "it has no prioritized replay",
    "per_beta_episodes": "it has no prioritized replay",
}
"""Fields the generalist trainer (``network=attention``) does not read, and why: set to
anything but their default with that network they are refused, never silently ignored."""
_GENERALIST_ONLY = "only the generalist trainer (network=attention) reads it"
NOT_FOR_PAPER = {name: _GENERALIST_ONLY for name in (
    "sizes", "rollout_steps", "ppo_iterations", "imitation_iterations", "expert_iterations",
    "search_budget", "imitation_mix",
    "imitation_margin", "attention_dim", "attention_heads", "reward_task", "reward_energy",
    "reward_move", "reward_collision", "eval_scenarios")}
"""Fields the paper trainer (``network=mlp``) does not read: refused there the same way."""


SEARCH_BUDGET = 3
"""``learned-search``'s default budget: the network's best choices tried per AUV at every
decision (``--search-budget``)."""

BEFORE_IT_EXISTED = {"tsm_unique": False}
"""Fields whose default differs from the behaviour runs had before the field existed: the
value a stored record without the field is read with (:meth:`TrainConfig.from_dict`).
``tsm_unique`` arrived with default False and then became True (docs/apaa.md)."""


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """One training run (per seed). Field docstrings give the paper's table or equation."""

    algo: str = "ddqn"
    """Learner: ``ddqn`` (Eq. 13), ``per`` (DDQN + prioritized replay), ``ppo`` (PPO-Clip) or
    ``apaa`` (DDQN + automatic policy amendment, Sec. 5)."""
    episodes: int = 5000
    """Training episodes per seed (Table 4: EPISODE = 5000)."""
    num_envs: int = 1
    """``E``: episodes played side by side per iteration (docs/training.md; 1 = Algorithm 1)."""
    num_seeds: int = 1
    """``S``: independent runs (seeds), run in seed blocks of ``seed_block``."""
    seed: int = 0
    """Base random seed; seed ``s`` of a sweep uses ``fold_in(PRNGKey(seed), s)``."""
    hidden: int = 64
    """Width of each hidden layer (docs/training.md)."""
    layers: int = 2
    """Hidden layers (Table 3: 2, tanh)."""
    lr: float = 1e-3
    """Adam learning rate (Table 3)."""
    l2: float = 1e-4
    """L2 coefficient added to the gradient of kernels (MATLAB's L2Regularization, docs/training.md)."""
    batch_size: int = 300
    """Transitions per update (Table 3: batch 300)."""
    gamma: float = 0.99
    """Discount factor (docs/training.md)."""
    buffer_size: int = 100_000
    """Replay capacity in transitions (docs/training.md)."""
    target_period: int = 100
    """Copy the online network to the target network every this many updates (docs/training.md)."""
    eps0: float = 0.8
    """Initial exploration rate ``eps(0)`` (Table 4)."""
    eps_decay: float = 0.995
    """``beta`` of Eq. 34: ``eps <- beta * eps`` after each training round (Table 4)."""
    train_every: int = 1
    """``L``: a training round follows every ``L`` episodes (Algorithm 1 line 22)."""
    updates_per_round: int = 3
    """``G``: double-Q updates per round, each on its own batch (docs/training.md; 1 = paper-literal)."""
    eval_every: int = 250
    """Greedy evaluation period in episodes (docs/training.md)."""
    iters_per_call: int = 0
    """``K``: iterations per compiled call; 0 picks ``eval_every / num_envs`` (at least 1)."""
    keep_checkpoints: int = 3
    """Orbax checkpoints kept (the newest ones)."""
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
    random_scenarios: bool = False
    """Draw a fresh random scenario (Sec. 6.1, docs/model.md) at every episode reset, of the
    run scenario's size and region, instead of replaying the run scenario; greedy evaluation
    during training stays on the run scenario. ``train --scenario random`` sets it."""
    tsm_size: int = AmendmentConfig.tsm_size
    """APAA: ``N``, rows of the task sequence matrix (Table 5)."""
    tsm_unique: bool = AmendmentConfig.tsm_unique
    """APAA: admit an episode into the TSM only if no row holds its task sequences yet (Eq. 19,
    "when a new task sequence emerges"); False lets a repeat fill a row, as runs did before
    this field existed (docs/apaa.md)."""
    eta: float = AmendmentConfig.eta
    """APAA: ``eta``, cap of the ``P_sr`` weight ``w1`` (Eq. 29, Table 5)."""
    w2: float = AmendmentConfig.w2
    """APAA: momentum decay when the TSM is unchanged (Eq. 31, Table 5)."""
    w3: float = AmendmentConfig.w3
    """APAA: momentum update factor when the TSM changed (Eq. 31, Table 5)."""
    amend_after: int = AmendmentConfig.amend_after
    """APAA: ``M``, amendment starts in episode ``M + 1`` (Algorithm 1 line 8)."""
    apaa_terms: str = AmendmentConfig.terms
    """APAA: indicators in the APAM: ``tcr``, ``tcr+e``, ``tcr+sr`` or ``tcr+e+sr`` (Eq. 30)."""
    apaa_momentum: bool = AmendmentConfig.momentum
    """APAA: add the momentum ``d`` in even episodes (Eq. 32); False for the ablation."""
    apam_renormalize: bool = AmendmentConfig.renormalize
    """APAA: renormalise Eq. 30's weights over defined indicators (see docs/apaa.md)."""
    entropy_clip: float = AmendmentConfig.entropy_clip
    """APAA: clip of the exponent of ``w_e`` (Eq. 25, docs/apaa.md)."""
    apaa_key: str = AmendmentConfig.key
    """APAA: what the TSM and APAM rows are keyed by: ``index`` (the paper's target index,
    Sec. 5.1), or the target's rank by initial ``emergency`` or by initial ``weight`` (largest
    first), which means the same thing in every scenario (docs/apaa.md)."""
    per_alpha: float = PERConfig.alpha
    """PER: priority exponent ``alpha`` (docs/training.md)."""
    per_beta0: float = PERConfig.beta0
    """PER: importance-sampling exponent at the start, annealed linearly (docs/training.md)."""
    per_beta1: float = PERConfig.beta1
    """PER: importance-sampling exponent at the end of the run (docs/training.md)."""
    per_eps: float = PERConfig.eps
    """PER: priority = ``|td| + per_eps`` (docs/training.md)."""
    per_beta_episodes: int = 0
    """PER: episodes over which ``beta`` anneals from ``per_beta0`` to ``per_beta1`` (0: the
    run's ``episodes``). Set it to extend a PER run by ``--resume`` with the schedule it
    started with (docs/training.md)."""
    ppo_lambda: float = PPOConfig.lam
    """PPO: GAE ``lambda`` (docs/training.md)."""
    ppo_clip: float = PPOConfig.clip
    """PPO: clip range of the probability ratio (docs/training.md)."""
    ppo_epochs: int = PPOConfig.epochs
    """PPO: passes over each iteration's data (docs/training.md)."""
    ppo_minibatches: int = PPOConfig.minibatches
    """PPO: minibatches per epoch (the paper is silent; 4)."""
    ppo_ent_coef: float = PPOConfig.ent_coef
    """PPO: entropy bonus coefficient (docs/training.md)."""
    ppo_vf_coef: float = PPOConfig.vf_coef
    """PPO: value-loss coefficient (the paper is silent; the usual 0.5)."""
    ppo_max_grad_norm: float = PPOConfig.max_grad_norm
    """PPO: global gradient-norm clip (the paper is silent; the usual 0.5)."""
    network: str = "mlp"
    """Policy network: ``mlp`` (the paper's, Table 3; for reproducing the paper) or
    ``attention`` (egocentric entity features, attention over AUVs and targets, one set of
    weights for any fleet size; trained by the generalist trainer, docs/generalization.md)."""
    interface: str = "motion"
    """Action interface: ``motion`` (the 17 actions of Sec. 4.2) or ``macro`` (each AUV picks
    a target or stays; current-compensated steering drives it). ``macro`` needs
    ``network=attention``."""
    sizes: str = ""
    """Attention trainer: comma-separated scenario sizes ``AUVSxTARGETS`` trained side by side,
    each with ``num_envs`` episodes, e.g. ``2x3,3x5,6x10``; empty = the run scenario's size."""
    rollout_steps: int = 32
    """Attention trainer: steps per environment per iteration (episodes auto-reset to a new
    random scenario when they end)."""
    ppo_iterations: int = 100
    """Attention trainer: iterations of the learner (PPO, DDQN or APAA, despite the name)
    after the imitation warm start."""
    imitation_iterations: int = 0
    """Attention trainer: warm-start iterations that imitate the coalition allocator
    (DAgger: labels on the states the mixed policy visits; ``macro`` only)."""
    expert_iterations: int = 0
    """Attention trainer: iterations of expert iteration after the imitation warm start: the
    network's own choices, improved by rollouts of itself (``search_budget`` candidates per
    AUV), label the states the mixed policy visits and the network is distilled on them
    (``macro`` only; docs/generalization.md)."""
    search_budget: int = SEARCH_BUDGET
    """Attention trainer: candidates per AUV (the network's best choices) that expert
    iteration's teacher tries at every decision, each scored by a rollout of the network."""
    imitation_mix: float = 0.5
    """Attention trainer: probability that an AUV executes the teacher's action during the
    warm start (the rest sample the learner's own policy)."""
    imitation_margin: float = 0.8
    """Attention trainer, DDQN/APAA: margin of the large-margin imitation loss of the warm
    start (DQfD's 0.8): the teacher's choice is pulled this far above every other Q-value."""
    eps_min: float = EPS_MIN
    """Floor of the exploration rate: ``eps = max(eps_min, eps0 * eps_decay^n)``. 0 is the
    paper's schedule (Eq. 34)."""
    attention_dim: int = 64
    """Attention network: embedding width."""
    attention_heads: int = 4
    """Attention network: attention heads (must divide ``attention_dim``)."""
    reward_task: float = 1.0
    """Attention trainer: weight of the completion reward ``r_c`` (Eq. 17) in the training
    reward; 1, 1, 1, 1 is the paper's reward (Eq. 18)."""
    reward_energy: float = 1.0
    """Attention trainer: weight of the energy reward ``r_e`` (Eq. 14)."""
    reward_move: float = 1.0
    """Attention trainer: weight of the move reward ``r_m`` (Eq. 15)."""
    reward_collision: float = 1.0
    """Attention trainer: weight of the collision reward ``r_o`` (Eq. 16)."""
    eval_scenarios: int = 256
    """Attention trainer: held-out random scenarios of the learning curve, per size."""

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """Raise ``ValueError`` naming the field and the allowed range."""

        def need(ok: bool, name: str, allowed: str):
            if not ok:
                raise ValueError(f"config field '{name}' must be {allowed}, got {getattr(self, name)!r}")

        need(self.algo in ALGOS, "algo", f"one of {list(ALGOS)}")
        for name in ("episodes", "num_envs", "num_seeds", "hidden", "layers", "batch_size",
                     "buffer_size", "target_period", "train_every", "updates_per_round",
                     "eval_every", "keep_checkpoints"):
            need(isinstance(getattr(self, name), int) and getattr(self, name) >= 1, name, "an integer >= 1")
        need(isinstance(self.seed_offset, int) and self.seed_offset >= 0, "seed_offset",
             "an integer >= 0")
        need(isinstance(self.seed_block, int) and self.seed_block >= 1, "seed_block",
             "an integer >= 1")
        need(isinstance(self.seed_threads, int) and self.seed_threads >= 0, "seed_threads",
             "an integer >= 0 (0: one per CPU core)")
        need(isinstance(self.random_scenarios, bool), "random_scenarios", "true or false")
        need(isinstance(self.tsm_unique, bool), "tsm_unique", "true or false")
        need(self.log in LOG_MODES, "log", f"one of {list(LOG_MODES)}")
        need(isinstance(self.tsm_size, int) and self.tsm_size >= 1, "tsm_size", "an integer >= 1")
        need(isinstance(self.amend_after, int) and self.amend_after >= 0, "amend_after", "an integer >= 0")
        need(0 < self.eta < 1, "eta", "in (0, 1)")
        need(0 < self.w2 < 1, "w2", "in (0, 1)")
        need(0 < self.w3 < 1, "w3", "in (0, 1)")
        need(self.entropy_clip > 0, "entropy_clip", "> 0")
        need(0 <= self.per_alpha <= 1, "per_alpha", "in [0, 1]")
        need(0 <= self.per_beta0 <= 1, "per_beta0", "in [0, 1]")
        need(0 <= self.per_beta1 <= 1, "per_beta1", "in [0, 1]")
        need(self.per_eps > 0, "per_eps", "> 0")
        need(isinstance(self.per_beta_episodes, int) and self.per_beta_episodes >= 0,
             "per_beta_episodes", "an integer >= 0 (0: the run's episodes)")
        need(0 <= self.ppo_lambda <= 1, "ppo_lambda", "in [0, 1]")
        need(0 < self.ppo_clip < 1, "ppo_clip", "in (0, 1)")
        need(isinstance(self.ppo_epochs, int) and self.ppo_epochs >= 1, "ppo_epochs", "an integer >= 1")
        need(isinstance(self.ppo_minibatches, int) and self.ppo_minibatches >= 1, "ppo_minibatches",
             "an integer >= 1")
        need(self.ppo_ent_coef >= 0, "ppo_ent_coef", ">= 0")
        need(self.ppo_vf_coef >= 0, "ppo_vf_coef", ">= 0")
        need(self.ppo_max_grad_norm > 0, "ppo_max_grad_norm", "> 0")
        need(self.apaa_terms in TERMS, "apaa_terms", f"one of {list(TERMS)}")
        need(isinstance(self.iters_per_call, int) and self.iters_per_call >= 0, "iters_per_call",
             "an integer >= 0")
        need(self.lr > 0, "lr", "> 0")
        need(self.l2 >= 0, "l2", ">= 0")
        need(0 <= self.gamma <= 1, "gamma", "in [0, 1]")
        need(0 <= self.eps0 <= 1, "eps0", "in [0, 1]")
        need(0 < self.eps_decay <= 1, "eps_decay", "in (0, 1]")
        need(self.apaa_key in AMEND_KEYS, "apaa_key", f"one of {list(AMEND_KEYS)}")
        need(self.network in NETWORKS, "network", f"one of {list(NETWORKS)}")
        need(self.interface in INTERFACES, "interface", f"one of {list(INTERFACES)}")
        refused = NOT_FOR_ATTENTION if self.network == "attention" else NOT_FOR_PAPER
        for name, why in refused.items():
            default = TrainConfig.__dataclass_fields__[name].default
            if getattr(self, name) != default:
                raise ValueError(
                    f"config field '{name}' does not apply to network={self.network} ({why}); "
                    f"leave it at its default {default!r}, got {getattr(self, name)!r}")
        for name in ("rollout_steps", "attention_dim", "attention_heads",
                     "eval_scenarios"):
            need(isinstance(getattr(self, name), int) and getattr(self, name) >= 1, name,
                 "an integer >= 1")
        need(isinstance(self.search_budget, int) and self.search_budget >= 1, "search_budget",
             "an integer >= 1")
        for name in ("imitation_iterations", "expert_iterations", "ppo_iterations"):
            need(isinstance(getattr(self, name), int) and getattr(self, name) >= 0, name,
                 "an integer >= 0")
        need(0 <= self.imitation_mix <= 1, "imitation_mix", "in [0, 1]")
        need(self.attention_dim % self.attention_heads == 0, "attention_dim",
             f"a multiple of attention_heads={self.attention_heads}")
        for name in ("reward_task", "reward_energy", "reward_move", "reward_collision"):
            need(getattr(self, name) >= 0, name, ">= 0")
        need(self.interface == "motion" or self.network == "attention", "interface",
             "'motion' unless network=attention")
        need(self.network == "mlp" or self.algo in ATTENTION_ALGOS, "algo",
             f"one of {list(ATTENTION_ALGOS)} with network=attention")
        need(self.imitation_margin >= 0, "imitation_margin", ">= 0")
        need(0 <= self.eps_min <= self.eps0, "eps_min", f"in [0, eps0={self.eps0}]")
        need(not (self.network == "attention" and self.algo == "apaa" and self.apaa_key == "index"),
             "apaa_key", "'emergency' or 'weight' with network=attention (target indices mean "
             "nothing across random scenarios)")
        need(self.imitation_iterations == 0 or self.interface == "macro", "imitation_iterations",
             "0 unless interface=macro (the teacher allocates targets)")
        need(self.expert_iterations == 0 or self.interface == "macro", "expert_iterations",
             "0 unless interface=macro (the teacher improves target choices)")
        if self.sizes:
            parse_sizes(self.sizes)
        need(self.num_envs % self.train_every == 0, "num_envs", f"a multiple of train_every={self.train_every}")

    @property
    def iterations(self) -> int:
        """Training iterations per seed: ``ceil(episodes / E)`` (the last one may overshoot)."""
        return -(-self.episodes // self.num_envs)

    @property
    def generalist_iterations(self) -> int:
        """The generalist trainer's length: its phases' iterations together."""
        return self.imitation_iterations + self.expert_iterations + self.ppo_iterations

    @property
    def per_beta_iterations(self) -> int:
        """PER: iterations over which ``beta`` anneals, ``ceil(per_beta_episodes / E)`` (0: the
        run's ``episodes``)."""
        return -(-(self.per_beta_episodes or self.episodes) // self.num_envs)

    @property
    def rounds_per_iteration(self) -> int:
        """Training rounds after each iteration (``E / L``, docs/training.md)."""
        return self.num_envs // self.train_every

    @property
    def chunk_iterations(self) -> int:
        """``K``: iterations per compiled host call."""
        if self.iters_per_call:
            return self.iters_per_call
        return max(1, self.eval_every // self.num_envs)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> TrainConfig:
        """The config a stored record (``config.json``) describes. A field the record lacks
        was added after the run: it takes :data:`BEFORE_IT_EXISTED`'s value where its default
        has changed since, else its default, so an older run is read as what it was."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown config field '{unknown[0]}' (known: {', '.join(sorted(names))})")
        return cls(**{**BEFORE_IT_EXISTED, **data})

    def with_overrides(self, assignments: list[str]) -> TrainConfig:
        """Apply ``name=value`` strings (the CLI's ``--set``), parsing values by field type."""
        fields = {f.name: f for f in dataclasses.fields(self)}
        hints = typing.get_type_hints(type(self))
        updates = {}
        for item in assignments:
            if "=" not in item:
                raise ValueError(f"--set expects name=value, got {item!r}")
            name, raw = item.split("=", 1)
            name = name.strip()
            if name not in fields:
                raise ValueError(f"unknown config field '{name}' (known: {', '.join(sorted(fields))})")
            typ = hints[name]
            try:
                if typ is bool:
                    value = {"true": True, "false": False, "1": True, "0": False}[raw.lower()]
                elif typ is int:
                    value = int(raw)
                elif typ is float:
                    value = float(raw)
                else:
                    value = raw
            except (KeyError, ValueError):
                raise ValueError(f"config field '{name}' expects {typ.__name__}, got {raw!r}") from None
            updates[name] = value
        return dataclasses.replace(self, **updates)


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
    """Each :class:`TrainConfig` field's docstring (whitespace folded), read from this
    module's source with :mod:`tokenize`.

    Not with :mod:`ast` or :func:`inspect.getsource`: CPython 3.11's ``ast.parse`` can fail
    with "AST constructor recursion depth mismatch" while another thread builds a syntax tree,
    and the command line builds its help text in processes that have such threads.
    """
    import io
    import tokenize

    src = Path(__file__).read_text()
    docs: dict[str, str] = {}
    depth, in_class, field, line = 0, False, None, []
    for tok in tokenize.generate_tokens(io.StringIO(src).readline):
        if tok.type == tokenize.INDENT:
            depth += 1
        elif tok.type == tokenize.DEDENT:
            depth -= 1
            in_class = in_class and depth > 0
        elif tok.type == tokenize.NEWLINE:
            words = [t for t in line if t.type not in (tokenize.COMMENT, tokenize.NL)]
            if depth == 0:
                in_class = [t.string for t in words[:2]] == ["class", "TrainConfig"]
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
    """``name (default): docstring`` per field, for ``--help``."""
    docs = field_docs()
    lines = []
    for f in dataclasses.fields(TrainConfig):
        lines.append(f"  {f.name} = {f.default!r}: {docs.get(f.name, '')}")
    return "\n".join(lines)
