"""SAC v1 with z: the loss terms, where their gradients go, its keys, the updater and the factory's checks."""
import pytest
import torch
from tensordict import TensorDict

from torchrl_fluid.data import TrajectoryReplayBuffer
from torchrl_fluid.envs.toy import HiddenGainEnv, MultiGoalEnv
from torchrl_fluid.objectives import ContextSACLoss
from torchrl_fluid.training import MetaSACConfig, MetaSACUpdater, make_meta_sac, make_optimizer

SMALL = dict(obs_keys=["observation"], latent_dim=5, context_length=3, actor_cells=[16, 16],
             critic_cells=[16, 16], encoder_cells=[16, 16])


def _agent_and_batch(use_context=True):
    torch.manual_seed(0)
    env = HiddenGainEnv(batch_size=8, horizon=6)
    agent = make_meta_sac({**SMALL, "use_context": use_context}, env.observation_spec, env.action_spec)
    buf = TrajectoryReplayBuffer(50, 6, context_length=3, exclude_keys=agent.transient_keys)
    with torch.no_grad():
        buf.extend(env.rollout(6, agent.policy(), break_when_any_done=False))
    return agent, buf.sample(8, 4)


def test_loss_terms_and_shapes():
    agent, batch = _agent_and_batch()
    losses = agent.loss_module(batch)
    for k in ("loss_actor", "loss_qvalue", "loss_value", "loss_alpha", "loss_kl"):
        assert losses[k].shape == () and torch.isfinite(losses[k])
    assert losses["kl"] > 0  # an untrained encoder is not exactly the prior
    assert float(losses["loss_kl"].detach()) == pytest.approx(agent.config.kl_weight * float(losses["kl"]), rel=1e-5)


def test_encoder_gradient_comes_from_critic_and_kl_only():
    agent, batch = _agent_and_batch()
    losses = agent.loss_module(batch)
    enc_params = list(agent.context_encoder.parameters())

    def grad_norm(term):
        grads = torch.autograd.grad(losses[term], enc_params, retain_graph=True, allow_unused=True)
        return sum(0.0 if g is None else float(g.abs().sum()) for g in grads)

    assert grad_norm("loss_qvalue") > 0
    assert grad_norm("loss_kl") > 0
    assert grad_norm("loss_actor") == 0.0
    assert grad_norm("loss_value") == 0.0
    assert grad_norm("loss_alpha") == 0.0
    # and the actor itself does learn from its loss
    actor_grads = torch.autograd.grad(losses["loss_actor"], list(agent.actor.parameters()), retain_graph=True,
                                      allow_unused=True)
    assert any(g is not None and g.abs().sum() > 0 for g in actor_grads)


def test_update_changes_every_network_and_the_targets():
    agent, batch = _agent_and_batch()
    before = {n: p.detach().clone() for n, p in agent.loss_module.named_parameters()}
    target_before = agent.loss_module.sac_loss.target_value_network_params.clone()
    out = MetaSACUpdater(agent).update(batch)
    assert set(out) >= {"loss_actor", "loss_qvalue", "loss_value", "loss_kl"}
    changed = {n for n, p in agent.loss_module.named_parameters() if not torch.equal(p, before[n])}
    assert any(n.startswith("context_encoder") for n in changed)
    assert any("actor_network" in n for n in changed) and any("qvalue_network" in n for n in changed)
    target_after = agent.loss_module.sac_loss.target_value_network_params
    assert any(not torch.equal(a, b) for a, b in zip(target_before.values(True, True), target_after.values(True, True)))


def test_plain_sac_has_no_z_and_no_kl():
    agent, batch = _agent_and_batch(use_context=False)
    assert agent.context_encoder is None and "z" not in agent.actor.in_keys
    losses = agent.loss_module(batch)
    assert float(losses["loss_kl"]) == 0.0
    MetaSACUpdater(agent).update(batch)


def test_networks_follow_table5():
    env = HiddenGainEnv(batch_size=2)
    agent = make_meta_sac({"obs_keys": ["observation"]}, env.observation_spec, env.action_spec)
    for net in (agent.actor.module[0].module[0].module, agent.qvalue.module, agent.value.module):
        widths = [m.out_features for m in net.net if isinstance(m, torch.nn.Linear)]
        assert widths[:-1] == [300, 300, 300]
    enc = [m.out_features for m in agent.context_encoder.mlp.net if isinstance(m, torch.nn.Linear)]
    assert enc == [200, 200, 200, 2 * 20]
    assert isinstance(agent.loss_module, ContextSACLoss) and agent.loss_module.sac_loss.value_network_params is not None


def test_config_errors_name_the_problem():
    env = MultiGoalEnv(batch_size=2)
    with pytest.raises(ValueError, match="'velocity_features' is not in the spec"):
        make_meta_sac(MetaSACConfig(), env.observation_spec, env.action_spec)
    with pytest.raises(ValueError, match="unknown MetaSACConfig keys \\['hidden'\\]"):
        MetaSACConfig.from_dict({"hidden": 3})
    cfg = MetaSACConfig.from_dict({"obs_keys": ["spoon", "balls", "task"], "latent_dim": 3})
    agent = make_meta_sac(cfg, env.observation_spec, env.action_spec)
    assert agent.context_encoder.latent_dim == 3


def test_misshaped_observation_is_named_not_broadcast():
    env = MultiGoalEnv(batch_size=2, num_balls=4)
    agent = make_meta_sac({"obs_keys": ["spoon", "balls"], "use_context": False}, env.observation_spec, env.action_spec)
    other = MultiGoalEnv(batch_size=2, num_balls=3)  # a different env: 3 balls
    with pytest.raises(ValueError, match="'balls' must end with shape \\(4, 2\\)"):
        agent.actor(other.reset())


def test_factory_accepts_an_omegaconf_config():
    omegaconf = pytest.importorskip("omegaconf")
    cfg = omegaconf.OmegaConf.create({"obs_keys": ["observation"], "latent_dim": 2, "context_length": 2,
                                      "actor_cells": [8], "critic_cells": [8], "encoder_cells": [8]})
    env = HiddenGainEnv(batch_size=2)
    agent = make_meta_sac(cfg, env.observation_spec, env.action_spec)
    assert agent.config.obs_keys == ("observation",) and agent.context_encoder.latent_dim == 2


def test_context_loss_requires_sac_v1():
    from torchrl.objectives import SACLoss

    env = HiddenGainEnv(batch_size=2)
    agent = make_meta_sac({**SMALL, "use_context": False}, env.observation_spec, env.action_spec)
    v2 = SACLoss(agent.actor, agent.qvalue, target_entropy=-1.0)
    with pytest.raises(ValueError, match="SAC v1"):
        ContextSACLoss(v2)


class _Constant(torch.nn.Module):
    def __init__(self, value: float):
        super().__init__()
        self.value = value

    def forward(self, obs):
        return torch.full_like(obs, self.value)


def _bc_agent_and_batch(bc_weight=1.0, demo_value=0.8):
    """An agent with behaviour cloning and a batch drawn from one demonstrated and one own rollout."""
    from tensordict.nn import TensorDictModule

    from torchrl_fluid.modules import PrefillPolicy

    torch.manual_seed(0)
    env = HiddenGainEnv(batch_size=8, horizon=6)
    agent = make_meta_sac({**SMALL, "bc_weight": bc_weight}, env.observation_spec, env.action_spec)
    demonstrator = TensorDictModule(_Constant(demo_value), in_keys=["observation"], out_keys=["action"])
    behaviour = PrefillPolicy(agent.policy(), demonstrator)
    buf = TrajectoryReplayBuffer(50, 6, context_length=3, exclude_keys=agent.transient_keys)
    with torch.no_grad():
        buf.extend(env.rollout(6, behaviour, break_when_any_done=False))
        behaviour.finish()
        buf.extend(env.rollout(6, behaviour, break_when_any_done=False))
    return agent, buf


def _own_action(agent, batch):
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = batch["transitions"].reshape(-1).clone()
        td.set("z", agent.context_encoder(batch["context"])[0].unsqueeze(1).expand(-1, 4, -1).reshape(td.shape[0], -1))
        return agent.actor(td)["action"]


def test_bc_term_pulls_the_actor_to_demonstrations_the_critic_prefers(monkeypatch):
    agent, buf = _bc_agent_and_batch()
    loss = agent.loss_module
    batch = buf.sample(16, 4)
    demo = batch["transitions", "demonstration"]
    losses = loss(batch)
    assert float(losses["bc_demos"]) == pytest.approx(float(demo.float().mean()))
    assert 0.0 < float(losses["bc_demos"]) < 1.0
    # a critic that rates actions by their closeness to the demonstrated 0.8: every demonstration is kept
    monkeypatch.setattr(loss, "q_min", lambda td, action: -((action - 0.8) ** 2).sum(-1))
    opt = torch.optim.Adam(agent.actor.parameters(), lr=1e-2)
    demo_batch = buf.sample(16, 4)
    start = (_own_action(agent, demo_batch) - 0.8).abs().mean()
    for _ in range(150):
        out = loss(buf.sample(16, 4))
        assert float(out["bc_kept"]) == 1.0
        opt.zero_grad()
        out["loss_bc"].backward()
        opt.step()
    end = (_own_action(agent, demo_batch) - 0.8).abs().mean()
    assert end < 0.1 < start, f"the actor's action stayed {float(end):.3f} from the demonstrations (from {float(start):.3f})"


def test_q_filter_drops_demonstrations_the_critic_rates_below_the_actor(monkeypatch):
    agent, buf = _bc_agent_and_batch()
    loss = agent.loss_module
    monkeypatch.setattr(loss, "q_min", lambda td, action: torch.zeros(action.shape[0]))  # no action is better
    out = loss(buf.sample(16, 4))
    assert float(out["loss_bc"]) == 0.0 and float(out["bc_kept"]) == 0.0 and float(out["bc_demos"]) > 0.0


def test_bc_term_is_off_without_weight_or_demonstrations():
    agent, buf = _bc_agent_and_batch(bc_weight=0.0)
    out = agent.loss_module(buf.sample(16, 4))
    assert float(out["loss_bc"]) == 0.0 and float(out["bc_demos"]) == 0.0
    agent, batch = _agent_and_batch()  # no "demonstration" entry at all
    out = agent.loss_module(batch)
    assert float(out["loss_bc"]) == 0.0
    with pytest.raises(ValueError, match="bc_weight must be >= 0"):
        make_meta_sac({**SMALL, "bc_weight": -1.0}, HiddenGainEnv(batch_size=2, horizon=3).observation_spec,
                      HiddenGainEnv(batch_size=2, horizon=3).action_spec)


def test_q_min_is_the_smaller_critic_with_its_parameters_detached():
    agent, buf = _bc_agent_and_batch()
    loss = agent.loss_module
    params = loss.sac_loss.qvalue_network_params
    last = [k for k in params.keys(True, True) if k[-1] == "bias"][-1]  # the output layer's bias
    weight = last[:-1] + ("weight",)
    with torch.no_grad():  # two constant critics: Q1 = 2.5 and Q2 = -1.5 everywhere
        params.get(weight).zero_()
        params.get(last).copy_(torch.tensor([[2.5], [-1.5]]))
    td = buf.sample(16, 4)["transitions"].reshape(-1)
    td.set("z", torch.zeros(td.shape[0], agent.config.latent_dim))
    action = torch.rand(td.shape[0], 1, requires_grad=True) * 2 - 1
    q = loss.q_min(td, action)
    assert q.shape == (td.shape[0],) and torch.allclose(q, torch.full_like(q, -1.5))
    q.sum().backward()  # the graph reaches the action but not the critics
    assert all(p.grad is None for p in loss.sac_loss.qvalue_network_params.values(True, True))


def test_bc_without_the_filter_imitates_every_demonstration(monkeypatch):
    agent, buf = _bc_agent_and_batch()
    loss = agent.loss_module
    loss.bc_filter = False
    monkeypatch.setattr(loss, "q_min", lambda td, action: torch.zeros(action.shape[0]))  # would drop them all
    out = loss(buf.sample(16, 4))
    assert float(out["bc_kept"]) == 1.0 and float(out["loss_bc"]) > 0.0


def test_zero_mean_init_starts_the_deterministic_action_at_zero_and_the_mean_still_learns():
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    torch.manual_seed(0)
    env = HiddenGainEnv(batch_size=8, horizon=6)
    zero = make_meta_sac({**SMALL, "zero_mean_init": True}, env.observation_spec, env.action_spec)
    plain = make_meta_sac(SMALL, env.observation_spec, env.action_spec)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        acted = env.rollout(6, zero.policy(), break_when_any_done=False)
        other = env.rollout(6, plain.policy(), break_when_any_done=False)
    assert torch.equal(acted["action"], torch.zeros_like(acted["action"]))  # tanh(0) maps to the range's middle
    assert other["action"].abs().max() > 1e-3  # the default initialisation is not zero
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        explored = env.rollout(6, zero.policy(), break_when_any_done=False)
    assert explored["action"].std() > 0.3  # only the mean is zeroed: the exploration noise is the usual one
    buf = TrajectoryReplayBuffer(50, 6, context_length=3, exclude_keys=zero.transient_keys)
    buf.extend(explored)
    updater = MetaSACUpdater(zero)
    for _ in range(3):
        updater.update(buf.sample(8, 4))
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        trained = env.rollout(6, zero.policy(), break_when_any_done=False)
    assert trained["action"].abs().max() > 0  # the zeroed weights get gradients: the mean moves


def test_actor_delay_trains_only_the_critic_first_and_counts_through_a_checkpoint():
    torch.manual_seed(0)
    env = HiddenGainEnv(batch_size=8, horizon=6)
    agent = make_meta_sac({**SMALL, "actor_delay": 2}, env.observation_spec, env.action_spec)
    buf = TrajectoryReplayBuffer(50, 6, context_length=3, exclude_keys=agent.transient_keys)
    with torch.no_grad():
        buf.extend(env.rollout(6, agent.policy(), break_when_any_done=False))
    sac = agent.loss_module.sac_loss
    actor0 = sac.actor_network_params.clone()
    q0 = sac.qvalue_network_params.clone()
    alpha0 = sac.log_alpha.detach().clone()

    def same(a, b):
        return all(torch.equal(x, y) for x, y in zip(a.values(True, True), b.values(True, True)))

    updater = MetaSACUpdater(agent)
    for _ in range(2):
        assert updater.actor_frozen
        updater.update(buf.sample(8, 4))
    assert same(sac.actor_network_params, actor0) and torch.equal(sac.log_alpha, alpha0)  # the actor waited
    assert not same(sac.qvalue_network_params, q0)  # while the critic learned
    assert int(agent.num_updates) == 2 and not updater.actor_frozen

    # the counter is part of the saved agent: a fresh agent loaded from it is past the warm-up too
    fresh = make_meta_sac({**SMALL, "actor_delay": 2}, env.observation_spec, env.action_spec)
    fresh.load_state_dict(agent.state_dict())
    assert int(fresh.num_updates) == 2 and not MetaSACUpdater(fresh).actor_frozen
    old = {k: v for k, v in agent.state_dict().items() if k != "num_updates"}  # saved before the counter existed
    fresh.load_state_dict(old)
    assert int(fresh.num_updates) == 0

    updater.update(buf.sample(8, 4))
    assert not same(sac.actor_network_params, actor0) and not torch.equal(sac.log_alpha, alpha0)  # then it moves


@pytest.mark.parametrize("bad", [-1, 1.5, True, "3"])
def test_actor_delay_must_be_a_non_negative_int(bad):
    with pytest.raises(ValueError, match="actor_delay must be an int >= 0"):
        MetaSACConfig(actor_delay=bad)


def _renamed(batch, names):
    """``batch`` with its root entries renamed (``names``: old -> new) and ``("next", "reward")`` moved to
    ``("next", "r")`` inside the transitions."""
    batch = batch.clone()
    out = TensorDict({names.get(k, k): v for k, v in batch.items()}, batch_size=batch.batch_size)
    trans = out[names.get("transitions", "transitions")]
    trans.rename_key_(("next", "reward"), ("next", "r"))
    return out


def test_set_keys_renames_what_the_loss_reads_and_reaches_sacloss():
    agent, batch = _agent_and_batch()
    loss = agent.loss_module
    batch.set("context_mask", torch.rand(batch["context_mask"].shape) > 0.4)  # a mask that changes z
    torch.manual_seed(1)
    ref = loss(batch.clone())
    names = {"transitions": "tuples", "context": "first_tuples", "context_mask": "first_valid"}
    loss.set_keys(reward="r", **{k: v for k, v in names.items()})
    assert loss.tensor_keys.transitions == "tuples" and loss.tensor_keys.reward == "r"
    assert loss.sac_loss.tensor_keys.reward == "r"  # the shared key is SACLoss's too
    assert loss.sac_loss.value_estimator.tensor_keys.reward == "r"  # and its value estimator's
    torch.manual_seed(1)
    out = loss(_renamed(batch, names))
    for key in ref.keys():  # the same loss, read from the new names
        assert torch.equal(out[key], ref[key]), key
    torch.manual_seed(1)
    unmasked = _renamed(batch, names).exclude("first_valid")
    assert not torch.equal(loss(unmasked)["kl"], ref["kl"])  # so the renamed mask was read
    with pytest.raises(ValueError, match="needs 'tuples'"):
        loss(batch)  # the old names are no longer read
    loss.set_keys(transitions=None, reward=None)  # None restores the default
    assert loss.tensor_keys.transitions == "transitions" and loss.sac_loss.tensor_keys.reward == "reward"


def test_set_keys_renames_the_demonstration_flag():
    agent, buf = _bc_agent_and_batch()
    loss = agent.loss_module
    batch = buf.sample(16, 4)
    expected = float(batch["transitions", "demonstration"].float().mean())
    batch["transitions"].rename_key_("demonstration", "shown")
    assert float(loss(batch)["bc_demos"]) == 0.0  # under the default name no demonstration is found
    loss.set_keys(demonstration="shown")
    assert float(loss(batch)["bc_demos"]) == pytest.approx(expected) and expected > 0.0


def test_the_z_key_of_the_config_is_the_loss_key_the_networks_read():
    env = HiddenGainEnv(batch_size=8, horizon=6)
    agent = make_meta_sac({**SMALL, "z_key": "latent"}, env.observation_spec, env.action_spec)
    assert agent.loss_module.tensor_keys.z == "latent" and "latent" in agent.actor.in_keys
    buf = TrajectoryReplayBuffer(50, 6, context_length=3, exclude_keys=agent.transient_keys)
    with torch.no_grad():
        buf.extend(env.rollout(6, agent.policy(), break_when_any_done=False))
    losses = agent.loss_module(buf.sample(8, 4))  # the actor finds "latent": the loss wrote it there
    assert torch.isfinite(losses["loss_actor"])


def test_set_keys_rejects_an_unknown_name_listing_the_valid_ones():
    agent, _ = _agent_and_batch()
    with pytest.raises(ValueError, match=r"unknown key name\(s\) \['transition'\]; valid names: \['transitions', "
                                         r"'context', 'context_mask', 'z', 'demonstration', 'action'"):
        agent.loss_module.set_keys(transition="tuples")
    assert agent.loss_module.tensor_keys.transitions == "transitions"  # nothing changed


def test_the_loss_starts_from_the_keys_of_its_sacloss():
    from torchrl.objectives import SACLoss

    env = HiddenGainEnv(batch_size=2)
    agent = make_meta_sac({**SMALL, "use_context": False}, env.observation_spec, env.action_spec)
    sac = SACLoss(agent.actor, agent.qvalue, agent.value, target_entropy=-1.0)
    sac.set_keys(action="act")
    assert ContextSACLoss(sac).tensor_keys.action == "act"


def test_the_optimiser_lives_beside_the_agent_with_the_configured_rates():
    env = HiddenGainEnv(batch_size=2)
    agent = make_meta_sac({**SMALL, "lr": 1e-3, "encoder_lr": 2e-4}, env.observation_spec, env.action_spec)
    assert not any(isinstance(v, torch.optim.Optimizer) for v in vars(agent).values())
    sac_group, enc_group = make_optimizer(agent).param_groups
    assert (sac_group["lr"], enc_group["lr"]) == (1e-3, 2e-4)
    assert {id(p) for p in enc_group["params"]} == {id(p) for p in agent.context_encoder.parameters()}
    assert {id(p) for p in sac_group["params"]} == {id(p) for p in agent.loss_module.sac_loss.parameters()}
    with pytest.raises(ValueError, match="agent must be a MetaSACAgent"):
        MetaSACUpdater(agent.loss_module)
