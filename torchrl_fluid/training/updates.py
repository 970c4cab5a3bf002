"""What trains a :class:`~torchrl_fluid.training.agent.MetaSACAgent`: optimiser, target update, update step.

As in a TorchRL training script, the loss module (the agent's) and what
optimises it are separate: :func:`make_optimizer` builds Adam over the loss's
parameters, and :class:`MetaSACUpdater` does one gradient step on a sampled
batch, the soft update of the target networks (TorchRL's ``SoftUpdate``) and
the critic warm-up of ``MetaSACConfig.actor_delay``.
"""
from __future__ import annotations

import torch
from torchrl.objectives import SoftUpdate

from ..objectives import ContextSACLoss
from .agent import MetaSACAgent

#: Loss terms that move the actor (and alpha): left out of the step during the critic warm-up.
ACTOR_TERMS = ("loss_actor", "loss_alpha", "loss_bc")


def make_optimizer(agent: MetaSACAgent) -> torch.optim.Adam:
    """Adam over the agent's loss: SAC's networks and alpha at ``config.lr``, the encoder at ``config.encoder_lr``.

    Fused (one kernel over every parameter tensor): on 2 CPU cores at Table 5's sizes its step takes 1.2 ms
    where the per-tensor loop takes 2.8 ms (``docs/performance.md``).
    """
    cfg = agent.config
    groups = [{"params": list(agent.loss_module.sac_loss.parameters()), "lr": cfg.lr}]
    if agent.context_encoder is not None:
        groups.append({"params": list(agent.context_encoder.parameters()), "lr": cfg.encoder_lr})
    return torch.optim.Adam(groups, fused=True)


class MetaSACUpdater:
    """Gradient steps of one agent: its optimiser, its soft target updater and the warm-up.

    Args:
        agent: the :class:`MetaSACAgent` to train (its ``num_updates`` counts the steps).
        optimizer: default :func:`make_optimizer` of the agent.
        target_updater: default ``SoftUpdate(agent's SACLoss, tau=config.tau)``.

    Save ``optimizer.state_dict()`` beside ``agent.state_dict()`` to resume a run.
    """

    def __init__(self, agent: MetaSACAgent, optimizer: torch.optim.Optimizer | None = None,
                 target_updater=None):
        if not isinstance(agent, MetaSACAgent):
            raise ValueError(f"agent must be a MetaSACAgent (make_meta_sac); got {type(agent).__name__}")
        self.agent = agent
        self.optimizer = make_optimizer(agent) if optimizer is None else optimizer
        self.target_updater = (SoftUpdate(agent.loss_module.sac_loss, tau=agent.config.tau)
                               if target_updater is None else target_updater)

    @property
    def actor_frozen(self) -> bool:
        """Whether the next update still belongs to the critic warm-up (``config.actor_delay``)."""
        return int(self.agent.num_updates) < self.agent.config.actor_delay

    def update(self, batch) -> dict:
        """One gradient step on every loss term and a soft target update; returns the scalars.

        During the critic warm-up (the first ``config.actor_delay`` updates) the actor's terms
        (:data:`ACTOR_TERMS`) are left out of the step: the actor and alpha keep their values.
        """
        losses = self.agent.loss_module(batch)
        skip = ACTOR_TERMS if self.actor_frozen else ()
        total = ContextSACLoss.total(losses, skip=skip)
        self.optimizer.zero_grad(set_to_none=True)
        total.backward()
        self.optimizer.step()
        self.target_updater.step()
        self.agent.num_updates += 1
        return {k: float(v.detach()) for k, v in losses.items()}
