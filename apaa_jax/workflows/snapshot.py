"""A finished run's state after its first episodes, recomputed with the run's own program.

The paper shows APAA's task sequence matrix and amendment matrix after 50 iterations
(Tables 1-2). A run keeps only its newest checkpoints, so the early state is recomputed: the
run's own ``init`` and ``chunk``, with its seed blocks, from the same keys. Training is a
pure function of the key and the number of iterations, so this is the state the run held at
that episode; :func:`state_after` checks it by comparing the recomputed episodes' metrics
with the run's own logged ones, as the log writes them.
"""

from __future__ import annotations

from apaa_jax.training.loop import chunk_fn, programs
from apaa_jax.training.make_train import seed_keys
from apaa_jax.training.metrics_log import format_rows, training_rows
from apaa_jax.training.placement import LocalPlacement
from apaa_jax.training.seed_blocks import SeedLayout


def state_after(result, episodes: int):
    """``(runner state of the run's seeds after ``episodes`` training episodes, matches)``;
    ``matches`` is True when the recomputed episodes' logged metrics equal the run's.

    ``episodes`` must be a positive multiple of the run's ``num_envs`` and at most its length.
    """
    config = result.config
    E = config.num_envs
    if not (isinstance(episodes, int) and 0 < episodes <= result.episodes and episodes % E == 0):
        raise ValueError(f"episodes must be a multiple of num_envs = {E} in 1..{result.episodes} "
                         f"(the run's length), got {episodes!r}")
    pl = LocalPlacement()
    layout = SeedLayout.of(config, groups=pl.groups)
    # The run's own programs and chunk lengths (K iterations per call, then the rest): in the
    # process that trained, the very executables it ran (nothing traced or compiled again),
    # else the same programs built anew, so the replay takes exactly the run's path.
    progs = programs(config, result.env_params, pl)
    rs = progs["init"](pl.put_keys(seed_keys(config, layout.indices())))
    K, done, target, ours = config.chunk_iterations, 0, episodes // E, []
    while done < target:
        k = min(K, target - done)
        rs, outs = chunk_fn(config, result.env_params, k, rs, pl)(rs)
        outs = layout.select(pl.to_host(outs))
        ours += list(format_rows(training_rows(outs["metrics"], outs["epsilon"], done * E)))
        done += k
    logged = result.metrics
    sel = logged["episode"] <= episodes
    theirs = format_rows(zip(*(logged[c][sel] for c in logged)))
    key = (lambda r: (int(r[0]), int(r[1])))
    matches = sorted(ours, key=key) == sorted(theirs, key=key)
    return layout.select(rs), matches
