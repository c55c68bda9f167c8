"""Where the seed axis lives (:mod:`apaa_jax.training.placement`), by hand and without
training: what each placement hands to the seed-block program, the one-process mesh of
:class:`SeedSharded`, its refusal of several devices, and how the multi-process runtime is
joined. (A one-process ``SeedSharded`` training run against the local one is in
``test_training.py``; two real processes are in ``test_sweep.py``.)"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.sharding import PartitionSpec

from apaa_jax.training import placement as pl
from apaa_jax.training.seed_blocks import BlockedProgram


def _double(x):
    return 2.0 * x


def test_the_local_placement_passes_its_block_threads_and_donation():
    local = pl.LocalPlacement()
    assert (local.is_writer, local.distributed, local.groups) == (True, False, 1)
    prog = local.vmap_jit(_double, 2, 3, True)
    assert isinstance(prog, BlockedProgram) and (prog.block, prog.threads) == (2, 3)
    x = jnp.arange(8.0).reshape(4, 2)  # 4 seeds: two blocks of 2
    np.testing.assert_array_equal(np.asarray(prog(x)), 2.0 * np.arange(8.0).reshape(4, 2))
    one = jnp.ones((2, 2))  # one block: the argument itself goes to the program
    prog(one)
    assert one.is_deleted()  # donated: the program took the buffer
    kept = jnp.ones((2, 2))
    local.vmap_jit(_double, 2, 0, False)(kept)
    assert not kept.is_deleted()
    # The defaults: one seed per block, threads by the machine, nothing donated.
    plain = local.vmap_jit(_double)
    assert (plain.block, plain.threads) == (1, 0)
    y = jnp.ones((1, 2))  # one seed: one block, the argument itself
    plain(y)
    assert not y.is_deleted()
    keys = jnp.zeros((3, 2), jnp.uint32)
    assert local.put_keys(keys) is keys
    host = local.to_host({"a": jnp.ones(2)})
    assert isinstance(host["a"], np.ndarray)


def test_seed_sharded_over_one_process():
    sharded = pl.SeedSharded()
    assert sharded.mesh.axis_names == (pl.SEED_AXIS,) == ("seeds",)
    assert sharded.sharding.spec == PartitionSpec("seeds")
    assert sharded.mesh.devices.tolist() == jax.devices()
    keys = sharded.put_keys(np.arange(6, dtype=np.uint32).reshape(3, 2))
    assert isinstance(keys, jax.Array) and keys.sharding == sharded.sharding
    np.testing.assert_array_equal(np.asarray(keys), np.arange(6).reshape(3, 2))
    # The block program: the block given, one block at a time unless threads asks for more;
    # donation is never passed on (the local shard belongs to the global array).
    for threads, want in ((0, 1), (3, 3)):
        prog = sharded.vmap_jit(_double, 2, threads, True)
        inner = prog._fn  # noqa: SLF001
        assert isinstance(inner, BlockedProgram) and (inner.block, inner.threads) == (2, want)
    x = sharded.put_keys(np.arange(8.0, dtype=np.float32).reshape(4, 2))
    out = sharded.vmap_jit(_double, 2, 0, True)(x)
    assert not x.is_deleted() and out.sharding == sharded.sharding
    np.testing.assert_array_equal(np.asarray(out), 2.0 * np.arange(8.0).reshape(4, 2))
    compiled = sharded.vmap_jit(_double, 2).lower(x).compile()
    np.testing.assert_array_equal(np.asarray(compiled(x)), np.asarray(out))
    # A default-width program is one seed per block.
    assert sharded.vmap_jit(_double)._fn.block == 1  # noqa: SLF001


def test_seed_sharded_refuses_a_process_of_several_devices(monkeypatch):
    monkeypatch.setattr(jax, "local_device_count", lambda: 2)
    with pytest.raises(ValueError) as err:
        pl.SeedSharded()
    assert str(err.value) == ("a distributed sweep runs one CPU device per process (start one "
                              "process per core), this process has 2")


def test_the_devices_given_make_the_mesh(monkeypatch):
    # The devices named, not jax.devices(): a stand-in list of the one device, as an object
    # array, is what the mesh is built from.
    seen = []
    real = pl.Mesh

    def mesh(devices, axes):
        seen.append(list(devices))
        return real(devices, axes)

    monkeypatch.setattr(pl, "Mesh", mesh)
    monkeypatch.setattr(jax, "devices", lambda: pytest.fail("jax.devices() called"))
    pl.SeedSharded(devices=[jax.local_devices()[0]])
    assert seen == [[jax.local_devices()[0]]]


def test_joining_the_runtime_uses_gloo_and_passes_every_setting(monkeypatch):
    calls = []
    monkeypatch.setattr(jax.config, "update", lambda *a: calls.append(("update", a)))
    monkeypatch.setattr(jax.distributed, "initialize",
                        lambda **kw: calls.append(("initialize", kw)))
    pl.initialize_distributed("host:1234", 4, 2)
    assert calls == [("update", ("jax_cpu_collectives_implementation", "gloo")),
                     ("initialize", {"coordinator_address": "host:1234", "num_processes": 4,
                                     "process_id": 2})]
    calls.clear()
    pl.initialize_distributed(None, None, None)  # detected from the cluster
    assert calls[1] == ("initialize", {"coordinator_address": None, "num_processes": None,
                                       "process_id": None})
