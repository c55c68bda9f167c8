"""TensorBoard event files of a run (``TrainConfig.log = "tensorboard"``, ``train --log
tensorboard``): one directory per seed, ``<run>/tensorboard/seed_<s>/``.

The host loop hands over the very rows it appends to ``metrics.csv`` and ``eval.csv`` (the
logged text, 6 significant digits), so the event files show exactly the logged numbers;
nothing here touches the compiled program, and turning it on or off changes no result.
Scalars are ``train/<column>`` per training episode and ``eval/<column>`` per greedy
evaluation, with the episode as the step. The writer is ``tensorboardX`` (the
``tensorboard`` extra), imported only when a run asks for it.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from apaa_jax.env.extras import require


def _tensorboardx(module: str = "tensorboardX"):
    return require(module, "tensorboard", "TrainConfig.log='tensorboard' (train --log "
                   "tensorboard)", "or train with log='none' (--log none)")


def _summary_writer():
    return _tensorboardx().SummaryWriter


def check_available() -> None:
    """Raise :class:`~apaa_jax.env.extras.MissingExtra` (an ``ImportError``) naming the
    ``tensorboard`` extra if tensorboardX is missing (before a run starts, not after its
    first chunk)."""
    _summary_writer()


class EventLog:
    """Per-seed event writers under ``root``; ``purge_step`` (a resumed run: the first
    episode after its checkpoint) tells TensorBoard to drop the events an interrupted
    segment wrote past the checkpoint."""

    def __init__(self, root, num_seeds: int, purge_step: int | None = None):
        writer = _summary_writer()
        self.root = Path(root)
        self.writers = [writer(str(self.root / f"seed_{s}"), purge_step=purge_step,
                               flush_secs=3600) for s in range(num_seeds)]

    def add(self, kind: str, columns, rows) -> None:
        """Rows of a log (``metrics.csv`` as ``kind="train"``, ``eval.csv`` as ``"eval"``, a
        generalist's ``curve.csv`` as ``"curve"``): values in ``columns`` order, ``seed`` and
        the step (``episode``, else ``iteration``) among them."""
        names = list(columns)
        i_seed = names.index("seed")
        i_ep = names.index("episode" if "episode" in names else "iteration")
        for r in rows:
            w = self.writers[int(float(r[i_seed]))]
            step = int(float(r[i_ep]))
            for i, name in enumerate(names):
                if i not in (i_seed, i_ep):
                    w.add_scalar(f"{kind}/{name}", float(r[i]), step)

    def add_columns(self, kind: str, data: dict) -> None:
        """The same from columns (:func:`apaa_jax.training.metrics_log.read_csv`)."""
        if data:
            names = list(data)
            self.add(kind, names, zip(*(data[c] for c in names)))

    def flush(self) -> None:
        for w in self.writers:
            w.flush()

    def close(self) -> None:
        for w in self.writers:
            w.close()


def _records(path: Path):
    """The payloads of a TFRecord file (length, crc, payload, crc; crcs not checked)."""
    data = path.read_bytes()
    pos = 0
    while pos + 12 <= len(data):
        (length,) = struct.unpack("<Q", data[pos:pos + 8])
        start = pos + 12
        yield data[start:start + length]
        pos = start + length + 4


def read_scalars(logdir) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{tag: (steps, values)}`` of every scalar in the event files under ``logdir`` (one
    seed's directory), in file order; a step written again after a purge replaces the old
    one, as TensorBoard shows it."""
    event_pb2 = _tensorboardx("tensorboardX.proto.event_pb2")

    by_tag: dict[str, dict[int, float]] = {}
    for path in sorted(Path(logdir).glob("events.out.tfevents.*")):
        for payload in _records(path):
            ev = event_pb2.Event.FromString(payload)
            if ev.HasField("session_log") and ev.step:  # purge: later segment restarts here
                for steps in by_tag.values():
                    for k in [k for k in steps if k >= ev.step]:
                        del steps[k]
            for v in ev.summary.value:
                by_tag.setdefault(v.tag, {})[int(ev.step)] = float(v.simple_value)
    return {tag: (np.array(sorted(d)), np.array([d[k] for k in sorted(d)], np.float32))
            for tag, d in by_tag.items()}
