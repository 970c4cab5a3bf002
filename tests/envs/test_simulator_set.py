"""use_simulator_set: every episode's simulator is one of a set drawn once (the paper trains on 20)."""
import pytest
import torch

from torchrl_fluid.envs import make_env


@pytest.fixture(scope="module")
def env():
    env = make_env("Scoop2D", batch_size=4, seed=0, obs_grid=(16, 16), distribution={"resolutions": (64,)})
    yield env
    env.close()


def gravities(env, resets):
    out = []
    for _ in range(resets):
        out.append(env.reset()["sim_params", "gravity"].reshape(-1))
    return torch.cat(out)


def test_episodes_draw_from_the_set_only(env):
    env.use_simulator_set(3, seed=7)
    params, _ = env.simulator_set
    the_set = params.gravity.reshape(-1)
    seen = gravities(env, 6)  # 24 episodes
    assert all(bool((the_set == g).any()) for g in seen)  # each episode runs one of the 3 simulators
    assert len(torch.unique(seen)) == 3  # and, over 24 episodes, all of them
    # the same seed draws the same set; another seed another one
    env.use_simulator_set(3, seed=7)
    assert torch.equal(env.simulator_set[0].gravity, params.gravity)
    env.use_simulator_set(3, seed=8)
    assert not torch.equal(env.simulator_set[0].gravity, params.gravity)


def test_without_a_set_every_episode_draws_anew_and_the_protocols_simulators_win(env):
    env.use_simulator_set(None)
    assert env.simulator_set is None and len(torch.unique(gravities(env, 3))) == 12
    env.use_simulator_set(2, seed=1)
    gen = torch.Generator().manual_seed(5)
    given, variant = env.distribution.sample(4, env.num_balls, env.num_balls, generator=gen)
    env.set_next_simulators(given, variant)  # the evaluation protocol's unseen simulators
    assert torch.allclose(env.reset()["sim_params", "gravity"].reshape(-1), given.gravity)
    with pytest.raises(ValueError, match="size must be an int >= 1 or None; got 0"):
        env.use_simulator_set(0)
    env.use_simulator_set(None)
