"""SAC (v1: double Q + value net) conditioned on a latent z inferred by the context encoder.

Equations (3)-(7) of the paper: the critic, value and actor losses are TorchRL's
:class:`~torchrl.objectives.SACLoss` terms, computed on transitions that carry
z; z is drawn (reparameterised) from q_phi(z | b_1:T) built from the first T
tuples of each transition's trajectory. The encoder phi is trained by
``L_critic + beta * KL(q_phi(z|b) || N(0, I))`` (equation 6): z reaches the
Q-networks with its gradient, while the actor, the value network and every
target see ``z.detach()``, so the actor's gradient never reaches the encoder
(SACLoss does not detach the actor's inputs; the z it reads is detached here).

With ``bc_weight > 0`` the actor also imitates the demonstrations in the
batch (transitions whose ``demo_key`` entry is true, written by
:class:`~torchrl_fluid.modules.PrefillPolicy`), behind the Q-filter of Nair et
al. 2018 ("Overcoming exploration in RL with demonstrations"): a demonstrated
action pulls the actor's deterministic action only where the critic rates it
above the actor's own, so the learner can leave a demonstration it has
learned to beat. ``bc_filter=False`` drops the filter (plain behaviour
cloning beside the SAC actor loss, as TD3+BC does): the critic of a short
run can overrate the actor's untried actions and filter every
demonstration out.
"""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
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
        bc_weight: weight of the behaviour-cloning term on demonstrated
            transitions (0: plain SAC, the paper).
        demo_key: the bool entry that marks a demonstrated transition.
        bc_filter: apply the Q-filter (False: imitate every demonstration).

    Input: a tensordict of batch size ``[M]`` (M trajectories), as returned by
    :meth:`torchrl_fluid.data.TrajectoryReplayBuffer.sample`, with
    ``"transitions"`` of batch ``[M, L]`` (SAC tuples), ``"context"`` of batch
    ``[M, T]`` (the first T tuples of the same trajectories) and optionally
    ``"context_mask"`` ``[M, T]`` bool.

    Output: ``loss_actor``, ``loss_qvalue``, ``loss_value``, ``loss_alpha``,
    ``loss_kl`` (already multiplied by beta; 0 without encoder), ``loss_bc``
    (already weighted; 0 without demonstrations in the batch), ``alpha``,
    ``entropy``, ``kl`` (unweighted), ``bc_demos`` (the fraction of the
    batch's transitions that are demonstrations) and ``bc_kept`` (the
    fraction of those that pass the Q-filter). Sum the ``loss_*`` terms and backprop:
    each parameter set only receives its own terms' gradient (the encoder:
    qvalue + kl).
    """

    def __init__(self, sac_loss: SACLoss, context_encoder: ContextEncoder | None = None,
                 kl_weight: float = 0.1, z_key: str = "z", bc_weight: float = 0.0,
                 demo_key: str = "demonstration", bc_filter: bool = True):
        super().__init__()
        if not isinstance(sac_loss, SACLoss):
            raise ValueError(f"sac_loss must be a torchrl SACLoss; got {type(sac_loss).__name__}")
        if getattr(sac_loss, "_version", 1) != 1:
            raise ValueError("sac_loss must be SAC v1 (built with a value_network): the paper's critic is double Q + value")
        if kl_weight < 0:
            raise ValueError(f"kl_weight must be >= 0; got {kl_weight}")
        if not bc_weight >= 0:
            raise ValueError(f"bc_weight must be >= 0; got {bc_weight}")
        self.sac_loss = sac_loss
        self.context_encoder = context_encoder
        self.kl_weight = float(kl_weight)
        self.z_key = z_key
        self.bc_weight = float(bc_weight)
        self.demo_key = demo_key
        self.bc_filter = bool(bc_filter)

    def infer_z(self, batch: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(z sample with gradient, loc, scale) of q(z | context), one row per trajectory."""
        context = batch.get("context", None)
        if context is None:
            raise ValueError("ContextSACLoss with a context encoder needs a 'context' entry (first-T tuples per trajectory)")
        loc, scale = self.context_encoder(context, batch.get("context_mask", None))
        z = loc + scale * torch.randn_like(loc)
        return z, loc, scale

    def q_min(self, td: TensorDictBase, action: torch.Tensor) -> torch.Tensor:
        """min over the Q-networks of Q(s, action), with the critics' parameters detached; shape (N,)."""
        sac = self.sac_loss
        td_q = td.select(*sac.qvalue_network.in_keys, strict=False).clone(False)
        td_q.set(sac.tensor_keys.action, action)
        values = []
        for params in sac.qvalue_network_params.detach().unbind(0):  # one parameter set per Q-network
            with params.to_module(sac.qvalue_network):
                values.append(sac.qvalue_network(td_q.clone(False)).get(sac.tensor_keys.state_action_value))
        return torch.stack(values).min(0)[0].squeeze(-1)

    def bc_loss(self, td: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(weighted BC loss, demonstrated fraction, kept fraction) on flat transitions ``td``."""
        zero = torch.zeros(())
        if self.bc_weight == 0.0 or self.demo_key not in td.keys():
            return zero, zero, zero
        demo = td.get(self.demo_key).reshape(td.shape[0], -1)[:, 0].bool()
        if not demo.any():
            return zero, zero, zero
        d = td[demo]
        sac = self.sac_loss
        with set_exploration_type(ExplorationType.DETERMINISTIC), sac.actor_network_params.to_module(
                sac.actor_network, preserve_module_state=False):
            own = sac.actor_network.get_dist(d.clone(False)).deterministic_sample
        shown = d.get(sac.tensor_keys.action)
        if self.bc_filter:
            with torch.no_grad():
                keep = (self.q_min(d, shown) > self.q_min(d, own.detach())).to(own.dtype)
        else:
            keep = torch.ones_like(own[..., 0])
        loss = self.bc_weight * (keep * ((own - shown) ** 2).sum(-1)).mean()
        return loss, demo.float().mean(), keep.mean()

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
        loss_bc, bc_demos, bc_kept = self.bc_loss(detached)
        return TensorDict({
            "loss_actor": loss_actor,
            "loss_qvalue": loss_q,
            "loss_value": loss_value,
            "loss_alpha": loss_alpha,
            "loss_kl": self.kl_weight * kl,
            "loss_bc": loss_bc,
            "bc_demos": bc_demos,
            "bc_kept": bc_kept,
            "kl": kl.detach(),
            "alpha": sac._alpha,
            "entropy": -meta["log_prob"].mean(),
        }, batch_size=[])

    @staticmethod
    def total(losses: TensorDictBase, skip: tuple[str, ...] = ()) -> torch.Tensor:
        """Sum of the ``loss_*`` terms, less those named in ``skip``."""
        return sum(v for k, v in losses.items() if k.startswith("loss_") and k not in skip)
