"""Who salvaged what: the salvage events of a trajectory (the JSON schema of
:mod:`apaa_jax.env.trajectory`).

A target completes in the step its ``completed`` flag turns on; the AUVs that made it are the
ones within the salvage radius of it after that step (Eq. 10: their powers together reach
its weight), which is what :func:`apaa_jax.env.dynamics.salvage` computes inside the step.
"""

from __future__ import annotations

import numpy as np


def salvage_events(traj: dict, salvage_radius: float) -> list[dict]:
    """``[{"target": j, "step": k, "auvs": [i, ...], "pos": [x, y]}, ...]`` in step order;
    ``step`` counts from 1 (``traj["steps"][step - 1]`` is the state after it)."""
    prev = np.asarray(traj["initial"]["completed"], bool)
    events = []
    for k, s in enumerate(traj["steps"], start=1):
        done = np.asarray(s["completed"], bool)
        new = np.flatnonzero(done & ~prev)
        if new.size:
            auv = np.asarray(s["auv_pos"], float)
            tgt = np.asarray(s["target_pos"], float)
            for j in new:
                dist = np.hypot(*(auv - tgt[j]).T)
                near = np.flatnonzero(dist < salvage_radius)
                if not near.size:  # the JSON's 6-digit rounding moved an AUV onto the rim
                    near = np.array([int(np.argmin(dist))])
                events.append({"target": int(j), "step": k, "auvs": [int(i) for i in near],
                               "pos": [float(tgt[j, 0]), float(tgt[j, 1])]})
        prev = done
    return events
