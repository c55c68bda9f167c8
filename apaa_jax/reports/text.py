"""One-line texts of episode metrics, for titles and terminal output."""

from __future__ import annotations


def metrics_title(m: dict, num_targets: int) -> str:
    """``"task reward 112.3, TCR 80.1, energy 402 J, collisions 0, t = 17 s, salvaged 5/5"``."""
    nb = "\u00a0"  # no line break inside a value and its unit
    return (f"task reward {m['task_reward']:.1f}, TCR {m['tcr']:.1f}, energy "
            f"{m['energy_used']:.0f}{nb}J, collisions {m['collisions']:g}, "
            f"t{nb}={nb}{m['time']:.0f}{nb}s, salvaged {m['salvaged']}/{num_targets}")


def short_metrics(m: dict) -> str:
    """A panel subtitle: ``"task 115.3, TCR 94.1, 402 J, 0 coll., 17 s"``."""
    return (f"task {m['task_reward']:.1f}, TCR {m['tcr']:.1f}, {m['energy_used']:.0f} J, "
            f"{m['collisions']:g} coll., {m['time']:.0f} s")


def metrics_line(m: dict) -> str:
    """``"TCR 80.10 | task reward 112.30 | energy 402.0 J | collisions 0 | time 17 s | salvaged 5"``."""
    return (f"TCR {m['tcr']:.2f} | task reward {m['task_reward']:.2f} | energy "
            f"{m['energy_used']:.1f} J | collisions {m['collisions']} | time {m['time']:.0f} s"
            f" | salvaged {m['salvaged']}")
