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
                         val_fields: torch.Tensor | None = None, lr_milestones: tuple[float, ...] = (),
                         mirror: bool = False):
    """Fit an autoencoder to ``fields`` (N, C, *grid) by MSE reconstruction.

    The input scale is set to the fields' RMS value (so LeakyReLU layers see
    O(1) inputs whatever the units). Held-out fields measure generalisation
    against the zero-field baseline (predicting u = 0): ``val_fields`` when
    given (fields of other simulators: the honest measure, since consecutive
    fields of one episode are nearly alike), else a random ``val_fraction``
    of ``fields``.

    ``lr_milestones``: fractions of the fit's steps after which the learning
    rate drops tenfold (``(0.7, 0.9)``: 1e-3, then 1e-4, then 1e-5); empty for
    a constant rate. At a constant 1e-3 the held-out error still jumps from one
    epoch to the next; the drops let it settle.

    ``mirror``: each batch sees half its 2D fields mirrored left to right
    (u_x negated), the tank's symmetry to half a simulation cell: twice the scenes for the same
    simulation time. Needs (N, 2, H, W) fields with x along W, u_x first.

    Returns:
        (model, history) with history lists ``train_loss`` and ``lr`` (per epoch: the
        mean loss and the rate at the epoch's end) and
        scalars ``val_loss``, ``val_zero_baseline`` (MSEs in field units) and
        ``val_explained`` (1 - their ratio: the fraction of the held-out
        fields' mean square the reconstruction carries).
    """
    if fields.dim() < 4:
        raise ValueError(f"fields must have shape (N, C, *grid); got {tuple(fields.shape)}")
    if mirror and (fields.dim() != 4 or fields.shape[1] != 2):
        raise ValueError(f"mirror=True needs 2D fields (N, 2, H, W) (u_x, u_y); got {tuple(fields.shape)}")
    if any(not 0.0 < m < 1.0 for m in lr_milestones) or list(lr_milestones) != sorted(lr_milestones):
        raise ValueError(f"lr_milestones must be increasing fractions in (0, 1); got {tuple(lr_milestones)}")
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
    steps = epochs * -(-train.shape[0] // batch_size)
    schedule = torch.optim.lr_scheduler.MultiStepLR(opt, [int(m * steps) for m in lr_milestones], gamma=0.1)
    history = {"train_loss": [], "lr": []}
    model.train()
    for _ in range(epochs):
        order = torch.randperm(train.shape[0], generator=generator)
        total = 0.0
        for i in range(0, train.shape[0], batch_size):
            x = train[order[i:i + batch_size]]
            if mirror:
                x = _mirror_half(x, generator)
            loss = (model(x) - x).pow(2).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            schedule.step()
            total += float(loss.detach()) * x.shape[0]
        history["train_loss"].append(total / max(1, train.shape[0]))
        history["lr"].append(opt.param_groups[0]["lr"])
    model.eval()
    if val.shape[0]:
        with torch.no_grad():
            history["val_loss"] = float((model(val) - val).pow(2).mean())
            history["val_zero_baseline"] = float(val.pow(2).mean())
        history["val_explained"] = 1.0 - history["val_loss"] / max(history["val_zero_baseline"], 1e-12)
    return model, history


def _mirror_half(x: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
    """``x`` (N, 2, H, W) with a random half of its fields mirrored in x: columns reversed, u_x negated."""
    flipped = x.flip(-1) * torch.tensor([-1.0, 1.0]).view(1, 2, 1, 1)
    pick = torch.rand(x.shape[0], generator=generator) < 0.5
    return torch.where(pick.view(-1, 1, 1, 1), flipped, x)
