"""The 2D benchmarks on the WCSPH solver, alone and mixed with MPM per episode."""
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from torchrl_fluid.envs import ScriptedScoopPolicy, make_env


@pytest.fixture(scope="module")
def mixed_env():
    # both solvers at resolution 64: each episode draws one of them per scene
    return make_env("Scoop2D", batch_size=4, seed=0, obs_grid=(16, 16),
                    distribution={"solvers": ("mpm", "sph"), "resolutions": (64,)})


def test_check_env_specs_with_solver_drawn_per_episode(mixed_env):
    check_env_specs(mixed_env, seed=0, break_when_any_done="both")
    seen = set()
    for _ in range(3):
        seen |= set(mixed_env.reset()["sim_params", "solver"].tolist())
    assert seen == {0, 1}, "both solvers are drawn"


def test_targeted_scoop_on_sph_passes_check_env_specs():
    env = make_env("TargetedScoop2D", batch_size=1, seed=0, obs_grid=(16, 16),
                   distribution={"solvers": ("sph",), "resolutions": (64,)})
    check_env_specs(env, seed=0, break_when_any_done="both")


def test_sph_rewards_are_the_pure_function_and_scripted_scoop_lifts_a_ball():
    """The scripted scoop through the env on SPH: one scene at resolution 40, the SPH physics
    tests' size (against 64: 0.39 of the particles, 0.63 of the substeps per control step).

    The scoop needs about 90 control steps to gather, slide under and lift; in this scene (seed 5)
    a ball is first in the spoon and clear of the water at step 87, and still is at step 100.
    (The reward under another task is checked by replay on MPM; the function is solver-agnostic.)
    """
    env = make_env("Scoop2D", batch_size=1, seed=0, obs_grid=(16, 16),
                   distribution={"solvers": ("sph",), "resolutions": (40,)})
    env.set_seed(5)
    policy = ScriptedScoopPolicy.from_env(env)
    td = env.reset()
    level = td["sim_params", "pool_box"][:, 3]
    steps = []
    for _ in range(100):
        td = env.step(policy(td))
        steps.append(td.exclude("reward").clone())
        td = td["next"]
    roll = torch.stack(steps, 0)
    rewards = roll["next", "reward"]
    assert torch.equal(env.reward_fn(roll["next"], roll["next", "task"]), rewards)
    assert (rewards > 0).any(), "the scripted scoop gets a ball into the spoon on SPH"
    # a ball ends up carried clear of the water
    balls = roll["next", "balls"][-1]
    radius = roll["next", "sim_params", "ball_radius"][-1]
    lifted = (roll["next", "in_spoon"][-1] & (balls[..., 1] - radius > level[:, None])).any(-1)
    assert lifted.all()
