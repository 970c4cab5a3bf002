"""Losses: SAC v1 with a latent z and the context encoder's KL term (the agent that uses it is
built by :mod:`torchrl_fluid.training.agent`)."""
from .context_sac import SAC_KEYS, ContextSACLoss

__all__ = ["ContextSACLoss", "SAC_KEYS"]
