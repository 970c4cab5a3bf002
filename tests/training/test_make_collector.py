"""make_collector: whole episodes per batch, and multi-process workers that take new weights only when told."""
from __future__ import annotations

import warnings

import pytest
import torch
from tensordict.nn import TensorDictModule

from torchrl_fluid.envs.toy import MultiGoalEnv
from torchrl_fluid.training import make_collector

B, HORIZON = 3, 4


class LearnedConstant(torch.nn.Module):
    """Acts with one learnable value everywhere (a stand-in for a network an optimiser changes in place)."""

    def __init__(self, value: float):
        super().__init__()
        self.value = torch.nn.Parameter(torch.tensor(float(value)))

    def forward(self, spoon: torch.Tensor) -> torch.Tensor:
        return self.value.detach().expand_as(spoon).clone()


def make_env() -> MultiGoalEnv:
    return MultiGoalEnv(batch_size=B, horizon=HORIZON, seed=0)


def test_multi_process_workers_see_an_in_place_update_only_after_update_policy_weights():
    policy = TensorDictModule(LearnedConstant(0.5), in_keys=["spoon"], out_keys=["action"])
    workers = 2
    with warnings.catch_warnings():
        # torchrl 0.15 warns when the weight-sync mode or the env transforms are left to its changing defaults
        warnings.simplefilter("error", FutureWarning)
        collector = make_collector({"kind": "multi", "num_workers": workers}, make_env, policy,
                                   frames_per_batch=workers * B * HORIZON, total_frames=3 * workers * B * HORIZON)
        actions = []
        try:
            for i, batch in enumerate(collector):
                assert batch.numel() == workers * B * HORIZON
                actions.append(batch["action"])
                if i == 0:
                    with torch.no_grad():  # what an optimiser step does: the learner's weights change in place
                        policy.module.value.fill_(-0.5)
                if i == 1:
                    collector.update_policy_weights_()
        finally:
            collector.shutdown()
    assert len(actions) == 3
    assert torch.all(actions[0] == 0.5)
    assert torch.all(actions[1] == 0.5), "a worker read the learner's weights mid-update, before update_policy_weights_()"
    assert torch.all(actions[2] == -0.5), "update_policy_weights_() did not reach the workers"


def test_single_process_collector_yields_one_whole_episode_per_scene():
    policy = TensorDictModule(LearnedConstant(0.25), in_keys=["spoon"], out_keys=["action"])
    with warnings.catch_warnings():
        warnings.simplefilter("error", FutureWarning)
        collector = make_collector({"kind": "single"}, make_env, policy, frames_per_batch=B * HORIZON,
                                   total_frames=B * HORIZON)
        batch = next(iter(collector))
        collector.shutdown()
    assert batch.shape == torch.Size([B, HORIZON])
    done = batch["next", "done"].reshape(B, HORIZON)
    assert torch.all(done[:, -1]) and not done[:, :-1].any(), "each row must be one episode, start to end"
    ids = batch["collector", "traj_ids"]
    assert torch.all(ids == ids[:, :1]) and len(set(ids[:, 0].tolist())) == B


def test_unknown_collector_kind_and_bad_worker_counts_are_rejected():
    policy = TensorDictModule(LearnedConstant(0.0), in_keys=["spoon"], out_keys=["action"])
    with pytest.raises(ValueError, match="collector.kind must be one of"):
        make_collector({"kind": "threads"}, make_env, policy, frames_per_batch=B * HORIZON, total_frames=B * HORIZON)
    with pytest.raises(ValueError, match="num_workers must be >= 1"):
        make_collector({"kind": "multi", "num_workers": 0}, make_env, policy, frames_per_batch=B * HORIZON,
                       total_frames=B * HORIZON)
