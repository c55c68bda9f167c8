"""The public Python API: the README's example runs as written, ``run_training``'s result is
the one ``load_run`` reads back, its policy plays like the run directory's, and the ``apaa``
console script is the CLI."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

import apaa_jax as ap

pytestmark = pytest.mark.xdist_group("api")  # one worker builds the module's shared fixtures

ROOT = Path(__file__).resolve().parent.parent
EXPORTS = ("TrainConfig", "make_train", "run_training", "RunResult", "load_run",
           "policy_from_run", "paper_params", "random_params", "RandomScenarioConfig",
           "load_scenario", "POLICIES", "evaluate_batch", "beam_search", "rollout",
           "MissingExtra", "ForecastErrorConfig", "draw_forecast")


def readme_api_blocks() -> list[str]:
    """The ``python`` code blocks of the README's "Python API" section."""
    text = (ROOT / "README.md").read_text()
    section = text.split("## Python API", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)


@pytest.fixture(scope="module")
def readme_run(tmp_path_factory):
    """Every README API block, executed in one namespace in a fresh directory."""
    base = tmp_path_factory.mktemp("readme")
    blocks = readme_api_blocks()
    assert len(blocks) >= 2, "the README's Python API section lost its examples"
    namespace: dict = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(base)
        exec(compile(blocks[0], "README.md (Python API)", "exec"), namespace)  # noqa: S102
        train_ns = dict(namespace)
        for block in blocks[1:]:
            exec(compile(block, "README.md (Python API)", "exec"), namespace)  # noqa: S102
    return base, train_ns


def test_package_exports_the_api_with_a_docstring():
    for name in EXPORTS:
        assert name in ap.__all__, name
        assert getattr(ap, name) is not None
        assert f"``{name}" in ap.__doc__, name
    assert ap.TrainConfig(algo="apaa", episodes=10).paper.episodes == 10
    with pytest.raises(AttributeError):
        ap.no_such_name  # noqa: B018


def test_readme_lists_every_export_and_uses_only_exports():
    text = (ROOT / "README.md").read_text().split("## Python API", 1)[1]
    listed = text.split("```python", 1)[0]  # the sentence naming the exports
    assert set(ap.__all__) == set(EXPORTS)
    for name in EXPORTS:
        assert f"`{name}`" in listed, name
    used = set(re.findall(r"\bap\.(\w+)", "".join(readme_api_blocks())))
    assert "RandomScenarioConfig" in used and used <= set(EXPORTS), used - set(EXPORTS)


def test_extras_table_is_pyproject_s():
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    from apaa_jax.env.extras import EXTRAS

    optional = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"]
    assert {k: list(v) for k, v in EXTRAS.items()} == {k: v for k, v in optional.items()
                                                       if k != "dev"}


def test_import_is_cheap():
    code = "import sys, apaa_jax; print('jax' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT)
    assert out.stdout.strip() == "False"


def test_readme_example_trains_loads_and_plays(readme_run):
    base, ns = readme_run
    result, again = ns["result"], ns["again"]
    assert isinstance(result, ap.RunResult) and isinstance(again, ap.RunResult)
    assert (base / "runs" / "api-demo" / "metrics.csv").exists()
    assert ns["metrics"].tcr.shape == (8,)
    assert ns["tcr"].shape == (2, 8)
    # What the README says of its printed lines: 8 episodes salvage nothing, greedy both.
    assert int(ns["final"].metrics.salvaged) == 0 and int(ns["greedy"][1].metrics.salvaged) == 2


def test_result_in_memory_equals_the_run_directory(readme_run):
    _, ns = readme_run
    result, again = ns["result"], ns["again"]
    for field in ("metrics", "evaluations"):
        mem, disk = getattr(result, field), getattr(again, field)
        assert list(mem) == list(disk), field
        for col in mem:  # the same numbers, bit for bit, in the same order
            np.testing.assert_array_equal(mem[col], disk[col], err_msg=f"{field}.{col}")
            assert mem[col].dtype == disk[col].dtype
    assert result.summary == again.summary
    assert result.config == again.config
    leaves = jax.tree.leaves(result.state.agent)
    for a, b in zip(leaves, jax.tree.leaves(again.state.agent)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_policy_from_result_and_from_directory_play_the_same(readme_run):
    base, ns = readme_run
    params = ns["params"]
    key = jax.random.PRNGKey(3)
    runs = [jax.jit(lambda k, pol=pol: ap.rollout(k, params, pol))(key)[2].actions
            for pol in (ap.policy_from_run(ns["result"], seed=1),
                        ap.policy_from_run(base / "runs" / "api-demo", seed=1))]
    np.testing.assert_array_equal(np.asarray(runs[0]), np.asarray(runs[1]))
    with pytest.raises(ValueError, match="seed must be in 0..1"):
        ap.policy_from_run(ns["result"], seed=2)


def test_a_result_without_its_program_rebuilds_it_and_plays_the_same(readme_run):
    """``result_policy`` of a result that lost its compiled program (``train=None``) builds
    the program from the result's config and plays exactly what the result's own plays."""
    import dataclasses

    from apaa_jax.training.runs import result_policy

    _, ns = readme_run
    result, params = ns["result"], ns["params"]
    bare = dataclasses.replace(result, train=None)
    key = jax.random.PRNGKey(5)
    runs = [jax.jit(lambda k, pol=pol: ap.rollout(k, params, pol))(key)[2].actions
            for pol in (result_policy(result, 1), result_policy(bare, 1))]
    np.testing.assert_array_equal(np.asarray(runs[0]), np.asarray(runs[1]))


def test_restore_state_takes_the_run_directory_as_text(readme_run):
    """``restore_state`` of the README run, its directory given as a string, restores the
    result's final agent state leaf for leaf (and every computed seed with ``computed``)."""
    from apaa_jax.training.rundir import read_record
    from apaa_jax.training.runs import restore_state

    base, ns = readme_run
    run = str(base / "runs" / "api-demo")
    _, state = restore_state(run, read_record(Path(run)))
    for a, b in zip(jax.tree.leaves(ns["result"].state.agent), jax.tree.leaves(state.agent)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_console_script_is_the_cli(capsys):
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    module, _, function = scripts["apaa"].partition(":")
    assert (module, function) == ("apaa_jax.cli.run", "cli")
    from importlib.metadata import entry_points

    installed = [ep for ep in entry_points(group="console_scripts") if ep.name == "apaa"]
    target = installed[0].load() if installed else getattr(__import__(module, fromlist=[function]),
                                                           function)
    with pytest.raises(SystemExit) as stop:
        target(["--help"])
    assert stop.value.code == 0
    out = capsys.readouterr().out
    for command in ("train", "compare", "generalize", "evaluate", "eval", "plot", "sweep"):
        assert command in out, command
    # The wheel ships apaa_jax alone, the CLI inside it: no top-level `experiments` package
    # to collide with another project's folder of that name.
    from setuptools import find_packages

    include = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"][
        "packages"]["find"]["include"]
    shipped = find_packages(str(ROOT), include=include)
    assert "apaa_jax.cli" in shipped
    assert all(p == "apaa_jax" or p.startswith("apaa_jax.") for p in shipped), shipped
