"""Where the seed axis of a run lives: one process, or sharded over JAX's multi-process runtime.

The host loop (:mod:`apaa_jax.training.loop`) asks a placement to build its seed-vmapped
programs and to bring results to the host. Either way a program is the width-``B`` seed-block
program of :mod:`apaa_jax.training.seed_blocks`, called once per block.
:class:`LocalPlacement` runs every block in this process. :class:`SeedSharded` splits the seed
axis over every device of every process (``jax.distributed``; CPU collectives through gloo):
each process runs its own whole blocks, so nothing crosses processes during training, and
results are all-gathered for process 0, the only one that writes logs.
"""

from __future__ import annotations

import jax
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from apaa_jax.training.seed_blocks import blocked

SEED_AXIS = "seeds"


class LocalPlacement:
    """Every seed in this process on its default device."""

    is_writer = True
    """This process writes the run directory."""
    distributed = False
    groups = 1
    """Processes the seed axis is split over."""

    def put_keys(self, keys):
        return keys

    def vmap_jit(self, fn, block: int = 1, threads: int = 0, donate: bool = False):
        """``fn`` over the leading seed axis of every argument and result, one compiled
        ``jit(vmap(fn))`` of width ``block`` per seed block, ``threads`` blocks at a time;
        ``donate``: the first argument's buffers go to the program (see ``blocked``)."""
        return blocked(fn, block, threads, donate)

    def to_host(self, tree):
        """``tree`` as NumPy arrays holding every seed."""
        return jax.tree.map(np.asarray, tree)

    def sync(self, name: str) -> None:
        del name


class SeedSharded:
    """The seed axis split over a 1-D mesh of all processes, one CPU device each.

    The computed seeds (whole seed blocks, their count a multiple of ``P`` blocks) are split
    evenly: each process holds whole blocks. The runner state is a global ``jax.Array``
    sharded along the seed axis (``NamedSharding``), which is what Orbax checkpoints and what
    the logs are all-gathered from; but each process runs *the same* block program a single
    process would run, fed with its own shard. (Running the shard inside ``shard_map``
    instead compiles a different program, whose last-bit differences made long runs drift
    apart from single-process ones.)
    """

    distributed = True

    def __init__(self, devices=None):
        devices = jax.devices() if devices is None else devices
        if jax.local_device_count() != 1:
            raise ValueError("a distributed sweep runs one CPU device per process (start one "
                             f"process per core), this process has {jax.local_device_count()}")
        self.mesh = Mesh(np.asarray(devices), (SEED_AXIS,))
        self.sharding = NamedSharding(self.mesh, P(SEED_AXIS))
        self.is_writer = jax.process_index() == 0

    @property
    def num_devices(self) -> int:
        return self.mesh.devices.size

    def put_keys(self, keys):
        """The global ``(S, 2)`` key array, each process holding its own rows."""
        host = np.asarray(keys)
        return jax.make_array_from_callback(host.shape, self.sharding, lambda idx: host[idx])

    def _local(self, tree):
        return jax.tree.map(lambda x: x.addressable_shards[0].data, tree)

    def _global(self, tree):
        n = self.num_devices

        def one(x):
            shape = (x.shape[0] * n, *x.shape[1:])
            return jax.make_array_from_single_device_arrays(shape, self.sharding, [x])

        return jax.tree.map(one, tree)

    @property
    def groups(self) -> int:
        return self.num_devices

    def vmap_jit(self, fn, block: int = 1, threads: int = 0, donate: bool = False):
        """The block program on this process's seeds, from and to global seed-sharded arrays;
        one block at a time unless ``threads`` asks for more (a process per core already
        fills the machine). ``donate`` is ignored: the local shard it would give away is a
        buffer of the global array."""
        del donate
        return _LocalProgram(self, blocked(fn, block, threads or 1))

    def to_host(self, tree):
        """All-gather every seed's rows into NumPy arrays on every process."""
        return jax.tree.map(np.asarray, multihost_utils.process_allgather(tree, tiled=True))

    def sync(self, name: str) -> None:
        """Barrier: every process reaches ``name`` before any goes on."""
        multihost_utils.sync_global_devices(name)

    def any_process(self, flag: bool) -> bool:
        """``flag`` on any process (a collective: every process calls it at the same point),
        so that an interrupt seen by one process stops all of them after the same chunk."""
        return bool(np.asarray(multihost_utils.process_allgather(np.asarray([flag]))).any())


class _LocalProgram:
    """A local program behind a global-array interface (see :class:`SeedSharded`)."""

    def __init__(self, placement: SeedSharded, fn):
        self._pl, self._fn = placement, fn

    def __call__(self, *trees):
        return self._pl._global(self._fn(*(self._pl._local(t) for t in trees)))

    def lower(self, *trees):
        lowered = self._fn.lower(*(self._pl._local(t) for t in trees))
        pl = self._pl

        class _Lowered:
            def compile(self):
                return _LocalProgram(pl, lowered.compile())

        return _Lowered()


def initialize_distributed(coordinator: str | None, num_processes: int | None,
                           process_id: int | None) -> None:
    """Join JAX's multi-process runtime with CPU collectives over gloo.

    With all three of ``coordinator``, ``num_processes`` and ``process_id`` left ``None``,
    :func:`jax.distributed.initialize` detects them from the cluster (SLURM, Open MPI, ...).
    """
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes,
                               process_id=process_id)
