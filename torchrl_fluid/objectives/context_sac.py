"""SAC (v1: double Q + value net) conditioned on a latent z inferred by the context encoder.

Equations (3)-(7) of the paper: the critic, value and actor losses are TorchRL's
:class:`~torchrl.objectives.SACLoss` terms, computed on transitions that carry
z; z is drawn (reparameterised) from q_phi(z | b_1:T) built from the first T
tuples of each transition's trajectory. The encoder phi is trained by
``L_critic + beta * KL(q_phi(z|b) || N(0, I))`` (equation 6): z reaches the
Q-networks with its gradient, while the actor, the value network and every
target see ``z.detach()``, so the actor's gradient never reaches the encoder
(SACLoss does not detach the actor's inputs; the z it reads is detached here).
"""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import LossModule, SACLoss

from ..modules.context_encoder import ContextEncoder, kl_to_standard_normal


class ContextSACLoss(LossModule):
    """SACLoss terms plus the context encoder's KL term, from one trajectory batch.

    Args:
        sac_loss: a :class:`SACLoss` built with a value network (v1), whose
            actor/Q/value networks read ``z_key`` when an encoder is given.
        context_encoder: the :class:`ContextEncoder`, or ``None`` for plain SAC
            (then the input needs no ``"context"``).
        kl_weight: beta of equation (7).
        z_key: where z is written for the networks.

    Input: a tensordict of batch size ``[M]`` (M trajectories), as returned by
    :meth:`torchrl_fluid.data.TrajectoryReplayBuffer.sample`, with
    ``"transitions"`` of batch ``[M, L]`` (SAC tuples), ``"context"`` of batch
    ``[M, T]`` (the first T tuples of the same trajectories) and optionally
    ``"context_mask"`` ``[M, T]`` bool.

    Output: ``loss_actor``, ``loss_qvalue``, ``loss_value``, ``loss_alpha``,
    ``loss_kl`` (already multiplied by beta; 0 without encoder), ``alpha``,
    ``entropy``, ``kl`` (unweighted). Sum the ``loss_*`` terms and backprop:
    each parameter set only receives its own terms' gradient (the encoder:
    qvalue + kl).
    """

    def __init__(self, sac_loss: SACLoss, context_encoder: ContextEncoder | None = None,
                 kl_weight: float = 0.1, z_key: str = "z"):
        super().__init__()
        if not isinstance(sac_loss, SACLoss):
            raise ValueError(f"sac_loss must be a torchrl SACLoss; got {type(sac_loss).__name__}")
        if getattr(sac_loss, "_version", 1) != 1:
            raise ValueError("sac_loss must be SAC v1 (built with a value_network): the paper's critic is double Q + value")
        if kl_weight < 0:
            raise ValueError(f"kl_weight must be >= 0; got {kl_weight}")
        self.sac_loss = sac_loss
        self.context_encoder = context_encoder
        self.kl_weight = float(kl_weight)
        self.z_key = z_key

    def infer_z(self, batch: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(z sample with gradient, loc, scale) of q(z | context), one row per trajectory."""
        context = batch.get("context", None)
        if context is None:
            raise ValueError("ContextSACLoss with a context encoder needs a 'context' entry (first-T tuples per trajectory)")
        loc, scale = self.context_encoder(context, batch.get("context_mask", None))
        z = loc + scale * torch.randn_like(loc)
        return z, loc, scale

    def forward(self, batch: TensorDictBase) -> TensorDictBase:
        trans = batch.get("transitions", None)
        if trans is None or trans.batch_dims != 2:
            raise ValueError("input needs 'transitions' of batch size [M, L] (from TrajectoryReplayBuffer.sample)")
        m, l = trans.batch_size
        if self.context_encoder is not None:
            z, loc, scale = self.infer_z(batch)
            kl = kl_to_standard_normal(loc, scale).mean()
            z_steps = z.unsqueeze(1).expand(m, l, z.shape[-1])
            with_grad = trans.clone(False)
            with_grad.set(self.z_key, z_steps)
            with_grad.set(("next", self.z_key), z_steps.detach())
            detached = trans.clone(False)
            detached.set(self.z_key, z_steps.detach())
            detached.set(("next", self.z_key), z_steps.detach())
        else:
            kl = torch.zeros(())
            with_grad = detached = trans
        with_grad = with_grad.reshape(-1)
        detached = detached.reshape(-1)
        sac = self.sac_loss
        loss_q, _ = sac.qvalue_v1_loss(with_grad)
        loss_value, _ = sac.value_loss(detached)
        loss_actor, meta = sac.actor_loss(detached)
        loss_alpha = sac.alpha_loss(meta["log_prob"]).mean()
        return TensorDict({
            "loss_actor": loss_actor,
            "loss_qvalue": loss_q,
            "loss_value": loss_value,
            "loss_alpha": loss_alpha,
            "loss_kl": self.kl_weight * kl,
            "kl": kl.detach(),
            "alpha": sac._alpha,
            "entropy": -meta["log_prob"].mean(),
        }, batch_size=[])

    @staticmethod
    def total(losses: TensorDictBase) -> torch.Tensor:
        """Sum of the ``loss_*`` terms."""
        return sum(v for k, v in losses.items() if k.startswith("loss_"))
