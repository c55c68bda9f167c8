"""The multi-AUV salvage environment (Secs. 2 and 4 of the paper, docs/model.md)."""

from apaa_jax.env.actions import NUM_ACTIONS, check_actions
from apaa_jax.env.environment import reset, step
from apaa_jax.env.observation import AgentView, agent_view, obs_dim, observe, observe_view
from apaa_jax.env.params import EnvParams, EnvState, EpisodeMetrics, Scenario
from apaa_jax.env.scenario_io import (
    ScenarioError,
    load_scenario,
    params_from_dict,
    params_to_dict,
    resolve_scenario,
    save_scenario,
)
from apaa_jax.env.scenarios import (
    RandomScenarioConfig,
    make_scenario,
    paper_params,
    paper_scenario,
    random_config_like,
    random_params,
    random_params_like,
    random_scenario,
)

__all__ = [
    "NUM_ACTIONS",
    "AgentView",
    "EnvParams",
    "EnvState",
    "EpisodeMetrics",
    "RandomScenarioConfig",
    "Scenario",
    "ScenarioError",
    "agent_view",
    "check_actions",
    "load_scenario",
    "make_scenario",
    "obs_dim",
    "observe",
    "observe_view",
    "paper_params",
    "paper_scenario",
    "params_from_dict",
    "params_to_dict",
    "random_config_like",
    "random_params",
    "random_params_like",
    "random_scenario",
    "reset",
    "resolve_scenario",
    "save_scenario",
    "step",
]
