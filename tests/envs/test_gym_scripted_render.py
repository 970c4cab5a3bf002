"""gymnasium ids, the scripted baseline through the evaluation protocol, rendering and recording."""
import weakref

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import torchrl_fluid
from torchrl_fluid.envs import ScriptedScoopPolicy, make_env
from torchrl_fluid.evaluation import comparison_table, evaluate, record_episode

SMALL = dict(distribution={"resolutions": (64,)}, obs_grid=(16, 16))


@pytest.mark.parametrize("gym_id", sorted(torchrl_fluid.GYM_IDS_2D.values()))
def test_gymnasium_check_env(gym_id):
    env = gym.make(gym_id, max_steps=6, **SMALL)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    assert set(info["sim_params"]) >= {"gravity", "stiffness", "density_ratio", "resolution"}
    total_steps = 0
    while True:
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        total_steps += 1
        assert np.isfinite(reward)
        if terminated or truncated:
            break
    assert truncated and not terminated and total_steps == 6
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        env.step(np.zeros(2, np.float32))
    # closing the gymnasium env closes the TorchRL env under it, which hands its simulator on
    pool = weakref.ref(env.unwrapped.env.pool)  # a strong reference here would keep the pool from being handed on
    env.close()
    assert env.unwrapped.env.is_closed and pool().released


def test_gymnasium_reset_options_set_the_task():
    env = gym.make("torchrl_fluid/TargetedScoop2D-v0", **SMALL)
    task = np.array([0, 1, 0, 0, 1, 0], np.float32)
    obs, _ = env.reset(seed=0, options={"task": task})
    assert np.array_equal(obs["task"], task)


def test_scripted_baseline_scoops_balls_over_the_protocol():
    env = make_env("Scoop2D", batch_size=4, seed=0, **SMALL)
    result = evaluate(env, ScriptedScoopPolicy.from_env(env), num_simulators=4, trials=1, seed=11, label="scripted")
    assert result.values.shape == (4, 1)
    # at least half the episodes end with a ball scooped (the full 20 x 3 protocol at 128^2 gives
    # 0.75 balls per episode, see docs/envs.md; a scene whose balls all sink gives 0)
    assert result.mean >= 0.5, result.table()
    assert int((result.values > 0).sum()) >= 2
    table = comparison_table([result])
    assert "| scripted | balls_scooped |" in table and len(result.simulators) == 4


def test_render_and_record_episode(tmp_path):
    env = make_env("Scoop2D", batch_size=1, seed=0, **SMALL)
    td = env.reset()
    frame = env.render(0, size=96)
    assert frame.shape == (96, 96, 3) and frame.dtype == np.uint8 and frame.std() > 0
    with pytest.raises(ValueError, match=r"scene must lie in \[0, 0\]"):
        env.render(3)
    policy = ScriptedScoopPolicy.from_env(env)
    path, rollout = record_episode(env, policy, tmp_path / "episode.gif", max_steps=6, size=64)
    assert path.exists() and path.stat().st_size > 1000
    assert rollout.shape == (6, 1) and torch.isfinite(rollout["next", "reward"]).all()
