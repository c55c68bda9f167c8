"""Ctrl-C at a safe point: the host loops finish the compiled call in flight, save a
checkpoint, then raise :class:`Interrupted`.

Inside :func:`deferred` a first SIGINT only sets a flag; the loops look at it after each
chunk (:func:`requested`) and stop there, so a run interrupted at episode ``N`` is the
checkpoint at ``N`` and its resume gives exactly the numbers of an uninterrupted run. A
second SIGINT raises ``KeyboardInterrupt`` at once (the last checkpoint still stands).
:class:`Interrupted` is a ``KeyboardInterrupt``, so code that does not catch it stops as on
any Ctrl-C.
"""

from __future__ import annotations

import contextlib
import signal
import threading

_STATE = {"requested": False, "depth": 0, "last": None}


class Interrupted(KeyboardInterrupt):
    """A run stopped by SIGINT at a checkpoint: ``done`` of ``total`` ``unit``s."""

    def __init__(self, done: int, total: int, unit: str = "episode", where: str | None = None):
        super().__init__(f"interrupted at {unit} {done} of {total}")
        self.done, self.total, self.unit, self.where = int(done), int(total), unit, where

    def line(self, resume_command: str) -> str:
        """``"interrupted at episode N of M; resume with: CMD"`` (``where`` in brackets)."""
        where = f" ({self.where})" if self.where else ""
        return (f"interrupted at {self.unit} {self.done} of {self.total}{where}; "
                f"resume with: {resume_command}")


def _handler(signum, frame):
    del signum, frame
    if _STATE["requested"]:
        raise KeyboardInterrupt
    _STATE["requested"] = True


@contextlib.contextmanager
def deferred():
    """While active (nested uses share one flag), SIGINT is deferred to the next safe point.

    Outside the main thread, where signal handlers cannot be set, it changes nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    outer = _STATE["depth"] == 0
    old = signal.getsignal(signal.SIGINT) if outer else None
    if outer:
        _STATE["requested"] = False
        signal.signal(signal.SIGINT, _handler)
    _STATE["depth"] += 1
    try:
        yield
    finally:
        _STATE["depth"] -= 1
        if outer:
            signal.signal(signal.SIGINT, old)
            _STATE["requested"] = False


def requested() -> bool:
    """A SIGINT arrived since the outermost :func:`deferred` began."""
    return _STATE["requested"]


def request() -> None:
    """Act as if SIGINT arrived (a launcher forwarding an interrupt, or a test)."""
    _STATE["requested"] = True


def note(done: int, total: int, unit: str = "episode", where: str | None = None) -> None:
    """Record the newest safe point (a checkpoint at ``done`` of ``total``)."""
    _STATE["last"] = (int(done), int(total), unit, where)


def last_safe_point():
    """``(done, total, unit, where)`` of the newest :func:`note`, or ``None``."""
    return _STATE["last"]


def stop_here(done: int, total: int, unit: str = "episode", where: str | None = None):
    """Raise :class:`Interrupted` at ``done`` of ``total`` (after the caller's checkpoint)."""
    note(done, total, unit, where)
    raise Interrupted(done, total, unit, where)
