"""Encode the velocity observation with the frozen, pretrained encoder psi (section 4.1).

``"velocity"`` (*B, C, *grid) -> ``"velocity_features"`` (*B, feature_dim), at
reset and at every step, with the spec updated accordingly. The encoder is
frozen (no gradient, eval mode): the paper pretrains it and keeps it fixed
while the policy trains. ``drop_input=True`` removes the raw field from the
output (it is large: 128x128x2 floats per step), so replay buffers never store it.
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

from ..modules.velocity_autoencoder import VelocityAutoencoder, load_autoencoder


class VelocityEncoding(Transform):
    """Replace (or complement) a velocity field by its encoder features.

    Args:
        encoder: a :class:`VelocityAutoencoder` (its encoder half is used), or a
            path to a file written by :func:`~torchrl_fluid.modules.velocity_autoencoder.save_autoencoder`.
        in_key, out_key: the field and the feature entries.
        drop_input: remove ``in_key`` from the outputs and the spec.
    """

    def __init__(self, encoder, in_key="velocity", out_key="velocity_features", drop_input: bool = False):
        if not isinstance(encoder, VelocityAutoencoder):
            encoder = load_autoencoder(encoder)
        super().__init__(in_keys=[in_key], out_keys=[out_key])
        self.autoencoder = encoder.eval()
        for p in self.autoencoder.parameters():
            p.requires_grad_(False)
        self.drop_input = drop_input

    @property
    def feature_dim(self) -> int:
        return self.autoencoder.feature_dim

    def train(self, mode: bool = True):
        super().train(mode)
        self.autoencoder.eval()  # frozen: always in eval mode
        return self

    def _encode(self, field: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return self.autoencoder.encode(field)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        key, out = self.in_keys[0], self.out_keys[0]
        field = next_tensordict.get(key, None)
        if field is None:
            raise ValueError(f"VelocityEncoding: {key!r} is missing; the tensordict holds "
                             f"{list(next_tensordict.keys(True, True))}")
        next_tensordict.set(out, self._encode(field))
        if self.drop_input:
            next_tensordict.exclude(key, inplace=True)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        key, out = self.in_keys[0], self.out_keys[0]
        if key not in observation_spec.keys(True, True):
            raise ValueError(f"VelocityEncoding: the env has no {key!r} observation; its observations: "
                             f"{list(observation_spec.keys(True, True))}")
        spec = observation_spec[key]
        cfg = self.autoencoder.config
        event = (cfg.in_channels, *cfg.grid)
        if tuple(spec.shape[-len(event):]) != event:
            raise ValueError(f"VelocityEncoding: {key!r} has shape {tuple(spec.shape)} but the encoder expects "
                             f"(*batch, {', '.join(map(str, event))}); pretrain it on this observation grid")
        batch = spec.shape[: len(spec.shape) - len(event)]
        observation_spec[out] = Unbounded(shape=(*batch, self.feature_dim), dtype=torch.float32, device=spec.device)
        if self.drop_input:
            del observation_spec[key]
        return observation_spec
