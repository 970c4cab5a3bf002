"""The velocity autoencoder's pretraining fit (section 4.1): MSE reconstruction of velocity fields.

The paper runs its simulators with uniformly random actions across the
randomised parameter ranges, records 80,000 velocity fields and minimises the
reconstruction loss. :func:`pretrain_autoencoder` is that fit, on any tensor
of fields (pure torch), and reports the zero-field baseline beside its loss.
The fields come from the simulators or from an env
(:mod:`torchrl_fluid.training.velocity_fields`).
"""
from __future__ import annotations

from dataclasses import replace

import torch

from .velocity_autoencoder import VelocityAEConfig, VelocityAutoencoder


def pretrain_autoencoder(fields: torch.Tensor, config: VelocityAEConfig | None = None, epochs: int = 20,
                         batch_size: int = 64, lr: float = 1e-3, val_fraction: float = 0.1,
                         generator: torch.Generator | None = None, model: VelocityAutoencoder | None = None,
                         val_fields: torch.Tensor | None = None):
    """Fit an autoencoder to ``fields`` (N, C, *grid) by MSE reconstruction.

    The input scale is set to the fields' RMS value (so LeakyReLU layers see
    O(1) inputs whatever the units). Held-out fields measure generalisation
    against the zero-field baseline (predicting u = 0): ``val_fields`` when
    given (fields of other simulators: the honest measure, since consecutive
    fields of one episode are nearly alike), else a random ``val_fraction``
    of ``fields``.

    Returns:
        (model, history) with history lists ``train_loss`` (per epoch) and
        scalars ``val_loss``, ``val_zero_baseline`` (MSEs in field units) and
        ``val_explained`` (1 - their ratio: the fraction of the held-out
        fields' mean square the reconstruction carries).
    """
    if fields.dim() < 4:
        raise ValueError(f"fields must have shape (N, C, *grid); got {tuple(fields.shape)}")
    fields = fields.float()
    n = fields.shape[0]
    if config is None:
        config = model.config if model is not None else (
            VelocityAEConfig.table3(fields.shape[2:], fields.shape[1]) if fields.dim() == 4
            else VelocityAEConfig.table4(fields.shape[2:], fields.shape[1]))
    scale = float(fields.pow(2).mean().sqrt().clamp_min(1e-6))
    config = replace(config, input_scale=scale)
    if model is None:
        model = VelocityAutoencoder(config)
    else:
        model.input_scale.fill_(scale)
    model._check(fields[:1])
    if val_fields is not None:
        val, train = val_fields.float(), fields
        model._check(val[:1])
    else:
        perm = torch.randperm(n, generator=generator)
        n_val = int(round(val_fraction * n)) if n > 1 else 0
        val, train = fields[perm[:n_val]], fields[perm[n_val:]]
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    history = {"train_loss": []}
    model.train()
    for _ in range(epochs):
        order = torch.randperm(train.shape[0], generator=generator)
        total = 0.0
        for i in range(0, train.shape[0], batch_size):
            x = train[order[i:i + batch_size]]
            loss = (model(x) - x).pow(2).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            total += float(loss.detach()) * x.shape[0]
        history["train_loss"].append(total / max(1, train.shape[0]))
    model.eval()
    if val.shape[0]:
        with torch.no_grad():
            history["val_loss"] = float((model(val) - val).pow(2).mean())
            history["val_zero_baseline"] = float(val.pow(2).mean())
        history["val_explained"] = 1.0 - history["val_loss"] / max(history["val_zero_baseline"], 1e-12)
    return model, history
