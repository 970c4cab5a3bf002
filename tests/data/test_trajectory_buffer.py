"""Trajectory storage, context sampling and the paper's trajectory-level HER (Algorithm 1)."""
import pytest
import torch
from torchrl.envs import TransformedEnv

from torchrl_fluid.data import TrajectoryHER, TrajectoryReplayBuffer, permuted_tasks
from torchrl_fluid.envs.toy import HiddenGainEnv, MultiGoalEnv
from torchrl_fluid.transforms import TaskReorder


class _Scripted:
    """Drive the agent straight at ball row ``target`` of each env."""

    def __init__(self, target):
        self.target = target

    def __call__(self, td):
        rows = torch.arange(td.shape[0])
        goal = td["balls"][rows, self.target]
        td["action"] = ((goal - td["spoon"]) / 0.15).clamp(-1, 1)
        return td


def _rollouts(target, seed=0, b=4, horizon=12):
    base = MultiGoalEnv(batch_size=b, num_balls=3, num_good=1, horizon=horizon, seed=seed)
    env = TransformedEnv(base, TaskReorder())  # stored states are in task representation: good ball at row 0
    traj = env.rollout(horizon, _Scripted(target), break_when_any_done=False)
    return base, traj


class _FixedTasks:
    """A task sampler that proposes given tasks (same for every trajectory)."""

    def __init__(self, tasks):
        self.tasks = torch.tensor(tasks, dtype=torch.float32)

    def __call__(self, task, present, num, generator):
        return self.tasks.expand(task.shape[0], *self.tasks.shape).clone()


def test_relabel_inserted_exactly_when_return_rises_with_recomputed_rewards():
    env, traj = _rollouts(target=2, b=12)  # drive at bad ball 2, sometimes passing the good ball 0
    cands = torch.tensor([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    her = TrajectoryHER(env.reward_fn, task_sampler=_FixedTasks(cands.tolist()))
    buf = TrajectoryReplayBuffer(100, 12, context_length=3, her=her)
    stats = buf.extend(traj)
    old_ret = traj["next", "reward"].sum((1, 2))
    new_ret = torch.stack([env.reward_fn(traj["next"], c.expand(12, 12, 3)).sum((1, 2)) for c in cands], 1)
    accept = new_ret > old_ret.unsqueeze(1)  # (traj, candidate)
    assert accept.any() and (~accept).any()  # both outcomes occur in this batch
    assert stats == {"inserted": 12, "relabeled": int(accept.sum())}
    stored = buf.rb.storage.get(torch.arange(len(buf)))
    new = stored[12:]
    rows, which = accept.nonzero(as_tuple=True)  # insertion order: trajectory-major, candidate-minor
    for k, (r, c) in enumerate(zip(rows.tolist(), which.tolist())):
        task = cands[c].expand(12, 3)
        # rewards are the reward function's for the new task, step by step
        assert torch.equal(new["next", "reward"][k], env.reward_fn(traj["next"][r], task))
        # the task representation was re-applied: the newly good ball is row 0, root and next
        good = int(cands[c].argmax())
        assert (new["task"][k, :, 0] == 1).all() and (new["next", "task"][k, :, 0] == 1).all()
        assert torch.equal(new["balls"][k, :, 0], traj["balls"][r, :, good])
        assert torch.equal(new["next", "in_spoon"][k, :, 0], traj["next", "in_spoon"][r, :, good])
    # fresh, distinct trajectory ids, constant along each trajectory
    ids = stored["collector", "traj_ids"]
    assert (ids == ids[:, :1]).all() and ids[:, 0].unique().numel() == len(buf)


def test_no_relabel_when_no_task_does_better():
    env, traj = _rollouts(target=0)  # go to the good ball: already the best return
    assert (traj["next", "reward"].sum(1) > 0).all()
    her = TrajectoryHER(env.reward_fn, num_relabels=8, generator=torch.Generator().manual_seed(0))
    buf = TrajectoryReplayBuffer(100, 12, her=her)
    assert buf.extend(traj) == {"inserted": 4, "relabeled": 0}


def test_equal_return_is_not_inserted():
    env, traj = _rollouts(target=2)
    her = TrajectoryHER(env.reward_fn, task_sampler=_FixedTasks([[1, 0, 0]]))  # the true task again: equal return
    buf = TrajectoryReplayBuffer(100, 12, her=her)
    assert buf.extend(traj)["relabeled"] == 0


def test_permuted_tasks_keep_the_composition_and_absent_slots():
    task = torch.tensor([[1.0, 1.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0, 0.0]])
    present = torch.tensor([[True, True, True, True, False], [True, True, False, False, False]])
    cand = permuted_tasks(task, present, 50, torch.Generator().manual_seed(0))
    assert cand.shape == (2, 50, 5)
    assert (cand.sum(-1) == task.sum(-1, keepdim=True)).all()
    assert (cand[0, :, 4] == 0).all() and (cand[1, :, 2:] == 0).all()
    assert cand[0, :, :4].sum(0).min() > 0  # every present slot gets to be good sometimes


def test_sample_returns_steps_and_the_first_tuples_of_the_same_trajectories():
    env = HiddenGainEnv(batch_size=6, horizon=10, seed=0)
    traj = env.rollout(10, break_when_any_done=False)
    buf = TrajectoryReplayBuffer(20, 10, context_length=4)
    buf.extend(traj)
    out = buf.sample(5, 3)
    assert out.batch_size == (5,) and out["transitions"].batch_size == (5, 3)
    assert out["context"].batch_size == (5, 4) and out["context_mask"].all()
    ids = out["transitions", "collector", "traj_ids"]
    assert torch.equal(ids, out["context", "collector", "traj_ids"][:, :1].expand_as(ids))
    for i in range(5):  # context rows are exactly the stored trajectory's first 4 steps
        tid = int(ids[i, 0])
        assert torch.equal(out["context", "observation"][i], traj["observation"][tid, :4])
        gains = out["transitions", "sim_params", "gain"][i]
        assert torch.equal(gains, out["context", "sim_params", "gain"][i, :1].expand_as(gains))
    slots = out["transitions", "index"]  # each tuple names its trajectory's storage slot
    assert torch.equal(slots, out["context", "index"][:, :1].expand_as(slots))
    assert torch.equal(buf.rb.storage[:].get(("collector", "traj_ids"))[slots, 0], ids)


def test_short_padded_trajectories_are_masked():
    env = HiddenGainEnv(batch_size=2, horizon=10, seed=0)
    traj = env.rollout(10, break_when_any_done=False)
    mask = torch.zeros(2, 10, dtype=torch.bool)
    mask[0, :3] = True
    mask[1, :] = True
    traj.set(("collector", "mask"), mask)
    buf = TrajectoryReplayBuffer(10, 12, context_length=5)
    buf.extend(traj)
    out = buf.sample(40, 6)
    short = out["context_mask"].sum(-1) == 3
    assert short.any() and (~short).any()
    obs_short = out["transitions", "observation"][short]
    first3 = traj["observation"][0, :3]
    assert all((o == first3).all(-1).any() for o in obs_short.reshape(-1, 1))  # only valid steps are sampled


def test_mismatched_keys_and_shapes_are_named():
    env = HiddenGainEnv(batch_size=2, horizon=5, seed=0)
    traj = env.rollout(5, break_when_any_done=False)
    buf = TrajectoryReplayBuffer(10, 5, context_length=2)
    buf.extend(traj)
    with pytest.raises(ValueError, match="missing \\['next/reward'\\]"):
        buf.extend(traj.exclude(("next", "reward")))
    with pytest.raises(ValueError, match="unexpected \\['z'\\]"):
        buf.extend(traj.clone().set("z", torch.zeros(2, 5, 3)))
    bad = traj.clone()
    bad.set("observation", torch.zeros(2, 5, 2), inplace=False)
    with pytest.raises(ValueError, match="'observation' has per-step shape \\(2,\\)"):
        buf.extend(bad)
    with pytest.raises(ValueError, match="exceed max_length"):
        buf.extend(env.rollout(5, break_when_any_done=False).expand(2, 5).clone().reshape(1, 10))


def test_her_rejects_a_task_that_changes_within_a_trajectory():
    env, traj = _rollouts(target=1)
    traj["task"][0, 5] = torch.tensor([0.0, 1.0, 0.0])
    buf = TrajectoryReplayBuffer(10, 12, her=TrajectoryHER(env.reward_fn))
    with pytest.raises(ValueError, match="constant along each trajectory"):
        buf.extend(traj)


def test_accepts_a_collector_batch_of_padded_trajectories():
    from torchrl.collectors import Collector

    env = HiddenGainEnv(batch_size=4, horizon=6, seed=0)
    collector = Collector(env, None, frames_per_batch=24, total_frames=24, trajs_per_batch=4, traj_format="padded")
    try:
        batch = next(iter(collector))
    finally:
        collector.shutdown()
    assert batch.batch_size == (4, 6) and ("collector", "mask") in batch.keys(True, True)
    buf = TrajectoryReplayBuffer(20, 8, context_length=3)
    assert buf.extend(batch) == {"inserted": 4, "relabeled": 0}
    out = buf.sample(4, 5)
    assert out["context_mask"].all() and out["transitions", "collector", "mask"].all()  # padding never sampled
