"""The trajectory JSON schema (:mod:`apaa_jax.env.trajectory`) on tiny hand-made states:
which steps are written, each field's rounding, and metric counts as integers."""

from __future__ import annotations

from collections import namedtuple
from types import SimpleNamespace

import numpy as np

from apaa_jax.env.trajectory import (
    METRIC_NAMES,
    metrics_to_dict,
    state_to_dict,
    trajectory_to_dict,
)

# A named tuple is a JAX pytree, as the scan's stacked states are.
State = namedtuple("State", "t auv_pos auv_energy target_pos target_weight completed")


def _state(t, x):
    return State(
        t=np.int32(t),
        auv_pos=np.array([[x, 2.0], [3.25, 4.0000004]], np.float32),
        auv_energy=np.array([599.1234567, 0.5], np.float32),
        target_pos=np.array([[7.0, 8.5]], np.float32),
        target_weight=np.array([2.75], np.float32),
        completed=np.array([t >= 2]),
    )


def _metrics(tcr):
    return SimpleNamespace(tcr=np.float32(tcr), task_reward=np.float32(9.5),
                           energy_used=np.float32(1.0000001), collisions=np.int32(2),
                           time=np.float32(12.0), salvaged=np.int32(1))


def test_state_to_dict_rounds_every_number_to_six_digits():
    d = state_to_dict(_state(1, 1.23456789))
    assert d == {"t": 1, "auv_pos": [[1.234568, 2.0], [3.25, 4.0]],
                 "auv_energy": [599.123474, 0.5], "target_pos": [[7.0, 8.5]],
                 "target_weight": [2.75], "completed": [False]}
    assert type(d["t"]) is int and type(d["completed"][0]) is bool
    assert all(type(v) is float for v in d["auv_pos"][0] + d["auv_energy"])


def test_metrics_to_dict_keeps_counts_as_integers():
    d = metrics_to_dict(_metrics(-3.14159265))
    assert list(d) == list(METRIC_NAMES)
    assert d == {"tcr": -3.141593, "task_reward": 9.5, "energy_used": 1.0, "collisions": 2,
                 "time": 12.0, "salvaged": 1}
    assert type(d["collisions"]) is int and type(d["salvaged"]) is int
    assert type(d["time"]) is float


def test_trajectory_writes_the_valid_steps_only():
    """Three scanned steps, the last after ``done`` (invalid): two are written, each the
    state after its step with that step's rewards and done flag."""
    states = [_state(k + 1, 1.0 + k) for k in range(3)]
    stacked = State(*(np.stack(column) for column in zip(*states)))
    traj = SimpleNamespace(state=stacked, valid=np.array([True, True, False]),
                           reward=np.array([[0.1234567, 0.0], [1.0, -2.5], [9.0, 9.0]],
                                           np.float32),
                           done=np.array([False, True, True]))
    final = SimpleNamespace(metrics=_metrics(50.0))
    d = trajectory_to_dict(_state(0, 0.5), traj, final)
    assert d["initial"] == state_to_dict(_state(0, 0.5))
    assert [s["t"] for s in d["steps"]] == [1, 2]
    assert [s["auv_pos"][0][0] for s in d["steps"]] == [1.0, 2.0]
    assert [s["reward"] for s in d["steps"]] == [[0.123457, 0.0], [1.0, -2.5]]
    assert [s["done"] for s in d["steps"]] == [False, True]
    assert [s["completed"] for s in d["steps"]] == [[False], [True]]
    assert d["metrics"] == metrics_to_dict(final.metrics)
    assert set(d) == {"initial", "steps", "metrics"}
