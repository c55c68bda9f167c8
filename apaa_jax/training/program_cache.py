"""Compiled programs kept per configuration in the process, for every trainer.

Resuming or re-running the same configuration in one process (``compare --resume``, a
notebook, ``--max-minutes`` then ``--resume`` from Python, the tests) then skips tracing and
compiling. A trainer's programs are pure functions of its configuration, its scenario and
the JAX and XLA flags, which make the key, so reuse cannot change a result.
"""

from __future__ import annotations

import hashlib
import json
import os

import jax
import numpy as np

from apaa_jax.training.provenance import jax_config

PROGRAM_CACHE_SIZE = 4
"""How many configurations' programs each trainer keeps in memory."""


def params_key(env_params) -> str:
    """A digest of everything in ``env_params``: its structure and every array's bytes."""
    leaves, treedef = jax.tree.flatten(env_params)
    h = hashlib.sha256(str(treedef).encode())
    for x in leaves:
        a = np.asarray(x)
        h.update(f"{a.dtype}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


class ProgramCache:
    """The ``size`` most recently used entries, keyed by the caller's parts plus the JAX
    configuration and ``XLA_FLAGS`` of the moment."""

    def __init__(self, size: int):
        self.size = size
        self._entries: dict = {}

    def get(self, parts: tuple, build):
        """The entry for ``parts`` (built with ``build()`` the first time)."""
        key = (*parts, json.dumps(jax_config(), sort_keys=True), os.environ.get("XLA_FLAGS"))
        entry = self._entries.pop(key, None) or build()
        self._entries[key] = entry  # most recently used last
        while len(self._entries) > self.size:
            self._entries.pop(next(iter(self._entries)))
        return entry

    def clear(self) -> None:
        self._entries.clear()

    def __len__(self) -> int:
        return len(self._entries)
