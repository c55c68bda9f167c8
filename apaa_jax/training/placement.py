"""Where the seed axis of a run lives: one process, or sharded over JAX's multi-process runtime.

The host loop (:mod:`apaa_jax.training.loop`) asks a placement to build its seed-vmapped
programs and to bring results to the host. :class:`LocalPlacement` is plain ``jit(vmap(f))``.
:class:`SeedSharded` splits the seed axis over every device of every process
(``jax.distributed``; CPU collectives through gloo): each device runs ``vmap(f)`` on its own
block of seeds inside ``shard_map``, so nothing crosses devices during training, and results
are all-gathered for process 0, the only one that writes logs.
"""

from __future__ import annotations

import jax
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

SEED_AXIS = "seeds"


class LocalPlacement:
    """Every seed in this process on its default device."""

    is_writer = True
    """This process writes the run directory."""
    distributed = False

    def put_keys(self, keys):
        return keys

    def vmap_jit(self, fn):
        """``jit(vmap(fn))`` over the leading seed axis of every argument and result."""
        return jax.jit(jax.vmap(fn))

    def to_host(self, tree):
        """``tree`` as NumPy arrays holding every seed."""
        return jax.tree.map(np.asarray, tree)

    def sync(self, name: str) -> None:
        del name

    def check_seeds(self, num_seeds: int) -> None:
        del num_seeds


class SeedSharded:
    """The seed axis split over a 1-D mesh of all devices of all processes.

    Seed ``s`` lives on device ``s // (S / D)``; it runs the same per-seed program as in a
    single process (``seed_keys`` are global), so its results do not depend on the layout.
    """

    distributed = True

    def __init__(self, devices=None):
        devices = jax.devices() if devices is None else devices
        self.mesh = Mesh(np.asarray(devices), (SEED_AXIS,))
        self.sharding = NamedSharding(self.mesh, P(SEED_AXIS))
        self.is_writer = jax.process_index() == 0

    @property
    def num_devices(self) -> int:
        return self.mesh.devices.size

    def check_seeds(self, num_seeds: int) -> None:
        if num_seeds % self.num_devices:
            raise ValueError(
                f"--seeds must be a multiple of the number of devices over all processes "
                f"({self.num_devices}: {jax.process_count()} process(es) x "
                f"{jax.local_device_count()} device(s)), got {num_seeds}"
            )

    def put_keys(self, keys):
        """The global ``(S, 2)`` key array, each process holding its devices' rows."""
        host = np.asarray(keys)
        return jax.make_array_from_callback(host.shape, self.sharding, lambda idx: host[idx])

    def vmap_jit(self, fn):
        # No collectives inside (seeds are independent), so the varying-axes check, which
        # rejects scan carries initialised from constants, has nothing to protect.
        mapped = jax.shard_map(jax.vmap(fn), mesh=self.mesh, in_specs=P(SEED_AXIS),
                               out_specs=P(SEED_AXIS), check_vma=False)
        return jax.jit(mapped)

    def to_host(self, tree):
        """All-gather every seed's rows into NumPy arrays on every process."""
        return jax.tree.map(np.asarray, multihost_utils.process_allgather(tree, tiled=True))

    def sync(self, name: str) -> None:
        """Barrier: every process reaches ``name`` before any goes on."""
        multihost_utils.sync_global_devices(name)


def initialize_distributed(coordinator: str | None, num_processes: int | None,
                           process_id: int | None, local_devices: int | None = None) -> None:
    """Join JAX's multi-process runtime with CPU collectives over gloo.

    With all three of ``coordinator``, ``num_processes`` and ``process_id`` left ``None``,
    :func:`jax.distributed.initialize` detects them from the cluster (SLURM, Open MPI, ...).
    ``local_devices`` splits this process's CPU into that many XLA devices.
    """
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    if local_devices is not None:
        jax.config.update("jax_num_cpu_devices", int(local_devices))
    jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes,
                               process_id=process_id)
