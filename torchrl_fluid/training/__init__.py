"""Training plumbing the recipes compose: factories, the agent and its updater, encoder data,
checkpoints, run logging, comparisons of finished runs, plots.

The bottom RL layer: it may import every other package of torchrl_fluid;
none of them imports it.
"""
from .agent import DEFAULT_OBS_KEYS, MetaSACAgent, MetaSACConfig, make_meta_sac
from .checkpoint import load_checkpoint, rng_state, save_checkpoint, set_rng_state
from .compare import comparison_rows, load_results
from .factories import (env_factory, evaluation_env_config, load_trained, make_agent, make_base_env,
                        make_behaviour_policy, make_buffer, make_collector, make_ray_collector, make_scripted_policy,
                        make_training_env, make_updater, pretrain_encoder, refuse_other_ball_counts,
                        remote_weights_in_sync, resolve_encoder,
                        whole_episodes)
from .logger import RunLogger, read_scalars
from .plots import plot_curves, plot_runs
from .updates import MetaSACUpdater, make_optimizer
from .velocity_fields import env_velocity_fields, simulator_velocity_fields

__all__ = ["DEFAULT_OBS_KEYS", "MetaSACAgent", "MetaSACConfig", "MetaSACUpdater", "RunLogger", "comparison_rows",
           "env_factory", "env_velocity_fields", "evaluation_env_config", "load_checkpoint", "load_results",
           "load_trained", "make_agent", "make_base_env", "make_behaviour_policy", "make_buffer", "make_collector",
           "make_meta_sac", "make_optimizer", "make_ray_collector", "make_scripted_policy", "make_training_env",
           "make_updater", "refuse_other_ball_counts", "remote_weights_in_sync", "plot_curves", "plot_runs",
           "pretrain_encoder", "read_scalars", "resolve_encoder", "rng_state",
           "save_checkpoint", "set_rng_state", "simulator_velocity_fields", "whole_episodes"]
