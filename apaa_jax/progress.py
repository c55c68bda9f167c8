"""Progress bars of the host loops and the CLI (tqdm on stderr), with named fields.

:class:`Bar` shows ``TCR``, ``epsilon`` (only for learners that explore by epsilon) and
``ep/s`` and prints its final line once. :func:`ticker` shows elapsed time while one long
compiled call (a beam search) runs, from a background thread.
"""

from __future__ import annotations

import contextlib
import sys
import threading


class Bar:
    """A tqdm bar over ``total`` units whose fields are set by :meth:`advance`; its final
    line is printed once (tqdm's ``close`` would repeat a line already shown)."""

    def __init__(self, total: int, *, initial: int = 0, unit: str = "ep", desc: str = "",
                 enabled: bool = True):
        from tqdm.auto import tqdm

        self.total = total
        # No rate of tqdm's own: the fields carry the rate that means something (``ep/s``:
        # episodes of all seeds per second of training).
        self._bar = tqdm(total=total, initial=initial, unit=unit, desc=desc, disable=not enabled,
                         file=sys.stderr, dynamic_ncols=True,
                         bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} {unit} "
                                    "[{elapsed}<{remaining}{postfix}]")
        self._shown = None
        draw = self._bar.display

        def display(*args, **kwargs):
            self._shown = (self._bar.n, str(getattr(self._bar, "postfix", None)))
            return draw(*args, **kwargs)

        self._bar.display = display

    def advance(self, n: int, fields: dict | None = None) -> None:
        """Move ``n`` units on and show ``fields`` (names as given: ``TCR``, ``ep/s``...)."""
        if fields:
            self._bar.set_postfix(fields, refresh=False)
        self._bar.update(n)

    def close(self) -> None:
        bar = self._bar
        if self._shown == (bar.n, str(getattr(bar, "postfix", None))):  # already on screen
            bar.display = lambda *args, **kwargs: None
        bar.close()


def train_fields(tcr: float, rate: float, epsilon: float | None = None) -> dict:
    """The training bar's fields: ``TCR``, ``epsilon`` (``None`` leaves it out, as for PPO)
    and ``ep/s`` (seed-episodes per second)."""
    out = {"TCR": f"{tcr:.1f}"}
    if epsilon is not None:
        out["epsilon"] = f"{epsilon:.3f}"
    out["ep/s"] = f"{rate:.0f}"
    return out


@contextlib.contextmanager
def ticker(desc: str, enabled: bool = True, every: float = 0.5):
    """Elapsed seconds on stderr while the ``with`` body runs (one final line)."""
    if not enabled:
        yield
        return
    from tqdm.auto import tqdm

    bar = tqdm(total=None, desc=desc, file=sys.stderr, dynamic_ncols=True,
               bar_format="{desc}: {elapsed}")
    shown = {"text": None}
    draw = bar.display

    def display(*args, **kwargs):
        shown["text"] = str(bar)
        return draw(*args, **kwargs)

    bar.display = display
    stop = threading.Event()

    def tick():
        while not stop.wait(every):
            bar.refresh()

    thread = threading.Thread(target=tick, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()
        if shown["text"] == str(bar):  # the final line is on screen already
            bar.display = lambda *args, **kwargs: None
        bar.close()
