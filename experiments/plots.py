"""Pictures: the rollout figure in the style of the paper's Fig. 10."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import jax.numpy as jnp  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from apaa_jax.env.current import current_at, is_time_varying  # noqa: E402

_AUV_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
               "tab:pink", "tab:olive")


def plot_trajectory(params, traj: dict, path, title: str | None = None, grid: int = 21,
                    current_time: float = 0.0) -> None:
    """Current field as arrows, AUV paths with start/end markers, target drift and fate.

    ``traj`` is the trajectory JSON dict (:mod:`apaa_jax.env.trajectory`). A time-varying
    current is drawn at episode time ``current_time`` [s] (default: the start), as the legend
    says.
    """
    L = float(params.region)
    xs = np.linspace(0.0, L, grid)
    gx, gy = np.meshgrid(xs, xs)
    pts = jnp.asarray(np.stack([gx.ravel(), gy.ravel()], axis=-1), jnp.float32)
    cur = np.asarray(current_at(pts, params, current_time))
    states = [traj["initial"]] + traj["steps"]
    auv = np.array([s["auv_pos"] for s in states])  # (T+1, N_u, 2)
    tgt = np.array([s["target_pos"] for s in states])
    done = np.array(states[-1]["completed"])
    weight = np.array(states[-1]["target_weight"])

    fig, ax = plt.subplots(figsize=(6.4, 6.0))
    speed = np.hypot(cur[:, 0], cur[:, 1])
    if speed.max() > 0:  # still water: no arrows to draw
        ax.quiver(pts[:, 0], pts[:, 1], cur[:, 0], cur[:, 1], speed, cmap="Blues", alpha=0.55,
                  angles="xy", width=0.003)
    for i in range(auv.shape[1]):
        c = _AUV_COLORS[i % len(_AUV_COLORS)]
        ax.plot(auv[:, i, 0], auv[:, i, 1], "-", color=c, lw=1.6, label=f"U{i + 1}")
        ax.plot(*auv[0, i], "o", color=c, ms=7, mec="k")
        ax.plot(*auv[-1, i], "s", color=c, ms=7, mec="k")
    for j in range(tgt.shape[1]):
        ax.plot(tgt[:, j, 0], tgt[:, j, 1], ":", color="0.35", lw=1.0)
        ax.plot(*tgt[0, j], "^", color="0.35", ms=6)
        if done[j]:
            ax.plot(*tgt[-1, j], "*", color="gold", ms=15, mec="k", zorder=5)
        elif weight[j] <= 0:
            ax.plot(*tgt[-1, j], "x", color="k", ms=9)
        ax.annotate(f"T{j + 1}", tgt[0, j], textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax.plot([], [], "o", color="0.5", mec="k", label="AUV start")
    ax.plot([], [], "s", color="0.5", mec="k", label="AUV end")
    ax.plot([], [], "^", color="0.35", label="target start")
    ax.plot([], [], "*", color="gold", mec="k", ms=12, label="salvaged")
    ax.plot([], [], "x", color="k", label="dissolved")
    if is_time_varying(params):
        ax.plot([], [], " ", label=f"current at t = {current_time:g} s")
    ax.set_xlim(-0.2, L + 0.2)
    ax.set_ylim(-0.2, L + 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (east)")
    ax.set_ylabel("y [m] (north)")
    m = traj["metrics"]
    ax.set_title(title or (f"salvaged {m['salvaged']}/{tgt.shape[1]}, task reward "
                           f"{m['task_reward']:.1f}, TCR {m['tcr']:.1f}, t = {m['time']:.0f} s"),
                 fontsize=9)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _smooth(y: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average over ``window`` episodes (shorter at the start)."""
    if window <= 1 or len(y) < 2:
        return y
    c = np.cumsum(np.insert(y, 0, 0.0))
    n = np.arange(1, len(y) + 1)
    lo = np.maximum(0, n - window)
    return (c[n] - c[lo]) / (n - lo)


def plot_learning_curves(metrics: dict, path, title: str = "", window: int = 50,
                         evals: dict | None = None) -> None:
    """TCR, task reward, energy and collisions vs episode: mean over seeds and a band.

    ``metrics`` holds the columns of ``metrics.csv``; the band spans the seeds' min and max of
    the smoothed curves. Greedy evaluations (``eval.csv``) are drawn as dots when given.
    """
    panels = (("tcr", "team cumulative reward"), ("task_reward", "task reward"),
              ("energy_used", "energy used [J]"), ("collisions", "collisions"))
    seeds = np.unique(metrics["seed"])
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5), sharex=True)
    for ax, (col, label) in zip(axes.ravel(), panels):
        curves = []
        for s in seeds:
            sel = metrics["seed"] == s
            order = np.argsort(metrics["episode"][sel])
            ep = metrics["episode"][sel][order]
            curves.append(_smooth(metrics[col][sel][order].astype(float), window))
        n = min(len(c) for c in curves)
        arr = np.stack([c[:n] for c in curves])
        ep = ep[:n]
        mean = arr.mean(axis=0)
        ax.plot(ep, mean, color="tab:blue", lw=1.4, label=f"training (mean of {len(seeds)} seeds)")
        if len(seeds) > 1:
            ax.fill_between(ep, arr.min(axis=0), arr.max(axis=0), color="tab:blue", alpha=0.2,
                            lw=0, label="seed range")
        if evals and col in evals:
            e_ep = np.unique(evals["episode"])
            e_mean = [np.mean(evals[col][evals["episode"] == x]) for x in e_ep]
            ax.plot(e_ep, e_mean, "o-", color="tab:red", ms=3, lw=0.8, label="greedy eval")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("episode")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(title or f"learning curves ({window}-episode moving average)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


_ALGO_COLORS = {"ddqn": "tab:blue", "per": "tab:green", "ppo": "tab:purple", "apaa": "tab:red"}


def plot_comparison(panels, path, title: str = "", window: int = 50) -> None:
    """Curves of several algorithms: mean over seeds (moving average) with a 95 % CI band.

    ``panels``: list of ``(ylabel, {algo: (episodes, curves (S, T))})``, one axis each.
    """
    from experiments.analysis import ci95, moving_average

    fig, axes = plt.subplots(1, len(panels), figsize=(6.2 * len(panels), 4.2), squeeze=False)
    for ax, (label, by_algo) in zip(axes[0], panels):
        for algo, (ep, curves) in by_algo.items():
            smooth = moving_average(curves.astype(float), window)
            mean, half = smooth.mean(axis=0), ci95(smooth)
            c = _ALGO_COLORS.get(algo)
            ax.plot(ep, mean, color=c, lw=1.3, label=f"{algo.upper()} (n={curves.shape[0]})")
            if curves.shape[0] > 1:
                ax.fill_between(ep, mean - half, mean + half, color=c, alpha=0.2, lw=0)
        ax.set_xlabel("episode")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title or f"mean over seeds, {window}-episode moving average, 95% CI band",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_generalist_curve(curve: dict, references: dict, path, title: str | None = None,
                          learner: str = "PPO") -> None:
    """Held-out task reward / max and salvage rate against env steps, one colour per size,
    with the ``random`` floor (dotted) and ``coalition`` (dashed) on the same scenarios."""
    sizes = list(references)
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
