"""PrefillPolicy hands over from the demonstrator to the learner, in one process and across workers."""
from __future__ import annotations

import pytest
import torch
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_fluid.envs.toy import MultiGoalEnv
from torchrl_fluid.modules import PrefillPolicy, noisy_policy
from torchrl_fluid.training import make_behaviour_policy, make_collector

B, HORIZON = 4, 5


class ConstantAction(torch.nn.Module):
    """Writes the same action everywhere (picklable, for the worker processes)."""

    def __init__(self, value: float):
        super().__init__()
        self.value = float(value)

    def forward(self, spoon: torch.Tensor) -> torch.Tensor:
        return torch.full_like(spoon, self.value)


def constant(value: float) -> TensorDictModule:
    return TensorDictModule(ConstantAction(value), in_keys=["spoon"], out_keys=["action"])


def make_env() -> MultiGoalEnv:
    # The collectors below are told not to add transforms (auto_register_policy_transforms=False):
    # these policies keep no per-episode state, so the toy env needs no InitTracker.
    return MultiGoalEnv(batch_size=B, horizon=HORIZON, seed=0)


def switched_batches(collector, policy: PrefillPolicy) -> list[torch.Tensor]:
    """Actions of two batches, with finish() + update_policy_weights_() between them."""
    actions = []
    for i, batch in enumerate(collector):
        actions.append(batch["action"])
        if i == 0:
            policy.finish()
            collector.update_policy_weights_()
        if i == 1:
            break
    collector.shutdown()
    return actions


def test_single_process_collector_switches_at_the_batch_boundary():
    policy = PrefillPolicy(constant(-0.5), constant(0.5))
    assert policy.active
    collector = Collector(make_env(), policy, frames_per_batch=B * HORIZON, total_frames=4 * B * HORIZON,
                          reset_at_each_iter=True, auto_register_policy_transforms=False)
    first, second = switched_batches(collector, policy)
    assert torch.all(first == 0.5) and torch.all(second == -0.5)
    assert not policy.active


def test_multi_process_workers_receive_the_switch_with_the_weights():
    policy = PrefillPolicy(constant(-0.5), constant(0.5))
    # the recipes' multi-process collector (atomic weight sync: workers copy weights and buffers when told)
    collector = make_collector({"kind": "multi", "num_workers": 1}, make_env, policy, frames_per_batch=B * HORIZON,
                               total_frames=4 * B * HORIZON)
    first, second = switched_batches(collector, policy)
    assert torch.all(first == 0.5), "the worker did not start with the demonstrator"
    assert torch.all(second == -0.5), "the worker kept the demonstrator after finish() + update_policy_weights_()"


def test_noisy_policy_perturbs_within_the_spec_and_only_when_exploring():
    env = make_env()
    td = env.reset()
    noisy = noisy_policy(constant(0.9), env.action_spec, sigma=0.5)
    with set_exploration_type(ExplorationType.RANDOM):
        actions = torch.stack([noisy(td.clone())["action"] for _ in range(50)])
    assert actions.std() > 0.1, "no noise under random exploration"
    assert actions.max() <= 1.0 and actions.min() >= -1.0, "noise left the action spec"
    assert (actions < 0.9).any() and (actions > 0.8).any()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        assert torch.all(noisy(td.clone())["action"] == 0.9)
    base = constant(0.9)
    assert noisy_policy(base, env.action_spec, sigma=0.0) is base  # sigma 0: the policy itself, no noise module
    with pytest.raises(ValueError, match="std >= 0"):
        noisy_policy(constant(0.9), env.action_spec, sigma=-0.1)


def test_make_behaviour_policy_validates_and_maps_random_to_init_random_frames():
    env, learner = make_env(), constant(-0.5)
    assert make_behaviour_policy({"policy": "random", "iterations": 2}, env, learner, 40) == (learner, 40)
    with pytest.raises(ValueError, match=r"train.prefill.policy must be one of \('random', 'scripted'\)"):
        make_behaviour_policy({"policy": "expert"}, env, learner, 40)
    with pytest.raises(ValueError, match="iterations must be >= 0"):
        make_behaviour_policy({"policy": "random", "iterations": -1}, env, learner, 0)


def test_behaviour_cloning_needs_demonstrations():
    env, learner = make_env(), constant(-0.5)
    with pytest.raises(ValueError, match="train.prefill.policy=random records none"):
        make_behaviour_policy({"policy": "random", "iterations": 2}, env, learner, 40, bc_weight=1.0)


def test_prefill_policy_marks_the_demonstrated_steps():
    policy = PrefillPolicy(constant(-0.5), constant(0.5))
    env = make_env()
    shown = env.rollout(3, policy)
    policy.finish()
    own = env.rollout(3, policy)
    assert shown["demonstration"].shape == (B, 3, 1) and shown["demonstration"].all()
    assert not own["demonstration"].any()


def test_demonstrator_keeps_its_scenes_after_the_handover():
    policy = PrefillPolicy(constant(-0.5), constant(0.5), active=False, demo_rows=1)
    td = make_env().rollout(3, policy)
    assert torch.all(td["action"][0] == 0.5) and torch.all(td["action"][1:] == -0.5)
    assert td["demonstration"][0].all() and not td["demonstration"][1:].any()
    with pytest.raises(ValueError, match="demo_rows must be >= 0"):
        PrefillPolicy(constant(-0.5), constant(0.5), demo_rows=-1)
    with pytest.raises(ValueError, match="demo_scenes needs a demonstrator"):
        make_behaviour_policy({"policy": "random", "iterations": 2, "demo_scenes": 1}, make_env(), constant(0.0), 40)
