"""Pictures: trajectories in the style of the paper's Fig. 10, learning curves, comparisons.

No backend is chosen here (a notebook keeps its inline plots); the CLI entry point
(``experiments/run.py``, ``apaa``) picks Agg. Curves are smoothed by
:func:`apaa_jax.analysis.curves.moving_average` of :func:`~apaa_jax.analysis.curves.seed_curves`.
"""

from __future__ import annotations

import math
import textwrap

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

from apaa_jax.analysis.curves import moving_average, seed_curves
from apaa_jax.analysis.intervals import band as interval_band
from apaa_jax.analysis.intervals import describe
from apaa_jax.analysis.salvages import salvage_events
from apaa_jax.env.current import current_at, is_time_varying
from apaa_jax.reports.labels import place_labels

_AUV_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
               "tab:pink", "tab:olive")


@jax.jit
def _field_at(params, pts, t):
    """The current at ``pts`` at time ``t``, one program per scenario shape (module level, so a
    process that draws many figures traces it once per shape)."""
    return current_at(pts, params, t)


def _auv_color(i: int) -> str:
    return _AUV_COLORS[i % len(_AUV_COLORS)]


def _nice(x: float) -> float:
    """The largest of 1, 2, 5 x 10^k not above ``x`` (a quiver key's reference speed)."""
    if x <= 0:
        return 0.0
    k = np.floor(np.log10(x))
    for m in (5.0, 2.0, 1.0):
        if m * 10**k <= x:
            return float(m * 10**k)
    # log10 rounded up (x just below 10^k, e.g. 999.9999999999999): the decade below's 5.
    return float(5 * 10 ** (k - 1))


SALVAGE_FONT = 7
"""Font size [pt] of the salvage labels."""
SALVAGE_MARKER_PT = 7.0
"""Radius [pt] around each salvage star that no label covers."""
SALVAGE_GAP_PT = 8.0
"""Distance [pt] from a salvage to its label's box."""
MARKER_PT = 4.5
"""Radius [pt] around each start, end and target marker that no salvage label covers."""


def legend_handles(num_auvs: int, time_varying: bool = False,
                   current_time: float = 0.0) -> list:
    """The legend of a trajectory figure, as proxy artists: each AUV's colour, the markers,
    and what a salvage label says (``U1+U3``: AUVs 1 and 3 salvaged it together)."""
    from matplotlib.lines import Line2D

    out = [Line2D([], [], color=_auv_color(i), lw=1.6, label=f"U{i + 1}")
           for i in range(num_auvs)]
    out += [Line2D([], [], ls="", marker="o", color="0.5", mec="k", label="AUV start"),
            Line2D([], [], ls="", marker="s", color="0.5", mec="k", label="AUV end"),
            Line2D([], [], ls="", marker="^", color="0.35", label="target start"),
            Line2D([], [], ls="", marker="*", color="0.8", mec="k", ms=12,
                   label="salvaged (colour: by which AUV)"),
            Line2D([], [], ls="", marker="x", color="k", label="dissolved")]
    if num_auvs > 1:
        out.append(Line2D([], [], ls="", marker="o", ms=12, mfc="none", mec="0.5", mew=2,
                          label="label U1+U3: AUVs 1 and 3\nsalvaged it together (a ring\n"
                                "per further AUV)"))
    if time_varying:
        out.append(Line2D([], [], ls="", label=f"current at t = {current_time:g} s"))
    return out


def _label_salvages(ax, events: list, markers=()):
    """The salvage labels of ``events`` on ``ax``, one per salvage (its AUVs joined by
    ``+``), placed by :func:`~apaa_jax.reports.labels.place_labels` so that none overlaps
    another, a salvage star, a marker of ``markers`` (``[(x, y), ...]``: starts, ends,
    targets) or other text, and all stay inside the axes; a label moved away from its
    salvage gets a thin leader line, and each sits on a pale box over the paths. Returns a function that places them again for the axes'
    current size (after the figure's layout changed it): the placement is in data units,
    measured from the drawn text."""
    texts: list = []

    def place() -> None:
        for t in texts:
            t.remove()
        texts.clear()
        if not events:
            return
        fig = ax.figure
        ax.apply_aspect()  # the equal-aspect box the axes will be drawn in
        x0, x1 = ax.get_xlim()
        y0, y1 = ax.get_ylim()
        try:
            renderer = fig.canvas.get_renderer()
        except AttributeError:  # a backend without one: sizes estimated from the font
            renderer = None
        box = ax.get_window_extent(renderer)
        per_px = max((x1 - x0) / box.width, (y1 - y0) / box.height)  # data units per pixel
        pt = fig.dpi / 72.0  # pixels per point
        labels = ["+".join(f"U{i + 1}" for i in (ev["auvs"] or [0])) for ev in events]
        # Other text in the axes (the target names) and the markers are kept clear too.
        to_data = ax.transData.inverted()
        r = MARKER_PT * pt * per_px
        avoid = [(x - r, y - r, x + r, y + r) for x, y in markers]
        if renderer is not None:
            for other in ax.texts:
                (bx0, by0), (bx1, by1) = to_data.transform(
                    other.get_window_extent(renderer).get_points())
                avoid.append((bx0, by0, bx1, by1))
        sizes = []
        for text in labels:
            if renderer is None:
                w, h = 0.65 * SALVAGE_FONT * len(text) * pt, 1.2 * SALVAGE_FONT * pt
            else:
                probe = ax.text(0, 0, text, fontsize=SALVAGE_FONT)
                ext = probe.get_window_extent(renderer)
                probe.remove()
                w, h = ext.width, ext.height
            sizes.append(((w + 2 * pt) * per_px, (h + 1 * pt) * per_px))
        spots = place_labels([ev["pos"] for ev in events], sizes, (x0, x1), (y0, y1),
                             gap=SALVAGE_GAP_PT * pt * per_px,
                             marker=SALVAGE_MARKER_PT * pt * per_px, avoid=avoid)
        for ev, text, spot in zip(events, labels, spots):
            line = (dict(arrowstyle="-", color="0.3", lw=0.6, shrinkA=0,
                         shrinkB=SALVAGE_MARKER_PT) if spot["moved"] else None)
            texts.append(ax.annotate(text, tuple(ev["pos"]), xytext=spot["center"],
                                     textcoords="data", ha="center", va="center",
                                     fontsize=SALVAGE_FONT, arrowprops=line, zorder=6,
                                     bbox=dict(boxstyle="square,pad=0.05", fc="white",
                                               ec="none", alpha=0.75)))

    place()
    return place


def draw_trajectory(ax, params, traj: dict, title: str | None = None, grid: int = 21,
                    current_time: float = 0.0, legend: bool = True):
    """Draw one trajectory on ``ax``: the current as arrows with a scale (quiver key), AUV
    paths with start/end markers, target drift, each salvage as a star in the colour of the
    AUV that made it (rings for further AUVs of a joint salvage) with one label naming its
    AUVs (``U1+U3``), dissolved targets as x.

    ``traj`` is the trajectory JSON dict (:mod:`apaa_jax.env.trajectory`). A time-varying
    current is drawn at episode time ``current_time`` [s] (default: the start), as the legend
    says. Returns a function that places the salvage labels again for the axes' size: call
    it after a layout change (``fig.tight_layout()``), so that they keep clear of each other
    and of the axes' edges at the size the figure is saved at.
    """
    L = float(params.region)
    xs = np.linspace(0.0, L, grid)
    gx, gy = np.meshgrid(xs, xs)
    pts = jnp.asarray(np.stack([gx.ravel(), gy.ravel()], axis=-1), jnp.float32)
    # One compiled call (eager, the field's many small ops would each compile on its own).
    cur = np.asarray(_field_at(params, pts, current_time))
    states = [traj["initial"]] + traj["steps"]
    auv = np.array([s["auv_pos"] for s in states])  # (T+1, N_u, 2)
    tgt = np.array([s["target_pos"] for s in states])
    weight = np.array(states[-1]["target_weight"])
    done = np.array(states[-1]["completed"])

    speed = np.hypot(cur[:, 0], cur[:, 1])
    if speed.max() > 0:  # still water: no arrows to draw
        q = ax.quiver(pts[:, 0], pts[:, 1], cur[:, 0], cur[:, 1], speed, cmap="Blues",
                      alpha=0.55, angles="xy", width=0.003)
        ref = _nice(float(speed.max()))
        ax.quiverkey(q, 0.70, -0.16, ref, f"current {ref:g} m/s", labelpos="E",
                     coordinates="axes", fontproperties={"size": 7})
    for i in range(auv.shape[1]):
        c = _auv_color(i)
        ax.plot(auv[:, i, 0], auv[:, i, 1], "-", color=c, lw=1.6, label=f"U{i + 1}")
        ax.plot(*auv[0, i], "o", color=c, ms=7, mec="k")
        ax.plot(*auv[-1, i], "s", color=c, ms=7, mec="k")
    for j in range(tgt.shape[1]):
        ax.plot(tgt[:, j, 0], tgt[:, j, 1], ":", color="0.35", lw=1.0)
        ax.plot(*tgt[0, j], "^", color="0.35", ms=6)
        if not done[j] and weight[j] <= 0:
            ax.plot(*tgt[-1, j], "x", color="k", ms=9)
        ax.annotate(f"T{j + 1}", tgt[0, j], textcoords="offset points", xytext=(4, 4), fontsize=8)
    events = salvage_events(traj, float(params.salvage_radius))
    for ev in events:
        x, y = ev["pos"]
        who = ev["auvs"] or [0]
        for r, i in enumerate(who[1:], start=1):  # further AUVs of a joint salvage: rings
            ax.plot(x, y, "o", ms=15 + 5 * r, mfc="none", mec=_auv_color(i), mew=2, zorder=4)
        ax.plot(x, y, "*", color=_auv_color(who[0]), ms=15, mec="k", zorder=5)
    if legend:
        ax.legend(handles=legend_handles(auv.shape[1], is_time_varying(params), current_time),
                  loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    ax.set_xlim(-0.2, L + 0.2)
    ax.set_ylim(-0.2, L + 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (east)")
    ax.set_ylabel("y [m] (north)")
    m = traj["metrics"]
    title = title or (f"salvaged {m['salvaged']}/{tgt.shape[1]}, task reward "
                      f"{m['task_reward']:.1f}, TCR {m['tcr']:.1f}, t = {m['time']:.0f} s")
    ax.set_title("\n".join(textwrap.fill(line, 72) for line in title.split("\n")), fontsize=8)
    markers = [*auv[0], *auv[-1], *tgt[0]]
    return _label_salvages(ax, events, [(float(x), float(y)) for x, y in markers])


def plot_trajectory(params, traj: dict, path, title: str | None = None, grid: int = 21,
                    current_time: float = 0.0) -> None:
    """One trajectory (:func:`draw_trajectory`) as an image file."""
    fig, ax = plt.subplots(figsize=(6.4, 6.0))
    relabel = draw_trajectory(ax, params, traj, title, grid, current_time)
    fig.tight_layout()
    relabel()  # for the axes' size after the layout
    fig.savefig(path, dpi=110)
    plt.close(fig)


def grid_shape(n: int) -> tuple[int, int]:
    """``(rows, columns)`` of ``n`` panels: one row up to 3, else at most 3 columns in
    rows as even as they go (4: 2 x 2, 5-6: 2 x 3, 7-9: 3 x 3), so that a figure of many
    panels stays readable at page width (six side by side were a 3080 x 539 strip)."""
    if n <= 3:
        return 1, max(n, 1)
    rows = math.ceil(n / 3)
    return rows, math.ceil(n / rows)


def plot_trajectories(panels, path, title: str = "", grid: int = 21) -> None:
    """Several trajectories in a grid (:func:`grid_shape`), one panel each (the paper's
    Fig. 10 per method), with one legend below them all.

    ``panels``: ``[(params, traj, panel title), ...]``, all on scenarios of the same number
    of AUVs (the legend's colours)."""
    n = len(panels)
    rows, cols = grid_shape(n)
    legend_in = 1.0  # inches below the panels for the legend
    height = 4.9 * rows + legend_in + (0.5 if title else 0.0)
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, height), squeeze=False)
    relabels = []
    for k, ax in enumerate(axes.ravel()):
        if k >= n:
            ax.set_axis_off()  # an empty cell of the last row
            continue
        params, traj, sub = panels[k]
        relabels.append(draw_trajectory(ax, params, traj, sub, grid, legend=False))
    params = panels[0][0]
    handles = legend_handles(int(params.num_auvs), is_time_varying(params))
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 5), fontsize=8,
               frameon=False)
    if title:
        fig.suptitle(textwrap.fill(title, 40 * cols + 20), fontsize=10)
    fig.tight_layout(rect=(0.0, legend_in / height, 1.0, 1.0))
    for relabel in relabels:
        relabel()  # for the panels' size after the layout
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_learning_curves(metrics: dict, path, title: str = "", window: int = 50,
                         evals: dict | None = None, bounds: dict | None = None) -> None:
    """TCR, task reward, energy and collisions vs episode: mean over seeds and a band.

    ``metrics`` holds the columns of ``metrics.csv``; curves are ``window``-episode trailing
    moving averages and the band spans the seeds' min and max of them. Greedy evaluations
    (``eval.csv``) are drawn as points (mean over seeds) with error bars where there is more
    than one seed (:func:`apaa_jax.analysis.intervals.band`: the min-max range below 5
    seeds, a 95 % t interval from 5 on), inside ``bounds`` (``{metric: (low, high)}``).
    """
    panels = (("tcr", "team cumulative reward"), ("task_reward", "task reward"),
              ("energy_used", "energy used [J]"), ("collisions", "collisions"))
    bounds = bounds or {"energy_used": (0.0, np.inf), "collisions": (0.0, np.inf),
                        "task_reward": (0.0, np.inf)}
    seeds = np.unique(metrics["seed"])
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5), sharex=True)
    for ax, (col, label) in zip(axes.ravel(), panels):
        ep, raw = seed_curves(metrics, col)
        arr = moving_average(raw, window)
        mean = arr.mean(axis=0)
        ax.plot(ep, mean, color="tab:blue", lw=1.4,
                label=f"training (mean of {len(seeds)} seed{'s' if len(seeds) != 1 else ''})")
        if len(seeds) > 1:
            ax.fill_between(ep, arr.min(axis=0), arr.max(axis=0), color="tab:blue", alpha=0.2,
                            lw=0, label="seed min-max")
        if evals and col in evals:
            e_ep = np.unique(evals["episode"])
            stats = [interval_band(evals[col][evals["episode"] == x][None, :].T,
                                   *bounds.get(col, (-np.inf, np.inf))) for x in e_ep]
            mid = np.array([float(b["mean"][0]) for b in stats])
            lo = np.array([float(b["lo"][0]) for b in stats])
            hi = np.array([float(b["hi"][0]) for b in stats])
            k = stats[0]["n"] if stats else 0
            bar = f"; bars: {describe(stats[0]['method'], k, short=True)}" if k > 1 else ""
            ax.errorbar(e_ep, mid, yerr=[mid - lo, hi - mid] if k > 1 else None, fmt="o",
                        color="tab:red", ms=4, capsize=3, lw=1.0,
                        label=f"greedy evaluation (mean{bar})")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("episode")
    axes[0, 0].legend(fontsize=7, loc="best")
    fig.suptitle(textwrap.fill(title or f"learning curves ({window}-episode moving average)",
                               120), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


_ALGO_COLORS = {"ddqn": "tab:blue", "per": "tab:green", "ppo": "tab:purple", "apaa": "tab:red"}


def plot_comparison(panels, path, title: str = "", window: int = 50,
                    xlabel: str = "episode") -> list[str]:
    """Curves of several algorithms: mean over seeds of the ``window``-episode moving
    average, with a band (:func:`apaa_jax.analysis.intervals.band`: the seeds' min-max
    range below 5 seeds, a 95 % t interval of the mean from 5 on) inside the metric's range.

    ``panels``: ``[(ylabel, {algo: (x, curves (S, T))}, (low, high)), ...]``, one axis
    each; ``x`` is the episode (or, with ``xlabel``, e.g. the wall second each episode
    ended at). Returns the band descriptions used (for the caller's caption).
    """
    used = []
    fig, axes = plt.subplots(1, len(panels), figsize=(6.2 * len(panels), 4.4), squeeze=False)
    for ax, (label, by_algo, (low, high)) in zip(axes[0], panels):
        for algo, (ep, curves) in by_algo.items():
            smooth = moving_average(curves, window)
            b = interval_band(smooth, low, high)
            c = _ALGO_COLORS.get(algo)
            ax.plot(ep, b["mean"], color=c, lw=1.3, label=f"{algo.upper()} (n={b['n']})")
            if b["n"] > 1:
                ax.fill_between(ep, b["lo"], b["hi"], color=c, alpha=0.2, lw=0)
                used.append(describe(b["method"], b["n"]))
        ax.set_xlabel(xlabel)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(textwrap.fill(title or f"mean over seeds, {window}-episode moving average",
                               70 * len(panels)), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return sorted(set(used))


def plot_generalist_curve(curve: dict, references: dict, path, title: str | None = None,
                          learner: str = "PPO") -> None:
    """Held-out task reward / max and salvage rate against env steps, one colour per size,
    with the ``random`` floor (dotted) and ``coalition`` (dashed) on the same scenarios."""
    sizes = list(references)
    if "seed" in curve and len(np.unique(curve["seed"])) > 1:
        # Several seeds: the mean over seeds at each chunk end.
        it = np.asarray(curve["iteration"])
        ends = np.unique(it)
        curve = {c: np.array([np.mean(np.asarray(v)[it == e]) for e in ends])
                 for c, v in curve.items()}
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    steps = np.asarray(curve["env_steps"])
    imitation_end = steps[np.asarray(curve["phase"]) == 0]
    for ax, key, label in ((axes[0], "task_fraction", "held-out task reward / max"),
                           (axes[1], "salvage_rate", "held-out salvage rate")):
        for i, size in enumerate(sizes):
            c = _AUV_COLORS[i % len(_AUV_COLORS)]
            ax.plot(steps, curve[f"heldout_{size}_{key}"], color=c, label=f"learner {size}")
            ax.axhline(references[size]["coalition"][key], color=c, ls="--", lw=1,
                       label=f"coalition {size}")
            ax.axhline(references[size]["random"][key], color=c, ls=":", lw=1,
                       label=f"random {size}")
        if imitation_end.size:
            ax.axvline(imitation_end.max(), color="grey", lw=0.8)
            ax.text(imitation_end.max(), ax.get_ylim()[0], f" imitation | {learner}", fontsize=7,
                    color="grey", va="bottom")
        ax.set_xlabel("environment steps (all sizes)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=6, ncol=2, loc="lower right")
    fig.suptitle(title or "generalist: greedy policy on held-out random scenarios", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


STUDY_LOG_RATIO = 100.0
"""A study's numeric values spanning this factor or more (all positive) get a log x axis."""


def plot_study(param: str, labels, panels, path, references: dict | None = None,
               title: str = "") -> None:
    """A one-parameter study: one panel per quantity against the studied value, the mean
    over seeds with its interval as error bars (``lo``/``hi`` of
    :func:`apaa_jax.analysis.intervals.summarize`), reference policies as horizontal lines.

    ``labels``: the values as typed; they are placed on a numeric axis when every one parses
    as a number (log scale past :data:`STUDY_LOG_RATIO`), else side by side as categories.
    ``panels``: ``[(ylabel, [stat per value], reference key or None), ...]``; a stat with no
    finite mean (e.g. no seed converged) is left out of its panel. ``references``:
    ``{name: {key: value}}``, drawn in each panel whose reference key it holds.
    """
    labels = [str(v) for v in labels]
    try:
        x = np.array([float(v) for v in labels])
        numeric = bool(np.isfinite(x).all())
    except ValueError:
        numeric = False
    if not numeric:
        x = np.arange(len(labels), dtype=float)
    order = np.argsort(x, kind="stable")  # a numeric line runs left to right
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 4.0), squeeze=False)
    for ax, (ylabel, stats, ref_key) in zip(axes[0], panels):
        mean, lo, hi = (np.array([s[k] for s in stats], float)[order]
                        for k in ("mean", "lo", "hi"))
        xs = x[order]
        ok = np.isfinite(mean)
        ax.errorbar(xs[ok], mean[ok], yerr=[(mean - lo)[ok], (hi - mean)[ok]], fmt="o-",
                    color="tab:red", capsize=4, lw=1.2, label="mean over seeds [interval]")
        for k, (name, ref) in enumerate((references or {}).items()):
            if ref_key and ref_key in ref:
                ax.axhline(ref[ref_key], color=_AUV_COLORS[(k + 1) % len(_AUV_COLORS)],
                           ls="--", lw=1, label=name)
        if numeric and (x > 0).all() and x.max() / x.min() >= STUDY_LOG_RATIO:
            ax.set_xscale("log")
        if not numeric:
            ax.set_xticks(x)
            ax.set_xticklabels(labels, rotation=30 if len(labels) > 4 else 0)
        ax.set_xlabel(param)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(textwrap.fill(title or f"study of {param}", 60 * len(panels)), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
