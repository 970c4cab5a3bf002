"""The task representation (section 4.4.1): good balls first, stable, idempotent, on env, buffer and policy."""
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_fluid.envs.toy import MultiGoalEnv
from torchrl_fluid.envs.tasks import reorder_by_task
from torchrl_fluid.transforms import TaskReorder


def _known():
    balls = torch.arange(5 * 6, dtype=torch.float32).reshape(1, 5, 6)  # row i holds 6i .. 6i+5
    return TensorDict({
        "balls": balls,
        "ball_mask": torch.tensor([[True, True, True, True, False]]),
        "in_spoon": torch.tensor([[False, True, False, False, False]]),
        "task": torch.tensor([[0.0, 1.0, 0.0, 1.0, 0.0]]),
        "spoon": torch.zeros(1, 6),
    }, batch_size=[1])


def test_known_task_puts_good_balls_first_in_stable_order():
    td = reorder_by_task(_known())
    # good rows 1 and 3 first (in that order), then the bad rows 0, 2, 4 in their order
    assert td["balls"][0, :, 0].tolist() == [6.0, 18.0, 0.0, 12.0, 24.0]
    assert td["task"][0].tolist() == [1.0, 1.0, 0.0, 0.0, 0.0]
    assert td["ball_mask"][0].tolist() == [True, True, True, True, False]
    assert td["in_spoon"][0].tolist() == [True, False, False, False, False]
    assert torch.equal(td["spoon"], torch.zeros(1, 6))  # other keys untouched


def test_reorder_is_idempotent_and_works_on_trajectory_batches():
    g = torch.Generator().manual_seed(0)
    task = (torch.rand(3, 7, 4, generator=g) > 0.5).float()
    td = TensorDict({"balls": torch.randn(3, 7, 4, 2, generator=g), "task": task}, batch_size=[3, 7])
    once = reorder_by_task(td.clone(), keys=("balls", "task"))
    twice = reorder_by_task(once.clone(), keys=("balls", "task"))
    assert (once["task"][..., :-1] >= once["task"][..., 1:]).all()
    assert torch.equal(once["balls"], twice["balls"])
    # the same multiset of rows per (trajectory, step): a permutation, nothing lost
    assert torch.allclose(once["balls"].sum(-2), td["balls"].sum(-2), atol=1e-6)


def test_missing_or_misshaped_key_is_named():
    td = _known()
    with pytest.raises(ValueError, match="'in_spoon' is missing"):
        reorder_by_task(td.exclude("in_spoon"))
    bad = _known()
    bad.set("in_spoon", torch.zeros(1, 4, dtype=torch.bool), inplace=False)
    with pytest.raises(ValueError, match="per-ball key 'in_spoon' must start with the task's shape \\(1, 5\\)"):
        reorder_by_task(bad)


def test_as_env_transform_reorders_root_and_next_and_passes_spec_check():
    env = TransformedEnv(MultiGoalEnv(batch_size=4, num_balls=5, num_good=2, seed=3), TaskReorder())
    check_env_specs(env, seed=0)
    td = env.rollout(3, break_when_any_done=False)
    for t in (td, td["next"]):
        assert (t["task"][..., :2] == 1).all() and (t["task"][..., 2:] == 0).all()
    # rows still describe the same balls: in_spoon agrees with the reordered positions
    d = (td["next", "balls"] - td["next", "spoon"].unsqueeze(-2)).norm(dim=-1)
    assert torch.equal(td["next", "in_spoon"], d < env.base_env.catch_radius)


def test_as_first_policy_layer():
    env = MultiGoalEnv(batch_size=2, num_balls=3, seed=1)
    first_ball = TensorDictModule(lambda b: b[..., 0, :], in_keys=["balls"], out_keys=["target"])
    policy = TensorDictSequential(TaskReorder(), first_ball)
    td = policy(env.reset())
    good = td["task"].argmax(-1)
    raw = env.reset()  # same layout is not guaranteed; check on the policy's own input instead
    assert torch.equal(td["target"], td["balls"][:, 0]) and (td["task"][:, 0] == 1).all()
    assert raw.batch_size == td.batch_size and (good == 0).all()
