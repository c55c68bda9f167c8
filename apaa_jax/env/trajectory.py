"""The trajectory JSON schema that ``replay``, ``rollout`` and later tools share.

``{"initial": STATE, "steps": [STATE + {"reward": [...], "done": bool}, ...], "metrics": {...}}``
with ``STATE = {"t", "auv_pos", "auv_energy", "target_pos", "target_weight", "completed"}``;
``steps[k]`` is the state after step ``k + 1``.
"""

from __future__ import annotations

import numpy as np

METRIC_NAMES = ("tcr", "task_reward", "energy_used", "collisions", "time", "salvaged")
"""Episode metrics in the order every table and CSV uses (docs/model.md)."""


def _f(x) -> float:
    return round(float(x), 6)


def state_to_dict(state) -> dict:
    """JSON form of one (unbatched, host) :class:`~apaa_jax.env.params.EnvState`."""
    return {
        "t": int(state.t),
        "auv_pos": [[_f(p[0]), _f(p[1])] for p in np.asarray(state.auv_pos)],
        "auv_energy": [_f(e) for e in np.asarray(state.auv_energy)],
        "target_pos": [[_f(p[0]), _f(p[1])] for p in np.asarray(state.target_pos)],
        "target_weight": [_f(w) for w in np.asarray(state.target_weight)],
        "completed": [bool(c) for c in np.asarray(state.completed)],
    }


def metrics_to_dict(metrics) -> dict:
    """JSON form of :class:`~apaa_jax.env.params.EpisodeMetrics`; counts as ints."""
    out = {}
    for name in METRIC_NAMES:
        v = np.asarray(getattr(metrics, name))
        out[name] = int(v) if np.issubdtype(v.dtype, np.integer) else _f(v)
    return out


def _index(tree, k):
    import jax

    return jax.tree.map(lambda a: np.asarray(a)[k], tree)


def trajectory_to_dict(initial_state, traj, final_state) -> dict:
    """The schema above from a scan's :class:`~apaa_jax.play.rollout.Trajectory`.

    Only the valid steps (up to and including the one that set ``done``) are written.
    """
    n = int(np.asarray(traj.valid).sum())
    steps = []
    for k in range(n):
        d = state_to_dict(_index(traj.state, k))
        d["reward"] = [_f(r) for r in np.asarray(traj.reward[k])]
        d["done"] = bool(np.asarray(traj.done[k]))
        steps.append(d)
    return {
        "initial": state_to_dict(initial_state),
        "steps": steps,
        "metrics": metrics_to_dict(final_state.metrics),
    }
