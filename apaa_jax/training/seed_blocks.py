"""Canonical seed blocks: seed ``s`` is the same run alone or inside any sweep.

XLA compiles a program for the shapes it is given, and a ``vmap`` over 1 seed, 2 seeds or
10 seeds is three different programs that may round a few operations differently; chaotic
training then turns one ulp into a different run after a few hundred episodes. So a run never
vmaps over "however many seeds were asked for". It runs one program of a fixed width, the
*seed block* ``B`` (``TrainConfig.seed_block``), once per block:

- global seed indices are cut into blocks ``[0, B)``, ``[B, 2B)``, ...; seed ``s`` always
  runs in block ``s // B`` at lane ``s % B``;
- a run of seeds ``o .. o+S-1`` computes every block those seeds touch, whole: the other lanes
  are the real neighbouring seeds (computed and discarded), so the program *and* its inputs are
  the ones any other run containing seed ``s`` feeds it;
- a ``jax.distributed`` run of ``P`` processes pads the block count to a multiple of ``P``, so
  each process holds whole blocks.

Blocks are separate calls of one compiled executable, dispatched from a small thread pool so
that blocks run on several cores at once (XLA runs one program on about one core here). The
thread count never changes a number.
"""

from __future__ import annotations

import dataclasses
import os
from concurrent.futures import ThreadPoolExecutor

import jax
import jax.numpy as jnp
import numpy as np


@dataclasses.dataclass(frozen=True)
class SeedLayout:
    """The seeds a run computes: ``count`` seeds from global index ``offset``, in blocks of
    ``block``, padded to a multiple of ``block * groups`` (``groups``: processes)."""

    offset: int
    count: int
    block: int = 1
    groups: int = 1

    @classmethod
    def of(cls, config, groups: int = 1) -> SeedLayout:
        return cls(offset=config.seed_offset, count=config.num_seeds, block=config.seed_block,
                   groups=groups)

    @property
    def start(self) -> int:
        """Global index of the first computed seed (the first seed's block start)."""
        return self.offset // self.block * self.block

    @property
    def padded(self) -> int:
        """Seeds computed: whole blocks, a multiple of ``block * groups``."""
        unit = self.block * self.groups
        return -(-(self.offset + self.count - self.start) // unit) * unit

    @property
    def blocks(self) -> int:
        return self.padded // self.block

    @property
    def lanes(self) -> slice:
        """Where the asked-for seeds sit along the computed seed axis."""
        first = self.offset - self.start
        return slice(first, first + self.count)

    def indices(self) -> np.ndarray:
        """Global seed index of every computed lane."""
        return np.arange(self.start, self.start + self.padded)

    def select(self, tree):
        """``tree`` (leading axis: computed seeds) cut to the asked-for seeds."""
        lanes = self.lanes
        if lanes == slice(0, self.padded):
            return tree
        return jax.tree.map(lambda x: x[lanes], tree)

    @classmethod
    def from_dict(cls, d: dict) -> SeedLayout:
        """The layout a ``config.json`` recorded (:meth:`to_dict`)."""
        return cls(offset=int(d["first_seed"]), count=int(d["seeds"]), block=int(d["seed_block"]),
                   groups=int(d.get("processes", 1)))

    def to_dict(self) -> dict:
        """What ``config.json`` records as ``layout``."""
        return {"seed_block": self.block, "first_seed": self.offset, "seeds": self.count,
                "computed_seeds": [int(self.start), int(self.start + self.padded)],
                "processes": self.groups}


def auto_threads(requested: int, blocks: int) -> int:
    """Threads dispatching blocks: ``requested``, or (0) one per CPU core this process may run
    on (a ``sweep`` worker pinned to one core gets one), at most one per block."""
    if requested > 0:
        n = requested
    elif hasattr(os, "sched_getaffinity"):
        n = len(os.sched_getaffinity(0))
    else:
        n = os.cpu_count() or 1
    return max(1, min(n, blocks))


class BlockedProgram:
    """``jit(vmap(fn))`` compiled for ``block`` seeds, applied block by block to a leading seed
    axis that is a multiple of ``block``; results concatenated back in seed order."""

    def __init__(self, fn, block: int, threads: int = 0):
        self._fn, self.block, self.threads = fn, block, threads

    def _blocks(self, trees):
        leaves, treedef = jax.tree.flatten(trees)
        n = leaves[0].shape[0]
        if n % self.block:
            raise ValueError(f"{n} seeds is not a whole number of seed blocks of {self.block}")
        count = n // self.block
        if count == 1:
            return [trees]
        parts = [jnp.split(x, count) for x in leaves]
        return [treedef.unflatten([p[i] for p in parts]) for i in range(count)]

    def __call__(self, *trees):
        blocks = self._blocks(trees)
        if len(blocks) == 1:
            return self._fn(*blocks[0])
        threads = auto_threads(self.threads, len(blocks))
        if threads == 1:
            outs = [self._fn(*b) for b in blocks]
        else:
            with ThreadPoolExecutor(threads) as pool:
                outs = list(pool.map(lambda b: jax.block_until_ready(self._fn(*b)), blocks))
        return jax.tree.map(lambda *xs: jnp.concatenate(xs), *outs)

    def lower(self, *trees):
        """Lower for one block's shapes; ``.compile()`` gives the compiled BlockedProgram."""
        lowered = self._fn.lower(*self._blocks(trees)[0])
        block, threads = self.block, self.threads

        class _Lowered:
            def compile(self):
                return BlockedProgram(lowered.compile(), block, threads)

        return _Lowered()


def blocked(fn, block: int, threads: int = 0, donate: bool = False) -> BlockedProgram:
    """``fn`` (one seed) as a :class:`BlockedProgram` of width ``block``; ``donate`` gives the
    first argument's buffers to the program (the caller must not use that argument again):
    a state the program updates in place, not copied at every call. It changes no number."""
    return BlockedProgram(jax.jit(jax.vmap(fn), donate_argnums=(0,) if donate else ()), block,
                          threads)
