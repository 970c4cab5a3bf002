"""MetaSACUpdater(compile=True): the same losses and gradients as the eager update, in one graph per phase."""
import pytest
import torch
from torch._dynamo.utils import counters

from torchrl_fluid.data import TrajectoryReplayBuffer
from torchrl_fluid.envs.toy import HiddenGainEnv
from torchrl_fluid.training import MetaSACUpdater, make_meta_sac
from torchrl_fluid.training.updates import compile_problem

SMALL = dict(obs_keys=["observation"], latent_dim=5, context_length=3, actor_cells=[16, 16],
             critic_cells=[16, 16], encoder_cells=[16, 16], actor_delay=1)


def _agents_and_buffer():
    torch.manual_seed(0)
    env = HiddenGainEnv(batch_size=8, horizon=6)
    agent = make_meta_sac(SMALL, env.observation_spec, env.action_spec)
    twin = make_meta_sac(SMALL, env.observation_spec, env.action_spec)
    twin.load_state_dict(agent.state_dict())
    buf = TrajectoryReplayBuffer(50, 6, context_length=3, exclude_keys=agent.transient_keys)
    with torch.no_grad():
        buf.extend(env.rollout(6, agent.policy(), break_when_any_done=False))
    return agent, twin, buf


def _grads(agent):
    return {n: p.grad for n, p in agent.loss_module.named_parameters()}


def test_compiled_update_computes_the_eager_losses_and_gradients_in_both_phases():
    agent, twin, buf = _agents_and_buffer()
    compiled, eager = MetaSACUpdater(agent, compile=True), MetaSACUpdater(twin)
    assert compiled.compiled and not eager.compiled
    counters.clear()
    for phase in ("critic warm-up", "all terms"):
        # start both from the same state: Adam's first steps are +-lr whatever a gradient's size, so a
        # rounding-level difference in a near-zero gradient would otherwise show in the next update
        twin.load_state_dict(agent.state_dict())
        eager.optimizer.load_state_dict(compiled.optimizer.state_dict())
        batch = buf.sample(8, 4)
        actor_before = agent.loss_module.sac_loss.actor_network_params.clone()
        torch.manual_seed(7)
        got = compiled.update(batch)
        torch.manual_seed(7)  # the same draws: the compiled code samples with torch's own generator
        want = eager.update(batch)
        assert got.keys() == want.keys()
        for key in want:
            assert got[key] == pytest.approx(want[key], rel=1e-4, abs=1e-6), (phase, key)
        grads, eager_grads = _grads(agent), _grads(twin)
        assert grads.keys() == eager_grads.keys()
        for name, grad in grads.items():
            if eager_grads[name] is None:
                assert grad is None, (phase, name)
            else:
                torch.testing.assert_close(grad, eager_grads[name], rtol=1e-4, atol=1e-6, msg=f"{phase}: {name}")
        frozen = all(torch.equal(a, b) for a, b in zip(actor_before.values(True, True),
                                                        agent.loss_module.sac_loss.actor_network_params.values(True, True)))
        assert frozen == (phase == "critic warm-up")
    # one graph for the warm-up's sum and one for the whole sum, with nothing left to Python between them
    assert counters["stats"]["unique_graphs"] == 2
    assert not counters["graph_break"]


def test_compile_without_a_compiler_says_what_to_do(monkeypatch):
    agent, _, _ = _agents_and_buffer()
    monkeypatch.setenv("CXX", "/nonexistent/c++")
    assert "C++ compiler" in compile_problem("cpu")
    with pytest.raises(ValueError, match=r"needs a C\+\+ compiler \(/nonexistent/c\+\+: .*or use compile=False"):
        MetaSACUpdater(agent, compile=True)
    MetaSACUpdater(agent)  # eager needs none

