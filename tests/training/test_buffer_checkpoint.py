"""A replay buffer's checkpoint holds only what is filled, packed, and restores the buffer bit for bit."""
from __future__ import annotations

import io

import pytest
import torch
from torchrl.envs import TransformedEnv

from torchrl_fluid.data import TrajectoryHER, TrajectoryReplayBuffer
from torchrl_fluid.data.compact import pack_trajectories, unpack_trajectories
from torchrl_fluid.envs.toy import MultiGoalEnv
from torchrl_fluid.transforms import TaskReorder

HORIZON = 12


def rollouts(seed: int, b: int = 4, horizon: int = HORIZON):
    base = MultiGoalEnv(batch_size=b, num_balls=3, num_good=1, horizon=horizon, seed=seed)
    env = TransformedEnv(base, TaskReorder())
    torch.manual_seed(seed)
    return base, env.rollout(horizon, break_when_any_done=False)  # random actions


def saved_size(obj) -> int:
    out = io.BytesIO()
    torch.save(obj, out)
    return out.tell()


def tensor_bytes(obj) -> int:
    """The bytes of every tensor in a nest of dicts, lists and tensordicts (what a checkpoint's size grows with)."""
    if isinstance(obj, torch.Tensor):
        return obj.numel() * obj.element_size()
    if hasattr(obj, "items"):
        return sum(tensor_bytes(v) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return sum(tensor_bytes(v) for v in obj)
    return 0


def bitwise_equal(a, b) -> bool:
    keys = set(a.keys(True, True))
    if keys != set(b.keys(True, True)):
        return False
    return all(a.get(k).dtype == b.get(k).dtype and a.get(k).shape == b.get(k).shape
               and torch.equal(a.get(k).contiguous().view(torch.uint8), b.get(k).contiguous().view(torch.uint8)) for k in keys)


def test_packing_restores_every_bit_including_padding_nan_and_signed_zeros():
    _, traj = rollouts(0)
    traj = torch.cat([traj, traj[:, :5].clone().zero_()], 1)  # a padded tail: zeros past the end
    traj["next", "reward"][0, 3] = float("nan")
    traj["next", "reward"][1, 2] = -0.0
    traj["spoon"][2, 4] = -0.0  # a signed zero only at the root: the shifted next entry differs there
    packed = pack_trajectories(traj)
    kinds = {"/".join(k): e["kind"] for k, e in packed["entries"]}
    assert kinds["next/spoon"] == "shifted" and kinds["task"] == "constant" and kinds["action"] == "full"
    assert bitwise_equal(unpack_trajectories(packed), traj)
    assert tensor_bytes(packed) < 0.7 * tensor_bytes(traj.to_dict())
    with pytest.raises(ValueError, match=r"takes a \(n, K\) batch"):
        pack_trajectories(traj[0])


def test_a_checkpoint_saves_only_the_filled_trajectories():
    base, first = rollouts(0)
    big = TrajectoryReplayBuffer(capacity=1000, max_length=HORIZON, context_length=4)
    small = TrajectoryReplayBuffer(capacity=8, max_length=HORIZON, context_length=4)
    big.extend(first)
    small.extend(first)
    # the state grows with what is stored, not with the preallocated capacity
    assert saved_size(big.state_dict()) < 1.2 * saved_size(small.state_dict())
    assert saved_size(big.state_dict()) < 0.1 * saved_size(big.rb.state_dict())
    empty = TrajectoryReplayBuffer(capacity=1000, max_length=HORIZON, context_length=4)
    restored = TrajectoryReplayBuffer(capacity=1000, max_length=HORIZON, context_length=4)
    restored.load_state_dict(empty.state_dict())
    assert len(restored) == 0


@pytest.mark.parametrize("her", [False, True])
def test_a_restored_buffer_samples_and_writes_as_the_original_after_wrapping_around(her):
    """Capacity 6 after 3 batches of 4: the cursor has wrapped; the restored buffer goes on identically."""
    base, _ = rollouts(0)

    def buffer():
        relabel = TrajectoryHER(base.reward_fn, num_relabels=2, generator=torch.Generator().manual_seed(5)) if her else None
        return TrajectoryReplayBuffer(capacity=6, max_length=HORIZON, context_length=4, her=relabel)

    original = buffer()
    for seed in range(3):
        original.extend(rollouts(seed)[1])
    state = original.state_dict()
    restored = buffer()
    restored.load_state_dict(torch.load(io.BytesIO(_saved(state)), weights_only=False))
    assert len(restored) == len(original) == 6
    assert bitwise_equal(restored.rb.storage[:6], original.rb.storage[:6])
    assert restored.rb.writer.state_dict() == original.rb.writer.state_dict()
    nxt = rollouts(7)[1]
    assert restored.extend(nxt.clone()) == original.extend(nxt.clone())
    torch.manual_seed(11)
    a = original.sample(5, 3)
    torch.manual_seed(11)
    b = restored.sample(5, 3)
    assert bitwise_equal(a, b)
    assert restored.num_inserted == original.num_inserted == 16 and restored._next_id == original._next_id


def _saved(obj) -> bytes:
    out = io.BytesIO()
    torch.save(obj, out)
    return out.getvalue()


def test_a_state_of_another_shape_is_refused():
    original = TrajectoryReplayBuffer(capacity=8, max_length=HORIZON, context_length=4)
    original.extend(rollouts(0)[1])
    with pytest.raises(ValueError, match="this buffer takes 2 trajectories of 12 steps"):
        TrajectoryReplayBuffer(capacity=2, max_length=HORIZON, context_length=4).load_state_dict(original.state_dict())
