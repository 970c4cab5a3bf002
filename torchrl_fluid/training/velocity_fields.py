"""Velocity fields to pretrain the velocity autoencoder on (section 4.1): random-action rollouts.

* :func:`simulator_velocity_fields` runs the 2D MPM simulator
  (:class:`~torchrl_fluid.sim.MPMSimulator2D`) on parameters drawn by
  :meth:`~torchrl_fluid.sim.SceneParams2D.sample` with uniform random spoon
  accelerations, and resamples each grid velocity to the observation grid the
  env's own way;
* :func:`env_velocity_fields` takes any TorchRL env with a ``"velocity"``
  observation and a random (or given) policy.

The fit itself is :func:`torchrl_fluid.modules.pretrain.pretrain_autoencoder`.
Defaults are small (a few thousand fields); pass ``num_fields=80_000`` for the paper's set.
"""
from __future__ import annotations

import math

import torch

from ..sim import MPM2DConfig, MPMSimulator2D, SceneParams2D, resample_velocity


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
                                       ranges=ranges), generator=generator)  # layouts drawn from it too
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
