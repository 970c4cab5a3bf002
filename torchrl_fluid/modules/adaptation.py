"""Online adaptation: infer z on a simulator from its trajectories, then act with it.

At inference (section 4.3, and the paper's evaluation protocol: 2 trajectories
per unseen scene), a z-conditioned actor is given z = the mean (or a sample)
of q(z | tuples seen so far), where the tuples are the first T transitions of
each trajectory sampled on that simulator. :class:`AdaptivePolicy` keeps one
running product of Gaussians per env row, fed either online (as the rollout
goes) or from finished trajectories (:meth:`observe`).
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from .context_encoder import ContextEncoder, GaussianProduct


class AdaptivePolicy(TensorDictModuleBase):
    """Wrap a z-conditioned actor with a context that accumulates per env row.

    Args:
        actor: a TensorDict module reading ``z_key`` (and the observations) and writing ``"action"``.
        context_encoder: the trained :class:`ContextEncoder`.
        context_length: T, how many leading tuples of each trajectory feed the context.
        z_key: where z is written before the actor runs.
        online: add tuples of the ongoing trajectory as they happen.
        sample_z: draw z from q instead of using its mean.
        reset_on_init: rows flagged ``"is_init"`` (TorchRL's InitTracker) start
            a new simulator (context cleared); with False, an ``is_init`` only
            starts a new trajectory on the same simulator (context kept).

    Without an ``"is_init"`` entry, call :meth:`start_trajectory` before each
    rollout and :meth:`reset_context` when the simulator changes.
    """

    def __init__(self, actor, context_encoder: ContextEncoder, context_length: int = 8, z_key: str = "z",
                 online: bool = True, sample_z: bool = False, reset_on_init: bool = True):
        super().__init__()
        if context_length < 1:
            raise ValueError(f"context_length must be >= 1; got {context_length}")
        self.actor = actor
        self.context_encoder = context_encoder
        self.context_length = int(context_length)
        self.z_key = z_key
        self.online = online
        self.sample_z = sample_z
        self.reset_on_init = reset_on_init
        self.in_keys = list(dict.fromkeys([*context_encoder.obs_keys, *actor.in_keys]))
        self.in_keys = [k for k in self.in_keys if k != z_key]
        self.out_keys = list(dict.fromkeys([*actor.out_keys, z_key]))
        self._acc: GaussianProduct | None = None
        self._prev: TensorDictBase | None = None
        self._steps: torch.Tensor | None = None

    # ----------------------------------------------------------------- context
    def _ensure(self, batch_shape, device):
        if self._acc is None or tuple(self._acc.count.shape) != tuple(batch_shape):
            self._acc = GaussianProduct(batch_shape, self.context_encoder.latent_dim, device=device)
            self._steps = torch.zeros(tuple(batch_shape), dtype=torch.long, device=device)
            self._prev = None

    def reset_context(self) -> None:
        """Forget everything: the next rollout is on a new simulator."""
        self._acc = None
        self._prev = None
        self._steps = None

    def start_trajectory(self) -> None:
        """A new trajectory on the same simulator: keep the context, restart the tuple count."""
        self._prev = None
        if self._steps is not None:
            self._steps.zero_()

    @torch.no_grad()
    def observe(self, trajectories: TensorDictBase, mask: torch.Tensor | None = None) -> None:
        """Add the first T tuples of finished trajectories, batch (*B, K), to the context of rows B."""
        if trajectories.batch_dims < 1:
            raise ValueError("trajectories need a time dim (batch size (*B, K))")
        ctx = trajectories[..., : self.context_length]
        m = None if mask is None else mask[..., : self.context_length]
        self._ensure(ctx.batch_size[:-1], ctx.device)
        loc, scale = self.context_encoder.tuple_params(ctx)
        for t in range(ctx.batch_size[-1]):
            self._acc.add(loc[..., t, :], scale[..., t, :], None if m is None else m[..., t])

    def z_moments(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Current (loc, scale) of q(z | context), one row per env."""
        if self._acc is None:
            raise RuntimeError("no context yet: run the policy or call observe() first")
        return self._acc.moments()

    # ----------------------------------------------------------------- acting
    @torch.no_grad()
    def _online_update(self, td: TensorDictBase) -> None:
        is_init = td.get("is_init", None)
        if is_init is not None:
            rows = is_init.reshape(td.batch_size)
            if rows.any():
                if self.reset_on_init:
                    self._acc.reset(rows)
                self._steps[rows] = 0
                if self._prev is not None:
                    self._prev_valid = self._prev_valid & ~rows
        if not self.online or self._prev is None:
            return
        valid = self._prev_valid & (self._steps < self.context_length)
        if not valid.any():
            return
        tup = self._prev.clone(False)
        tup.set("next", td.select(*self.context_encoder.obs_keys))
        loc, scale = self.context_encoder.tuple_params(tup)
        self._acc.add(loc, scale, valid)
        self._steps += self._prev_valid.long()

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._ensure(tensordict.batch_size, tensordict.device)
        self._online_update(tensordict)
        loc, scale = self._acc.moments()
        z = loc + scale * torch.randn_like(loc) if self.sample_z else loc
        tensordict.set(self.z_key, z)
        tensordict = self.actor(tensordict)
        keys = [*self.context_encoder.obs_keys, self.context_encoder.action_key]
        self._prev = tensordict.select(*keys).clone()
        self._prev_valid = torch.ones(tuple(tensordict.batch_size), dtype=torch.bool, device=tensordict.device)
        return tensordict

