"""A minimal training loop over the components, shared by the learning tests (the docs show the same loop)."""
from __future__ import annotations

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_fluid.data import TrajectoryReplayBuffer
from torchrl_fluid.modules import AdaptivePolicy
from torchrl_fluid.training import MetaSACUpdater


def collect(env, policy, horizon):
    """One batch of complete trajectories (B, horizon) with the stochastic policy."""
    if isinstance(policy, AdaptivePolicy):
        policy.reset_context()
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        return env.rollout(horizon, policy, auto_reset=True, break_when_any_done=False)


def train(env, agent, buffer: TrajectoryReplayBuffer, iterations: int, updates_per_iteration: int,
          num_trajectories: int, steps_per_trajectory: int, horizon: int, warmup_iterations: int = 1):
    policy = agent.policy(online=True, sample_z=True)
    updater = MetaSACUpdater(agent)
    for it in range(iterations):
        buffer.extend(collect(env, policy, horizon).exclude(*agent.transient_keys))
        if it < warmup_iterations:
            continue
        for _ in range(updates_per_iteration):
            updater.update(buffer.sample(num_trajectories, steps_per_trajectory))
    return agent
