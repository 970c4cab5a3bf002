"""Online adaptation: z from the first T tuples of each trajectory on a simulator, accumulated."""
import torch
from torchrl.envs import InitTracker, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_fluid.envs.toy import HiddenGainEnv
from torchrl_fluid.modules import product_of_gaussians
from torchrl_fluid.training import make_meta_sac

CFG = dict(obs_keys=["observation"], latent_dim=3, context_length=4, actor_cells=[8], critic_cells=[8], encoder_cells=[8])


def _setup(env):
    torch.manual_seed(0)
    agent = make_meta_sac(CFG, env.observation_spec, env.action_spec)
    return agent, agent.context_encoder


def test_online_context_is_the_product_over_the_first_T_tuples():
    env = HiddenGainEnv(batch_size=3, horizon=10, seed=0)
    agent, enc = _setup(env)
    policy = agent.policy(online=True)
    policy.reset_context()
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        traj = env.rollout(10, policy, break_when_any_done=False)
    loc, scale = policy.z_moments()
    ref_loc, ref_scale = enc(traj[:, :4])
    assert torch.allclose(loc, ref_loc, atol=1e-5) and torch.allclose(scale, ref_scale, atol=1e-5)
    # the actor acted on the z of the tuples seen so far: prior at step 0, q(z | b_1) at step 1
    assert torch.equal(traj["z"][:, 0], torch.zeros(3, 3))
    one_loc, _ = enc(traj[:, :1])
    assert torch.allclose(traj["z"][:, 1], one_loc, atol=1e-5)


def test_contexts_accumulate_over_trajectories_on_one_simulator():
    env = HiddenGainEnv(batch_size=2, horizon=6, seed=1)
    env.pin_params(torch.tensor([[0.7], [-0.9]]))
    agent, enc = _setup(env)
    policy = agent.policy(online=True)
    policy.reset_context()
    trajs = []
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        for _ in range(2):
            policy.start_trajectory()
            trajs.append(env.rollout(6, policy, break_when_any_done=False))
    assert (trajs[1]["sim_params", "gain"] == trajs[0]["sim_params", "gain"]).all()
    both = torch.cat([t[:, :4] for t in trajs], 1)
    loc_t, scale_t = enc.tuple_params(both)
    ref_loc, ref_scale = product_of_gaussians(loc_t, scale_t)
    loc, scale = policy.z_moments()
    assert torch.allclose(loc, ref_loc, atol=1e-5) and torch.allclose(scale, ref_scale, atol=1e-5)
    # observe() on the finished trajectories gives the same context
    offline = agent.policy(online=False)
    for t in trajs:
        offline.observe(t)
    assert torch.allclose(offline.z_moments()[0], loc, atol=1e-5)


def test_is_init_starts_a_new_simulator_mid_rollout():
    env = TransformedEnv(HiddenGainEnv(batch_size=2, horizon=5, seed=2), InitTracker())
    agent, enc = _setup(env)
    policy = agent.policy(online=True, reset_on_init=True)
    with torch.no_grad():
        traj = env.rollout(10, policy, break_when_any_done=False)  # auto-resets after 5 steps
    assert traj["is_init"][:, 5].all()
    assert torch.equal(traj["z"][:, 5], torch.zeros(2, 3))  # prior again on the new episode
    loc, _ = policy.z_moments()
    ref, _ = enc(traj[:, 5:9])
    assert torch.allclose(loc, ref, atol=1e-5)
