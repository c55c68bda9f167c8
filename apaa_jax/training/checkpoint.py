"""Orbax checkpoints of the (seed-batched) runner state, with clear errors."""

from __future__ import annotations

import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp


class CheckpointError(RuntimeError):
    """A checkpoint is missing, corrupt, or does not match the run's configuration."""


class Checkpointer:
    """Numbered checkpoints under ``directory``, keeping the newest ``keep``."""

    def __init__(self, directory, keep: int = 3):
        self.directory = Path(directory).resolve()
        options = ocp.CheckpointManagerOptions(max_to_keep=keep, enable_async_checkpointing=False,
                                               create=True)
        self._mgr = ocp.CheckpointManager(os.fspath(self.directory), options=options)

    def save(self, step: int, state) -> None:
        self._mgr.save(step, args=ocp.args.StandardSave(state))
        self._mgr.wait_until_finished()

    def latest_step(self) -> int | None:
        self._mgr.reload()
        return self._mgr.latest_step()

    def restore(self, template, step: int | None = None, keep_sharding: bool = False):
        """Restore into the structure, shapes and dtypes of ``template``.

        ``keep_sharding``: restore each array with ``template``'s sharding (a multi-process
        run, where every process reads only its own seeds) instead of as plain local arrays.
        """
        step = self.latest_step() if step is None else step
        if step is None:
            raise CheckpointError(f"no checkpoint found in '{self.directory}'")
        try:
            target = template
            if keep_sharding:
                target = jax.tree.map(
                    lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=x.sharding), template)
            restored = self._mgr.restore(step, args=ocp.args.StandardRestore(target))
        except Exception as err:  # orbax raises many types for corrupt or mismatched files
            msg = " ".join(str(err).split())[:400]
            raise CheckpointError(
                f"checkpoint {step} in '{self.directory}' is corrupt or does not match this "
                f"run's configuration ({type(err).__name__}: {msg}); nothing was restarted"
            ) from err
        _check_like(template, restored, step, self.directory)
        if keep_sharding:
            return restored
        # Plain host-to-device arrays: Orbax's restored arrays carry an explicit sharding,
        # which would make every compiled chunk differ from a fresh run's (a recompile).
        return jax.tree.map(lambda x: jnp.asarray(np.asarray(x)), restored)

    def close(self) -> None:
        self._mgr.close()


def _check_like(template, restored, step, directory) -> None:
    t_leaves, t_def = jax.tree.flatten(template)
    r_leaves, r_def = jax.tree.flatten(restored)
    if t_def != r_def:
        raise CheckpointError(f"checkpoint {step} in '{directory}' has a different structure")
    for a, b in zip(t_leaves, r_leaves):
        if a.shape != b.shape or a.dtype != b.dtype:
            raise CheckpointError(
                f"checkpoint {step} in '{directory}' holds an array of shape {b.shape} {b.dtype} "
                f"where this configuration expects {a.shape} {a.dtype}"
            )
