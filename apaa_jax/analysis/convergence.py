"""How fast a learning curve converges, and the definition a report states beside it.

Rewards can be negative, so "90 % of the final TCR" is not read as ``0.9 * final`` (which is
above ``final`` when ``final < 0``). It is read on the distance a curve travels: the first
episode whose moving average has covered ``fraction`` of the way from the curve's start to
a target level, upward or downward. :func:`definition` is the sentence that says so, with the
run's windows filled in.
"""

from __future__ import annotations

from apaa_jax.analysis.windows import final_label


def definition(fraction: float = 0.9, window: int = 50, last: int = 500,
               target: str = "its own final level") -> str:
    """The stated definition of "episodes to ``fraction``", with the windows actually used."""
    pct = f"{fraction:.0%}".replace("%", " %")
    return (f"first episode whose {window}-episode moving average has covered {pct} of the "
            f"way from the curve's start (its first {window} episodes) to {target} (mean of "
            f"{final_label(last)}); a falling curve is read the same way downward, so negative "
            "rewards are handled; 'never' if it is not reached")


def settle_definition(band: float = 0.1, window: int = 50, last: int = 500) -> str:
    """The stated definition of "converged at" (Table 9), with the windows actually used."""
    pct = f"{band:.0%}".replace("%", " %")
    return (f"first episode from which the {window}-episode moving average of TCR stays, to "
            f"the end of the run, within ± {pct} of the distance the curve travelled (from the "
            f"mean of its first {window} episodes to its final level, the mean of "
            f"{final_label(last)}) around that final level; 'never' if it is outside the band "
            "at the last episode")
