"""Training plumbing the recipes compose: factories, checkpoints, run logging, plots.

RL-side only (it builds envs, agents and collectors); the physics in
:mod:`torchrl_fluid.sim` does not import it.
"""
from .checkpoint import load_checkpoint, rng_state, save_checkpoint, set_rng_state
from .compare import comparison_rows, load_results, paired_rows, results_markdown
from .factories import (env_factory, evaluation_env_config, load_trained, make_agent, make_base_env,
                        make_behaviour_policy, make_buffer, make_collector, make_env, make_scripted_policy,
                        pretrain_encoder, resolve_encoder)
from .logger import RunLogger, read_scalars
from .plots import plot_curves, plot_runs

__all__ = ["comparison_rows", "env_factory", "evaluation_env_config", "load_checkpoint", "load_results",
           "load_trained", "make_agent",
           "make_base_env", "make_behaviour_policy", "make_buffer", "make_collector", "make_env",
           "make_scripted_policy", "plot_curves", "plot_runs", "pretrain_encoder", "read_scalars", "resolve_encoder",
           "paired_rows", "results_markdown", "rng_state", "RunLogger", "save_checkpoint", "set_rng_state"]
