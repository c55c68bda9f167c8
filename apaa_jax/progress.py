"""Progress bars of the host loops and the CLI (tqdm on stderr), with named fields.

:class:`Bar` shows ``TCR``, ``epsilon`` (only for learners that explore by epsilon) and
``ep/s`` and prints its final line once; its time left is the average rate of the work so
far (seconds spent compiling left out, :meth:`Bar.exclude`), not tqdm's smoothed rate of the
latest updates, which a slow first update (or a compile in the middle) throws off for many
updates after it. :func:`ticker` shows elapsed time while one long compiled call (a beam
search) runs, from a background thread.
"""

from __future__ import annotations

import contextlib
import sys
import threading


def steady_rate(done: float, elapsed: float, excluded: float = 0.0) -> float | None:
    """Units per second of work: ``done`` units in ``elapsed`` seconds, less the ``excluded``
    seconds that were no work on them (compiling); ``None`` before any unit or second."""
    work = elapsed - excluded
    return done / work if done > 0 and work > 0 else None


class Bar:
    """A tqdm bar over ``total`` units whose fields are set by :meth:`advance`; its final
    line is printed once (tqdm's ``close`` would repeat a line already shown).

    The time left is ``(total - n) / rate`` with :func:`steady_rate`: every unit done since
    the bar started over the seconds since, less those :meth:`exclude` named. (tqdm's own
    rate is an exponential average over the latest updates: with 20 updates of a training
    run, one slow update, e.g. one that compiled a program, swung the estimate from 14 to 6
    minutes.) ``clock`` replaces ``time.time`` (tests)."""

    def __init__(self, total: int, *, initial: int = 0, unit: str = "ep", desc: str = "",
                 enabled: bool = True, clock=None):
        from tqdm.auto import tqdm

        self.excluded = 0.0

        class _Steady(tqdm):
            @property
            def format_dict(inner):
                d = super().format_dict
                # ``rate`` only feeds the time left here (the bar format shows no rate).
                d["rate"] = steady_rate(d["n"] - d.get("initial", 0), d["elapsed"],
                                        self.excluded)
                return d

        # No rate of tqdm's own: the fields carry the rate that means something (``ep/s``:
        # episodes of all seeds per second of training).
        kwargs = dict(total=total, initial=initial, unit=unit, desc=desc, disable=not enabled,
                      file=sys.stderr, dynamic_ncols=True,
                      bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} {unit} "
                                 "[{elapsed}<{remaining}{postfix}]")
        self._bar = _Steady(**kwargs)
        if clock is not None and enabled:
            self._bar._time = clock  # tqdm's clock is per instance: restart on this one
            self._bar.start_t = self._bar.last_print_t = clock()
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

    def exclude(self, seconds: float) -> None:
        """Leave ``seconds`` since the bar started (e.g. a compile) out of the rate that
        predicts the time left: they will not come again."""
        self.excluded += seconds

    def remaining_s(self) -> float | None:
        """The time left the bar shows, in seconds (``None`` while it shows ``?``)."""
        d = self._bar.format_dict
        return None if not d["rate"] else (d["total"] - d["n"]) / d["rate"]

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
