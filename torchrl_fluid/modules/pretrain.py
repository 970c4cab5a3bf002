"""Pretraining data and loop for the velocity autoencoder (section 4.1).

The paper runs its simulators with uniformly random actions across the
randomised parameter ranges, records 80,000 velocity fields and minimises the
reconstruction loss. Here:

* :func:`simulator_velocity_fields` does that with :class:`~torchrl_fluid.sim.MPMSimulator2D`,
  :meth:`~torchrl_fluid.sim.SceneParams2D.sample` and uniform random spoon
  accelerations, resampled to the observation grid with
  :func:`~torchrl_fluid.sim.core.observation.resample_velocity` (the env's own path);
* :func:`env_velocity_fields` takes any TorchRL env with a ``"velocity"``
  observation and a random (or given) policy;
* :func:`pretrain_autoencoder` fits a :class:`VelocityAutoencoder` on those
  fields (MSE) and reports the zero-field baseline beside its loss.

Defaults are small (a few thousand fields); pass ``num_fields=80_000`` for the paper's set.
"""
from __future__ import annotations

import math
from dataclasses import replace

import torch

from .velocity_autoencoder import VelocityAEConfig, VelocityAutoencoder


def simulator_velocity_fields(num_fields: int = 2000, resolution: int = 64, grid=(64, 64), batch_size: int = 8,
                              episode_steps: int = 40, record_every: int = 2, settle_steps: int = 2,
                              ranges=None, max_balls: int = 6, num_balls: int = 5,
                              generator: torch.Generator | None = None, simulator=None) -> torch.Tensor:
    """Velocity fields (num_fields, 2, *grid) from random-action rollouts of the 2D MPM simulator.

    Every ``episode_steps`` control steps the ``batch_size`` scenes are reset
    with parameters drawn by ``SceneParams2D.sample(ranges)`` (default: the
    paper's training ranges); each step applies spoon accelerations drawn
    uniformly within the simulator's bounds, and every ``record_every`` steps
    after ``settle_steps`` the grid velocity of each scene is recorded.

    Args:
        simulator: an existing :class:`MPMSimulator2D` to reuse (its batch size wins).
    """
    from ..sim import MPM2DConfig, MPMSimulator2D, SceneParams2D
    from ..sim.core.observation import resample_velocity

    if num_fields < 1:
        raise ValueError(f"num_fields must be >= 1; got {num_fields}")
    if record_every < 1 or episode_steps <= settle_steps:
        raise ValueError("need record_every >= 1 and episode_steps > settle_steps")
    sim = simulator or MPMSimulator2D(MPM2DConfig(resolution=resolution, batch_size=batch_size, max_balls=max_balls))
    b = sim.B
    lo = torch.tensor(sim.cfg.spoon_acceleration_bounds[0], dtype=torch.float32)
    hi = torch.tensor(sim.cfg.spoon_acceleration_bounds[1], dtype=torch.float32)
    out, have = [], 0
    while have < num_fields:
        sim.reset(SceneParams2D.sample(b, generator=generator, max_balls=sim.N, num_balls=min(num_balls, sim.N),
                                       ranges=ranges))
        for t in range(episode_steps):
            cmd = lo + (hi - lo) * torch.rand(b, 3, generator=generator)
            sim.step(cmd)
            if t >= settle_steps and (t - settle_steps) % record_every == 0:
                out.append(resample_velocity(sim.grid_velocity(), tuple(grid)))
                have += b
                if have >= num_fields:
                    break
    return torch.cat(out)[:num_fields]


@torch.no_grad()
def env_velocity_fields(env, num_fields: int, policy=None, key="velocity", episode_steps: int = 50) -> torch.Tensor:
    """Fields (num_fields, C, *grid) from any TorchRL env with a ``key`` observation.

    Repeats ``env.rollout(episode_steps, policy)`` from fresh resets (the env
    draws its randomised parameters there) with ``policy`` (default: uniform
    random actions from the action spec) and keeps the next-step fields.
    """
    if num_fields < 1:
        raise ValueError(f"num_fields must be >= 1; got {num_fields}")
    if key not in env.observation_spec.keys(True, True):
        raise ValueError(f"env has no {key!r} observation; its observations: "
                         f"{list(env.observation_spec.keys(True, True))}")
    per_step = max(1, math.prod(env.batch_size))
    out, have = [], 0
    while have < num_fields:
        n = min(episode_steps, math.ceil((num_fields - have) / per_step))
        roll = env.rollout(n, policy, auto_reset=True, break_when_any_done=False)
        fields = roll.get(("next", key))
        out.append(fields.reshape(-1, *fields.shape[roll.batch_dims:]))
        have += out[-1].shape[0]
    return torch.cat(out)[:num_fields]


def pretrain_autoencoder(fields: torch.Tensor, config: VelocityAEConfig | None = None, epochs: int = 20,
                         batch_size: int = 64, lr: float = 1e-3, val_fraction: float = 0.1,
                         generator: torch.Generator | None = None, model: VelocityAutoencoder | None = None):
    """Fit an autoencoder to ``fields`` (N, C, *grid) by MSE reconstruction.

    The input scale is set to the fields' RMS value (so LeakyReLU layers see
    O(1) inputs whatever the units). A held-out ``val_fraction`` measures
    generalisation against the zero-field baseline (predicting u = 0).

    Returns:
        (model, history) with history lists ``train_loss`` (per epoch) and
        scalars ``val_loss``, ``val_zero_baseline`` (MSEs in field units).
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
    if n_val:
        with torch.no_grad():
            history["val_loss"] = float((model(val) - val).pow(2).mean())
            history["val_zero_baseline"] = float(val.pow(2).mean())
    return model, history
