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
batch (transitions whose ``demonstration`` entry is true, written by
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

from dataclasses import dataclass, fields

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import LossModule, SACLoss

from ..modules.context_encoder import ContextEncoder, kl_to_standard_normal

#: The keys of :class:`ContextSACLoss` that are :class:`~torchrl.objectives.SACLoss`'s too: setting one
#: sets it on the wrapped SACLoss, which reads them in its loss terms and its value estimator.
SAC_KEYS = ("action", "state_action_value", "value", "reward", "done", "terminated", "priority_weight")


class ContextSACLoss(LossModule):
    """SACLoss terms plus the context encoder's KL term, from one trajectory batch.

    Args:
        sac_loss: a :class:`SACLoss` built with a value network (v1), whose
            actor/Q/value networks read the ``z`` key when an encoder is given.
        context_encoder: the :class:`ContextEncoder`, or ``None`` for plain SAC
            (then the input needs no context).
        kl_weight: beta of equation (7).
        bc_weight: weight of the behaviour-cloning term on demonstrated
            transitions (0: plain SAC, the paper).
        bc_filter: apply the Q-filter (False: imitate every demonstration).

    Keys: every tensordict entry it reads or writes is a field of
    :attr:`tensor_keys` (TorchRL's convention); rename them with :meth:`set_keys`,
    e.g. ``loss.set_keys(z="latent", action="act")``. Those it shares with
    SACLoss (:data:`SAC_KEYS`) start as the wrapped SACLoss's own and are set
    on it too.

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

    @dataclass
    class _AcceptedKeys:
        """The tensordict keys the loss reads and writes (defaults shown); set them with ``set_keys``.

        Attributes:
            transitions: the sampled SAC tuples, batch ``[M, L]``.
            context: the first T tuples of the same trajectories, batch ``[M, T]`` (read by the encoder).
            context_mask: optional bool ``[M, T]``, the valid context tuples.
            z: where the inferred latent is written in the tuples (root and ``"next"``) for the networks.
            demonstration: the bool entry of a tuple that marks a demonstrated action.
            action, state_action_value, value, reward, done, terminated, priority_weight:
                SACLoss's keys of the same names (:data:`SAC_KEYS`), read inside the tuples.
        """

        transitions: NestedKey = "transitions"
        context: NestedKey = "context"
        context_mask: NestedKey = "context_mask"
        z: NestedKey = "z"
        demonstration: NestedKey = "demonstration"
        action: NestedKey = "action"
        state_action_value: NestedKey = "state_action_value"
        value: NestedKey = "state_value"
        reward: NestedKey = "reward"
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"
        priority_weight: NestedKey = "priority_weight"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(self, sac_loss: SACLoss, context_encoder: ContextEncoder | None = None,
                 kl_weight: float = 0.1, bc_weight: float = 0.0, bc_filter: bool = True):
        super().__init__()
        if not isinstance(sac_loss, SACLoss):
            raise ValueError(f"sac_loss must be a torchrl SACLoss; got {type(sac_loss).__name__}")
        # SACLoss has no public version flag; v1 is the one built with a value network, whose
        # parameters it keeps as the public attribute value_network_params (None in v2)
        if getattr(sac_loss, "value_network_params", None) is None:
            raise ValueError("sac_loss must be SAC v1 (built with a value_network): the paper's critic is double Q + value")
        if kl_weight < 0:
            raise ValueError(f"kl_weight must be >= 0; got {kl_weight}")
        if not bc_weight >= 0:
            raise ValueError(f"bc_weight must be >= 0; got {bc_weight}")
        self.sac_loss = sac_loss
        self.context_encoder = context_encoder
        self.kl_weight = float(kl_weight)
        self.bc_weight = float(bc_weight)
        self.bc_filter = bool(bc_filter)
        for name in SAC_KEYS:  # start from the keys the wrapped SACLoss already reads
            setattr(self.tensor_keys, name, getattr(sac_loss.tensor_keys, name))

    def set_keys(self, **kwargs) -> None:
        """Rename tensordict keys (fields of :attr:`tensor_keys`; ``None`` restores a default).

        The keys shared with SACLoss (:data:`SAC_KEYS`) are set on the wrapped SACLoss too.
        The networks must read the same names (e.g. ``z``, ``action``): build them with those keys.

        Raises:
            ValueError: a name that is not a key of this loss (the message lists the valid names).
        """
        valid = [f.name for f in fields(self._AcceptedKeys)]
        unknown = sorted(set(kwargs) - set(valid))
        if unknown:
            raise ValueError(f"ContextSACLoss.set_keys: unknown key name(s) {unknown}; valid names: {valid}")
        super().set_keys(**kwargs)

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        """Called by :meth:`set_keys`: hand the keys SACLoss shares to it (it owns the value estimator)."""
        shared = {name: getattr(self.tensor_keys, name) for name in kwargs if name in SAC_KEYS}
        if shared:
            self.sac_loss.set_keys(**shared)

    def infer_z(self, batch: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(z sample with gradient, loc, scale) of q(z | context), one row per trajectory."""
        keys = self.tensor_keys
        context = batch.get(keys.context, None)
        if context is None:
            raise ValueError(f"ContextSACLoss with a context encoder needs a {keys.context!r} entry "
                             "(the first T tuples of each trajectory)")
        loc, scale = self.context_encoder(context, batch.get(keys.context_mask, None))
        z = loc + scale * torch.randn_like(loc)
        return z, loc, scale

    def q_min(self, td: TensorDictBase, action: torch.Tensor) -> torch.Tensor:
        """min over the Q-networks of Q(s, action), with the critics' parameters detached; shape (N,)."""
        sac = self.sac_loss
        td_q = td.select(*sac.qvalue_network.in_keys, strict=False).clone(False)
        td_q.set(self.tensor_keys.action, action)
        values = []
        for params in sac.qvalue_network_params.detach().unbind(0):  # one parameter set per Q-network
            with params.to_module(sac.qvalue_network):
                values.append(sac.qvalue_network(td_q.clone(False)).get(self.tensor_keys.state_action_value))
        return torch.stack(values).min(0)[0].squeeze(-1)

    def bc_loss(self, td: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(weighted BC loss, demonstrated fraction, kept fraction) on flat transitions ``td``."""
        zero = torch.zeros(())
        demo_key = self.tensor_keys.demonstration
        if self.bc_weight == 0.0 or demo_key not in td.keys(True):
            return zero, zero, zero
        demo = td.get(demo_key).reshape(td.shape[0], -1)[:, 0].bool()
        if not demo.any():
            return zero, zero, zero
        d = td[demo]
        sac = self.sac_loss
        with set_exploration_type(ExplorationType.DETERMINISTIC), sac.actor_network_params.to_module(
                sac.actor_network, preserve_module_state=False):
            own = sac.actor_network.get_dist(d.clone(False)).deterministic_sample
        shown = d.get(self.tensor_keys.action)
        if self.bc_filter:
            with torch.no_grad():
                keep = (self.q_min(d, shown) > self.q_min(d, own.detach())).to(own.dtype)
        else:
            keep = torch.ones_like(own[..., 0])
        loss = self.bc_weight * (keep * ((own - shown) ** 2).sum(-1)).mean()
        return loss, demo.float().mean(), keep.mean()

    def forward(self, batch: TensorDictBase) -> TensorDictBase:
        keys = self.tensor_keys
        trans = batch.get(keys.transitions, None)
        if trans is None or trans.batch_dims != 2:
            raise ValueError(f"input needs {keys.transitions!r} of batch size [M, L] (from TrajectoryReplayBuffer.sample)")
        m, l = trans.batch_size
        if self.context_encoder is not None:
            z, loc, scale = self.infer_z(batch)
            kl = kl_to_standard_normal(loc, scale).mean()
            z_steps = z.unsqueeze(1).expand(m, l, z.shape[-1])
            with_grad = trans.clone(False)
            with_grad.set(keys.z, z_steps)
            with_grad.set(_next(keys.z), z_steps.detach())
            detached = trans.clone(False)
            detached.set(keys.z, z_steps.detach())
            detached.set(_next(keys.z), z_steps.detach())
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
            # SACLoss's public log_alpha; its private _alpha is the same value (it also clamps log_alpha
            # to min/max_alpha in place, which actor_loss above has already done)
            "alpha": sac.log_alpha.detach().exp(),
            "entropy": -meta["log_prob"].mean(),
        }, batch_size=[])

    @staticmethod
    def total(losses: TensorDictBase, skip: tuple[str, ...] = ()) -> torch.Tensor:
        """Sum of the ``loss_*`` terms, less those named in ``skip``."""
        total = 0.0  # a plain loop, not a generator: torch.compile traces it into the losses' graph
        for key, value in losses.items():
            if key.startswith("loss_") and key not in skip:
                total = total + value
        return total


def _next(key: NestedKey) -> tuple:
    """``key`` under ``"next"``."""
    return ("next", *key) if isinstance(key, tuple) else ("next", key)
