"""A tiny scenario file shared by the command-line tests."""

from __future__ import annotations

from pathlib import Path


def tiny_scenario(path: Path) -> Path:
    """Two AUVs, two targets, one eddy, 20 steps: small programs, quick episodes."""
    from apaa_jax.env import EnvParams, make_scenario, save_scenario

    sc = make_scenario(auv_pos=[[3, 3], [7, 7]], auv_speed=[1, 1], auv_power=[3, 3],
                       auv_energy=[600, 600], target_pos=[[3, 5], [7, 5]],
                       target_weight=[2, 2], target_emergency=[8, 8], eddy_center=[[5, 5]],
                       eddy_strength=[1.0])
    save_scenario(path, EnvParams(scenario=sc, max_steps=20))
    return path
