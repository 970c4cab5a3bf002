"""gym.make_vec on the benchmark ids: B scenes of one batched simulator as a gymnasium VectorEnv.

Each test closes its vector env, so the next one of the same configuration takes its compiled
simulator (one compile for the file).
"""
from contextlib import closing

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

import torchrl_fluid
from torchrl_fluid.envs import FluidVectorEnv

ID = "torchrl_fluid/Scoop2D-v0"
SMALL = dict(distribution={"resolutions": (64,)}, obs_grid=(16, 16), max_steps=3)


def make(num_envs=2, **kwargs):
    return gym.make_vec(ID, num_envs=num_envs, **(SMALL | kwargs))


def actions(envs, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, envs.action_space.shape).astype(np.float32)


def test_make_vec_builds_one_batched_env_with_the_single_envs_spaces():
    # the single-scene env builds the simulator's fields only; nothing is compiled before a step
    with closing(gym.make(ID, **SMALL)) as single, closing(make(render_mode="rgb_array")) as envs:
        assert isinstance(envs, FluidVectorEnv) and isinstance(envs, VectorEnv)
        assert envs.env.batch_size[0] == 2 and envs.num_envs == 2  # one TorchRL env holding both scenes
        assert envs.single_observation_space == single.observation_space
        assert envs.single_action_space == single.action_space
        assert envs.observation_space == batch_space(single.observation_space, 2)
        assert envs.action_space == batch_space(single.action_space, 2)
        assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
        obs, info = envs.reset(seed=0)
        assert envs.observation_space.contains(obs)
        assert info["_step_count"].all() and (info["step_count"] == 0).all()
        assert set(info["sim_params"]) >= {"gravity", "resolution", "_gravity"}
        frames = envs.render()
        assert len(frames) == 2 and all(f.shape[2] == 3 and f.dtype == np.uint8 for f in frames)
        with pytest.raises(ValueError, match=r"shape \(2, 3\)"):
            envs.step(np.zeros(3, np.float32))
        with pytest.raises(ValueError, match="one int"):
            envs.reset(seed=[1, 2])
        with pytest.raises(ValueError, match="reset_mask"):
            envs.reset(options={"reset_mask": np.array([1, 0])})
        with pytest.raises(ValueError, match="unknown reset option"):
            envs.reset(options={"speed": 2})
    # every benchmark id has the batched vector entry point
    assert all(gym.spec(i).vector_entry_point.endswith("FluidVectorEnv") for i in torchrl_fluid.GYM_IDS.values())
    with pytest.raises(ValueError, match="autoreset_mode must be one of"):
        make(autoreset_mode="sometimes")


def rollout(envs, seed, steps):
    obs, _ = envs.reset(seed=seed)
    out = [obs]
    for t in range(steps):
        obs, reward, terminated, truncated, info = envs.step(actions(envs, t))
        out.append((obs, reward, terminated, truncated, info["sim_params"]))
    return out


def test_seeding_reproduces_the_batch_across_env_instances():
    envs = make()
    first = rollout(envs, seed=7, steps=4)
    again = rollout(envs, seed=7, steps=4)
    other = rollout(envs, seed=8, steps=1)
    envs.close()
    fresh = make()
    third = rollout(fresh, seed=7, steps=4)
    fresh.close()
    assert data_equivalence(first, again, exact=True) and data_equivalence(first, third, exact=True)
    assert not data_equivalence(first[0], other[0])


def test_next_step_autoreset_starts_finished_scenes_anew_on_the_next_step():
    with closing(make()) as envs:
        envs.reset(seed=1)
        for t in range(3):
            obs, reward, terminated, truncated, info = envs.step(actions(envs, t))
        assert truncated.all() and not terminated.any() and (info["step_count"] == 3).all()
        ended_params = info["sim_params"]["gravity"].copy()
        obs, reward, terminated, truncated, info = envs.step(actions(envs, 3))  # the action is not applied
        assert (reward == 0).all() and not truncated.any() and not terminated.any()
        assert (info["step_count"] == 0).all() and not np.allclose(info["sim_params"]["gravity"], ended_params)
        assert envs.observation_space.contains(obs)
        obs, reward, terminated, truncated, info = envs.step(actions(envs, 4))
        assert (info["step_count"] == 1).all() and not truncated.any()


def test_same_step_autoreset_returns_the_final_observation_in_info():
    with closing(make(autoreset_mode="same_step")) as envs:
        envs.reset(seed=2)
        for t in range(2):
            obs, *_ = envs.step(actions(envs, t))
        last, reward, terminated, truncated, info = envs.step(actions(envs, 2))
        assert truncated.all() and info["_final_obs"].all() and info["_final_info"].all()
        assert (info["step_count"] == 0).all()  # the observation returned is the new episode's first
        assert (info["final_info"]["step_count"] == 3).all()
        final = info["final_obs"][0]
        assert envs.single_observation_space.contains(final)
        assert not np.array_equal(final["spoon"], last["spoon"][0])
        obs, reward, terminated, truncated, info = envs.step(actions(envs, 3))
        assert (info["step_count"] == 1).all() and "final_obs" not in info


def test_partial_reset_redraws_the_marked_scenes_and_leaves_the_others():
    with closing(make(autoreset_mode="disabled")) as envs:
        envs.reset(seed=3)
        for t in range(3):
            obs, *_, info = envs.step(actions(envs, t))
        with pytest.raises(RuntimeError, match=r"scenes \[0, 1\] ended"):
            envs.step(actions(envs, 9))
        mask = np.array([True, False])
        with pytest.raises(RuntimeError, match=r"scenes \[1\] ended"):
            envs.reset(options={"reset_mask": mask})
            envs.step(actions(envs, 9))
        new, info = envs.reset(options={"reset_mask": ~mask})  # both scenes have been reset by now
        assert info["_step_count"].tolist() == [False, True] and info["step_count"][1] == 0
        obs, reward, terminated, truncated, info = envs.step(actions(envs, 4))
        assert (info["step_count"] == 1).all()
        # a partial reset leaves the other scene exactly as it was
        before = {k: v.copy() for k, v in obs.items()}
        new, info = envs.reset(options={"reset_mask": mask})
        assert info["_step_count"].tolist() == [True, False] and info["step_count"][0] == 0
        for key in new:
            np.testing.assert_array_equal(new[key][1], before[key][1])
