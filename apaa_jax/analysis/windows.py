"""The windows a report averages over, chosen from the run's length, and their labels.

A 5000-episode run is summarised by its last 500 episodes and a 50-episode moving average;
a 100-episode run cannot be, so every window here is capped by what the run holds, and every
label is written from the window actually used.
"""

from __future__ import annotations

FINAL_EPISODES = 500
"""Preferred length of the "final level" window (a tenth of the paper's 5000 episodes)."""
SMOOTHING_EPISODES = 50
"""Preferred moving-average window of learning curves."""
LAST_EVALUATIONS = 4
"""Preferred number of greedy evaluations per seed that Table 10 averages."""


def plural(n: int, word: str, many: str | None = None) -> str:
    """``"1 seed"``, ``"2 seeds"`` (``many`` for irregular plurals)."""
    return f"{n} {word if n == 1 else (many or word + 's')}"


def final_window(num_episodes: int, preferred: int = FINAL_EPISODES) -> int:
    """Episodes of the final level: ``preferred``, at most half the run, at least 1."""
    return max(1, min(int(preferred), int(num_episodes) // 2))


def smoothing_window(num_episodes: int, preferred: int = SMOOTHING_EPISODES) -> int:
    """Moving-average window: ``preferred``, at most the final window (so the smoothed start
    and the final level do not overlap), at least 1."""
    return max(1, min(int(preferred), final_window(num_episodes)))


def episodes_label(episodes) -> str:
    """``"episode 100"``, ``"episodes 250 and 500"``, ``"episodes 250, 500 and 750"``, or
    ``"episodes 250-5000 (20 of them)"`` past 4."""
    e = [int(x) for x in sorted(episodes)]
    if not e:
        return "no episodes"
    if len(e) == 1:
        return f"episode {e[0]}"
    if len(e) <= 4:
        return "episodes " + ", ".join(map(str, e[:-1])) + f" and {e[-1]}"
    return f"episodes {e[0]}-{e[-1]} ({len(e)} of them)"


def final_label(window: int) -> str:
    """``"the last 50 episodes"`` / ``"the last episode"``."""
    return "the last episode" if window == 1 else f"the last {window} episodes"


def smoothing_label(window: int) -> str:
    """``"50-episode moving average"`` / ``"no smoothing"``."""
    return "no smoothing (raw episodes)" if window <= 1 else f"{window}-episode moving average"


def evaluations_label(count: int, episodes) -> str:
    """``"its last 4 greedy evaluations (episodes 4250, 4500, 4750 and 5000)"`` or ``"its
    one greedy evaluation (episode 100)"``."""
    what = "its one greedy evaluation" if count == 1 else f"its last {count} greedy evaluations"
    return f"{what} ({episodes_label(episodes)})"


def check_window(window: int, num_episodes: int, source: str = "--window") -> int:
    """``window`` if it is in ``1..num_episodes``; otherwise a ``ValueError`` naming
    ``source`` and the run's length."""
    if not isinstance(window, int) or isinstance(window, bool) or not 1 <= window <= num_episodes:
        raise ValueError(f"{source} must be an integer in 1..{num_episodes} (the run holds "
                         f"{plural(num_episodes, 'episode')} per seed), got {window!r}")
    return window
