"""reset_taichi(): a fresh Taichi program in the same process, and what it does to the simulators built before.

A restart frees every field, so a simulator built before it must refuse to run (with an error that
says why) rather than touch freed memory, and an env pool must not hand such a simulator to the next
env. A simulator built after a restart is an ordinary one: it rolls out exactly as one built before.
"""
import pytest
import torch

from torchrl_fluid.envs import make_env
from torchrl_fluid.sim import MPM2DConfig, MPMSimulator2D, SceneParams2D, reset_taichi
from torchrl_fluid.sim.core import runtime

CFG = dict(resolution=64, batch_size=2, max_balls=2)


def rollout(sim, steps: int = 6) -> torch.Tensor:
    """Balls, spoon and particle positions over a seeded reset and a fixed command sequence."""
    params = SceneParams2D.default(2, max_balls=2, num_balls=2, density_ratio=0.7)
    sim.reset(params, generator=torch.Generator().manual_seed(3))
    commands = torch.Generator().manual_seed(4)
    out = []
    for _ in range(steps):
        sim.step(torch.rand(2, 3, generator=commands) * 2 - 1)
        state = sim.state(grid=False)
        x, _, mask = sim.particles()
        out.append(torch.cat([state.balls.flatten(1), state.spoon.flatten(1), (x * mask[..., None]).flatten(1)], 1))
    return torch.stack(out)


def test_a_simulator_built_before_a_restart_refuses_every_use_and_names_the_restart():
    sim = MPMSimulator2D(MPM2DConfig(**CFG))
    rollout(sim, steps=1)
    before = runtime.generation()
    assert reset_taichi() is True
    assert runtime.generation() == before + 1
    for use in (lambda: sim.step(torch.zeros(2, 3)), lambda: sim.state(), lambda: sim.reset(), lambda: sim.pause(None)):
        with pytest.raises(RuntimeError, match="reset_taichi"):
            use()


def test_a_restart_with_nothing_built_since_the_last_is_a_no_op():
    MPMSimulator2D(MPM2DConfig(**CFG))
    assert reset_taichi() is True
    generation = runtime.generation()
    assert reset_taichi() is False
    assert runtime.generation() == generation


def test_a_simulator_built_after_a_restart_rolls_out_exactly_as_one_built_before():
    before = rollout(MPMSimulator2D(MPM2DConfig(**CFG)))
    assert reset_taichi()
    after = rollout(MPMSimulator2D(MPM2DConfig(**CFG)))
    assert before.abs().sum() > 0
    torch.testing.assert_close(after, before, rtol=0, atol=0)


def test_an_env_closed_before_a_restart_hands_no_freed_simulator_to_the_next_env():
    small = dict(distribution={"resolutions": (64,)}, obs_grid=(8, 8), max_steps=5)
    env = make_env("Scoop2D", batch_size=2, seed=0, **small)
    old = list(env.pool.sims)
    env.close()
    assert reset_taichi()
    taker = make_env("Scoop2D", batch_size=2, seed=0, **small)
    assert not any(a is b for a, b in zip(taker.pool.sims, old)), "a freed simulator was handed on"
    td = taker.reset()
    td = taker.step(td.set("action", torch.zeros(taker.action_spec.shape)))
    assert torch.isfinite(td["next", "balls"]).all() and torch.isfinite(td["next", "velocity"]).all()
    taker.close()
