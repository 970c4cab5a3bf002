"""Training plumbing the recipes compose: factories, checkpoints, run logging, plots.

RL-side only (it builds envs, agents and collectors); the physics in
:mod:`torchrl_fluid.sim` does not import it.
"""
from .checkpoint import load_checkpoint, rng_state, save_checkpoint, set_rng_state
from .factories import (env_factory, load_trained, make_agent, make_base_env, make_buffer, make_collector, make_env,
                        make_scripted_policy, pretrain_encoder, resolve_encoder)
from .logger import RunLogger
from .plots import plot_curves

__all__ = ["env_factory", "load_checkpoint", "load_trained", "make_agent", "make_base_env", "make_buffer", "make_collector",
           "make_env", "make_scripted_policy", "plot_curves", "pretrain_encoder", "resolve_encoder", "rng_state",
           "RunLogger", "save_checkpoint", "set_rng_state"]
