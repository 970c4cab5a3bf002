"""MetaSACUpdater(compile=True): the same losses and gradients as the eager update, in one graph.

The critic warm-up compiles the same function once more with the actor's terms left out of the sum; its
eager twin is tested in tests/objectives/test_context_sac.py (a second compile here would double this
file's minute).
"""
import pytest
import torch
from torch._dynamo.utils import counters

from torchrl_fluid.data import TrajectoryReplayBuffer
from torchrl_fluid.envs.toy import HiddenGainEnv
from torchrl_fluid.training import MetaSACUpdater, make_meta_sac
from torchrl_fluid.training.updates import compile_problem

SMALL = dict(obs_keys=["observation"], latent_dim=5, context_length=3, actor_cells=[16],
             critic_cells=[16], encoder_cells=[16])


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


def test_compiled_update_computes_the_eager_losses_and_gradients():
    agent, twin, buf = _agents_and_buffer()
    compiled, eager = MetaSACUpdater(agent, compile=True), MetaSACUpdater(twin)
    assert compiled.compiled and not eager.compiled
    counters.clear()
    for update in range(2):
        # start both from the same state: Adam's first steps are +-lr whatever a gradient's size, so a
        # rounding-level difference in a near-zero gradient would otherwise show in the next update
        twin.load_state_dict(agent.state_dict())
        eager.optimizer.load_state_dict(compiled.optimizer.state_dict())
        batch = buf.sample(8, 4)
        torch.manual_seed(7 + update)
        got = compiled.update(batch)
        torch.manual_seed(7 + update)  # the same draws: the compiled code samples with torch's own generator
        want = eager.update(batch)
        assert got.keys() == want.keys()
        for key in want:
            assert got[key] == pytest.approx(want[key], rel=1e-4, abs=1e-6), (update, key)
        grads, eager_grads = _grads(agent), _grads(twin)
        assert grads.keys() == eager_grads.keys()
        for name, grad in grads.items():
            if eager_grads[name] is None:
                assert grad is None, (update, name)
            else:
                torch.testing.assert_close(grad, eager_grads[name], rtol=1e-4, atol=1e-6, msg=f"{update}: {name}")
        assert sum(g is not None and bool(g.abs().sum() > 0) for g in grads.values()) > len(grads) // 2
    # the whole loss is one graph, compiled once: nothing left to Python, no recompiling per update
    assert counters["stats"]["unique_graphs"] == 1
    assert not counters["graph_break"]


def test_compile_without_a_compiler_says_what_to_do(monkeypatch):
    agent, _, _ = _agents_and_buffer()
    monkeypatch.setenv("CXX", "/nonexistent/c++")
    assert "C++ compiler" in compile_problem("cpu")
    with pytest.raises(ValueError, match=r"needs a C\+\+ compiler \(/nonexistent/c\+\+: .*or use compile=False"):
        MetaSACUpdater(agent, compile=True)
    MetaSACUpdater(agent)  # eager needs none

