"""Learning sanity checks, small enough for CI (fixed seeds, one thread, about 30 s each on one core).

1. Hidden-parameter env: the sign of the dynamics' gain is drawn per episode and never observed.
   A memoryless policy on x alone can at best stay put (return about -7.5 over 10 steps); with z
   inferred from a few (s, a, s') tuples the agent drives x to 0 (about -1.5). Same budget for both.
2. Sparse multi-goal env (6 balls, 1 good): the reward only comes while the agent sits on the good
   ball. Random exploration rarely finds it, but often touches another ball: trajectory HER relabels
   those trajectories into successes, the plain buffer sees 6 times fewer.
"""
import pytest
import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from tests.metarl.helpers import train
from torchrl_fluid.data import TrajectoryHER, TrajectoryReplayBuffer
from torchrl_fluid.envs.toy import HiddenGainEnv, MultiGoalEnv
from torchrl_fluid.training import make_meta_sac
from torchrl_fluid.transforms import TaskReorder

NETS = dict(actor_cells=[64, 64], critic_cells=[64, 64], encoder_cells=[64, 64], lr=3e-3, encoder_lr=3e-3,
            tau=0.02, kl_weight=0.01)


pytestmark = pytest.mark.usefixtures("one_thread")  # tests/conftest.py: bit-reproducible training


def _gain_return(agent, use_context, horizon=10):
    """Adapt on fixed unseen scenes (2 exploratory trajectories), then the deterministic return."""
    env = HiddenGainEnv(batch_size=16, horizon=horizon, seed=123)
    env.pin_params(torch.tensor([1.0, -1.0, 0.6, -0.6] * 4).unsqueeze(-1))
    policy = agent.policy(online=True, reset_on_init=False)
    with torch.no_grad():
        if use_context:
            policy.reset_context()
            with set_exploration_type(ExplorationType.RANDOM):
                for _ in range(2):
                    policy.start_trajectory()
                    env.rollout(horizon, policy, break_when_any_done=False)
            policy.start_trajectory()
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            roll = env.rollout(horizon, policy, break_when_any_done=False)
    return float(roll["next", "reward"].sum(1).mean())


def test_context_encoder_beats_plain_sac_on_hidden_dynamics():
    horizon, returns = 10, {}
    for use_context in (True, False):
        torch.manual_seed(0)
        env = HiddenGainEnv(batch_size=16, horizon=horizon, gain_range=(1.0, 1.0), seed=0)
        agent = make_meta_sac(dict(obs_keys=["observation"], use_context=use_context, latent_dim=4, context_length=4,
                                   gamma=0.8, **NETS), env.observation_spec, env.action_spec)
        buffer = TrajectoryReplayBuffer(1000, horizon, context_length=4, exclude_keys=agent.transient_keys)
        train(env, agent, buffer, iterations=30, updates_per_iteration=20, num_trajectories=128,
              steps_per_trajectory=16, horizon=horizon)
        returns[use_context] = _gain_return(agent, use_context, horizon)
    # measured (seeds 0, 1, 2): with context -1.6, -1.7, -1.5; plain -8.2, -8.2, -8.1
    assert returns[True] > -4.0, returns
    assert returns[True] > returns[False] + 3.0, returns


def _goal_env(seed, batch_size=16, horizon=20):
    return TransformedEnv(MultiGoalEnv(batch_size=batch_size, num_balls=6, horizon=horizon, catch_radius=0.2,
                                       seed=seed), TaskReorder())


def test_trajectory_her_learns_the_sparse_multi_goal_task_where_plain_replay_does_not():
    horizon, results = 20, {}
    for use_her in (True, False):
        torch.manual_seed(0)
        env = _goal_env(0, horizon=horizon)
        agent = make_meta_sac(dict(obs_keys=["spoon", "balls", "task"], use_context=False, gamma=0.9, alpha_init=0.2,
                                   **NETS), env.observation_spec, env.action_spec)
        her = TrajectoryHER(env.base_env.reward_fn, num_relabels=6, generator=torch.Generator().manual_seed(0))
        buffer = TrajectoryReplayBuffer(2000, horizon, context_length=1, her=her if use_her else None,
                                        exclude_keys=agent.transient_keys)
        train(env, agent, buffer, iterations=30, updates_per_iteration=20, num_trajectories=128,
              steps_per_trajectory=16, horizon=horizon)
        test_env = _goal_env(123, batch_size=64, horizon=horizon)
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            ret = test_env.rollout(horizon, agent.actor, break_when_any_done=False)["next", "reward"].sum(1)
        results[use_her] = (float(ret.mean()), float((ret > 0).float().mean()), buffer.num_relabeled)
    # measured (seeds 0, 1, 2): HER return 16.6, 16.5, 16.7 (success 1.0 each);
    # plain 2.2, 1.2, 1.0 (success 0.47, 0.28, 0.27)
    assert results[True][2] > 0 and results[False][2] == 0
    assert results[True][0] > 12.0 and results[True][1] > 0.9, results
    assert results[False][1] < 0.7 and results[True][0] > 2 * results[False][0] + 5.0, results
