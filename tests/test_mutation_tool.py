"""``tools/mutation.py``'s sampling and its score interval (docs/testing.md)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

_SPEC = importlib.util.spec_from_file_location(
    "mutation_tool", Path(__file__).resolve().parent.parent / "tools" / "mutation.py")
mutation = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(mutation)

NAMES = ([f"apaa_jax.policies.steering.x_steer__mutmut_{i}" for i in range(1, 41)]
         + [f"apaa_jax.policies.coalition.x_plan__mutmut_{i}" for i in range(1, 11)]
         + [f"apaa_jax.policies.macro.x\u01c1Macro\u01c1act__mutmut_{i}" for i in range(1, 4)])


def test_sample_takes_its_share_of_every_file_and_keeps_their_order():
    picked = mutation.sample_mutants(NAMES, 0.25, seed=3)
    per_file = {f: sum(f in n for n in picked) for f in ("steering", "coalition", "macro")}
    # round(0.25 * 40) = 10, round(2.5) = 2 (to even), round(0.75) = 1.
    assert per_file == {"steering": 10, "coalition": 2, "macro": 1}
    assert picked == [n for n in NAMES if n in picked]
    assert mutation.sample_mutants(NAMES, 0.25, seed=3) == picked
    assert mutation.sample_mutants(NAMES, 0.25, seed=4) != picked
    assert mutation.sample_mutants(NAMES, 1.0, seed=0) == NAMES


def test_a_file_with_one_mutant_is_never_left_out():
    one = ["apaa_jax.env.rewards.x_r__mutmut_1"]
    assert mutation.sample_mutants(one, 0.01, seed=0) == one


def test_score_interval_is_clopper_pearson():
    # All killed: the exact interval is [(alpha / 2) ** (1 / n), 1].
    low, high = mutation.score_interval(10, 10)
    assert low == pytest.approx(0.025 ** 0.1, rel=1e-9) and high == 1.0
    # None killed mirrors it.
    low, high = mutation.score_interval(0, 10)
    assert low == 0.0 and high == pytest.approx(1 - 0.025 ** 0.1, rel=1e-9)
    low, high = mutation.score_interval(95, 100)
    assert 0 < low < 0.95 < high < 1


def test_sample_fraction_out_of_range_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as err:
        mutation.main(["rewards", "--sample", "1.5"])
    assert err.value.code == 2
    assert "--sample must be in (0, 1], got 1.5" in capsys.readouterr().err
