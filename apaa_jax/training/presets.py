"""Named sets of config overrides for ``train --preset NAME``."""

from __future__ import annotations

_GENERALIST_COMMON = (
    "network=attention", "interface=macro", "sizes=2x3,3x5,4x6,6x10", "num_envs=32",
    "rollout_steps=32", "attention_dim=32", "attention_heads=4", "lr=0.0003",
    "imitation_iterations=80", "eval_scenarios=128",
    "reward_energy=0.1", "reward_move=0",
)
_GENERALIST_Q = (
    "batch_size=128", "buffer_size=16384", "updates_per_round=4", "target_period=250",
    "eps0=0.2", "eps_decay=0.995", "eps_min=0.02", "learn_iterations=1000", "iters_per_call=20",
)

PRESETS = {
    "generalist": ("algo=ppo", *_GENERALIST_COMMON, "expert_iterations=40", "learn_iterations=0",
                   "search_budget=2", "ppo_epochs=8", "ppo_minibatches=4", "ppo_ent_coef=0.001",
                   "iters_per_call=5"),
    "generalist-ppo": ("algo=ppo", *_GENERALIST_COMMON, "learn_iterations=1000",
                       "iters_per_call=20", "ppo_epochs=2", "ppo_minibatches=4",
                       "ppo_ent_coef=0.001"),
    "generalist-ddqn": ("algo=ddqn", *_GENERALIST_COMMON, *_GENERALIST_Q),
    "generalist-apaa": ("algo=apaa", *_GENERALIST_COMMON, *_GENERALIST_Q, "apaa_key=emergency"),
}
"""``generalist``: the shipped generalist's recipe (``learned``, docs/generalization.md): the
attention network with macro actions on random scenarios of four sizes side by side, an
imitation warm start on the coalition allocator, then 40 iterations of expert iteration (the
network improved by rollouts of itself, 2 candidates per AUV, labels the states it visits and
is distilled on them, 8 epochs per batch); about 45 minutes on two cores. The training reward
keeps the completion and collision terms, scales the energy term by 0.1 and drops the move
term: with the paper's weights PPO unlearns salvaging (the measured run in
docs/generalization.md).

``generalist-ppo``: the first shipped recipe (``learned-v1``): the same warm start, then PPO-Clip
(1000 iterations; the shipped run stopped at its 28-minute limit).

``generalist-ddqn`` and ``generalist-apaa``: the same sizes, network, warm start and reward
with Double DQN (a 16384-row pool per size, 4 updates of 128 rows per size per iteration,
epsilon from 0.2 to a floor of 0.02), and DDQN with the amendment keyed by emergency rank."""


def preset_overrides(name: str) -> list[str]:
    """The ``--set`` strings of preset ``name``; the error lists the known presets."""
    if name not in PRESETS:
        raise ValueError(f"--preset must be one of {sorted(PRESETS)}, got {name!r}")
    return list(PRESETS[name])
