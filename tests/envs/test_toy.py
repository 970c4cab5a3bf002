"""The cheap sanity-check envs: spec compliance, dynamics, rewards as pure functions."""
import torch
from torchrl.envs.utils import check_env_specs

from torchrl_fluid.envs.toy import HiddenGainEnv, MultiGoalEnv


def test_specs_pass_torchrl_check():
    check_env_specs(HiddenGainEnv(batch_size=4), seed=0)
    check_env_specs(MultiGoalEnv(batch_size=3, num_balls=5, num_good=2), seed=0)


def test_hidden_gain_dynamics_and_pinning():
    env = HiddenGainEnv(batch_size=4, horizon=5, seed=0)
    env.pin_params(torch.tensor([[1.0], [-1.0], [0.5], [-0.5]]))
    td = env.reset()
    td["action"] = torch.full((4, 1), 0.5)
    out = env.step(td)["next"]
    expected = (td["observation"] + 0.3 * torch.tensor([[1.0], [-1.0], [0.5], [-0.5]]) * 0.5).clamp(-2, 2)
    assert torch.allclose(out["observation"], expected)
    assert torch.equal(out["reward"], -expected.abs()) and torch.equal(out["reward"], env.reward_fn(out))
    roll = env.rollout(5, break_when_any_done=False)
    assert roll["next", "truncated"][:, -1].all() and not roll["next", "done"][:, :-1].any()
    env.pin_params(None)
    gains = torch.cat([env.reset()["sim_params", "gain"] for _ in range(20)])
    assert (gains > 0).any() and (gains < 0).any() and (gains.abs() >= 0.5).all() and (gains.abs() <= 1).all()


def test_multi_goal_reward_is_the_pure_function_of_next_state_and_task():
    env = MultiGoalEnv(batch_size=8, num_balls=4, num_good=2, horizon=15, seed=0)
    roll = env.rollout(15, break_when_any_done=False)
    assert (roll["task"].sum(-1) == 2).all() and roll["ball_mask"].all()
    assert torch.equal(roll["next", "reward"], env.reward_fn(roll["next"], roll["next", "task"]))
    d = (roll["next", "balls"] - roll["next", "spoon"].unsqueeze(-2)).norm(dim=-1)
    assert torch.equal(roll["next", "in_spoon"], d < env.catch_radius)
    # balls do not overlap and start outside the catch radius of the agent
    b = roll["balls"][:, 0]
    gaps = (b.unsqueeze(1) - b.unsqueeze(2)).norm(dim=-1) + torch.eye(4) * 9
    assert (gaps >= 2 * env.catch_radius).all() and (b.norm(dim=-1) >= 2 * env.catch_radius).all()
