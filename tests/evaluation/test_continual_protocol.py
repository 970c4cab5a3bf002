"""The evaluation protocol's two orders: z carried over a simulator's trials (continual) or fresh per episode."""
import pytest
import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import InitTracker, TransformedEnv

from torchrl_fluid.envs import make_env
from torchrl_fluid.evaluation import EvaluationResult, evaluate, paired_difference, protocol_resets
from torchrl_fluid.evaluation.protocol import protocol_batches
from torchrl_fluid.training import MetaSACConfig, make_meta_sac

B, STEPS, T = 2, 4, 3


def test_protocol_orders():
    # continual: B simulators at a time, trial after trial; episode: the (simulator, trial) pairs in order
    assert protocol_batches(3, 2, 2, "continual") == [[(0, 0), (1, 0)], [(0, 1), (1, 1)], [(2, 0)], [(2, 1)]]
    assert protocol_batches(3, 2, 2, "episode") == [[(0, 0), (0, 1)], [(1, 0), (1, 1)], [(2, 0), (2, 1)]]
    with pytest.raises(ValueError, match=r"protocol must be one of \('continual', 'episode'\)"):
        protocol_batches(3, 2, 2, "sequential")


class Recorder(TensorDictModuleBase):
    """Runs an adaptive policy and keeps, per step, z (the posterior mean it acted on) and is_init."""

    def __init__(self, policy):
        super().__init__()
        self.policy = policy
        self.in_keys, self.out_keys = policy.in_keys, policy.out_keys
        self.steps = []

    def forward(self, td):
        td = self.policy(td)
        self.steps.append((td["is_init"].reshape(-1).clone(), td["z"].clone()))
        return td


@pytest.fixture(scope="module")
def setup():
    env = TransformedEnv(make_env("Scoop2D", batch_size=B, seed=0, max_steps=STEPS, obs_grid=(16, 16),
                                  distribution={"resolutions": (64,)}), InitTracker())
    torch.manual_seed(0)
    cfg = MetaSACConfig(obs_keys=("spoon", "balls", "task"), latent_dim=4, context_length=T, actor_cells=(16,),
                        critic_cells=(16,), encoder_cells=(16,))
    agent = make_meta_sac(cfg, env.observation_spec, env.action_spec)
    yield env, agent
    env.close()


def episodes(recorder):
    """The recorded steps cut into episodes (an is_init on every scene starts one)."""
    out = []
    for init, z in recorder.steps:
        if init.all():
            out.append([])
        out[-1].append(z)
    return out


def test_a_simulators_second_trial_starts_from_the_posterior_its_first_trial_built(setup):
    env, agent = setup
    policy = agent.policy(online=True)
    recorder = Recorder(policy)
    result = evaluate(env, recorder, num_simulators=B, trials=2, seed=5)  # the default protocol: continual
    assert result.protocol == "continual" and result.summary()["protocol"] == "continual"
    first, second = episodes(recorder)
    prior = first[0]
    assert torch.allclose(prior, torch.zeros_like(prior))  # no tuple yet: the prior's mean
    built = first[-1]  # after the first trial's T tuples
    assert not torch.allclose(built, prior)
    # the second trial (same simulators, a new layout) starts from the first trial's posterior, not the prior
    torch.testing.assert_close(second[0], built)
    # and adds its own first T tuples: 2T per scene by its end
    assert policy._acc.count.tolist() == [2 * T] * B
    assert policy.reset_on_init  # the policy's own setting is given back


def test_the_episode_protocol_starts_every_trial_from_the_prior(setup):
    env, agent = setup
    recorder = Recorder(agent.policy(online=True))
    result = evaluate(env, recorder, num_simulators=B, trials=2, seed=5, protocol="episode")
    assert result.protocol == "episode"
    for episode in episodes(recorder):
        assert torch.allclose(episode[0], torch.zeros_like(episode[0]))
        assert not torch.allclose(episode[-1], episode[0])


def test_results_of_different_protocols_are_not_paired():
    values = torch.ones(3, 2)
    a = EvaluationResult("m", values, [{}] * 3, label="a", protocol="continual")
    b = EvaluationResult("m", values, [{}] * 3, label="b", protocol="episode")
    with pytest.raises(ValueError, match="different protocols"):
        paired_difference(a, b)
    one = EvaluationResult("m", torch.ones(3, 1), [{}] * 3, label="c", protocol="episode")  # one trial: same order
    assert paired_difference(EvaluationResult("m", torch.ones(3, 1), [{}] * 3, label="d"), one)["mean_difference"] == 0
    # a result written before the protocol was named is an episode-protocol one
    unnamed = {k: v for k, v in b.summary().items() if k != "protocol"}
    assert EvaluationResult.from_summary(unnamed).protocol == "episode"


def test_both_protocols_draw_the_same_simulators(setup):
    env, _ = setup
    rows = {}
    for protocol in ("continual", "episode"):
        rows[protocol] = []
        for _ in protocol_resets(env, 3, 2, seed=9, simulators=rows[protocol], protocol=protocol):
            pass
    assert rows["continual"] == rows["episode"] and len(rows["episode"]) == 3
