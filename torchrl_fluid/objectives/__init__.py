"""Losses and agent factories: SAC v1 with a latent z and the context encoder's KL term."""
from .agent import MetaSACAgent, MetaSACConfig, make_meta_sac
from .context_sac import ContextSACLoss

__all__ = ["ContextSACLoss", "MetaSACAgent", "MetaSACConfig", "make_meta_sac"]
