"""A closed env hands its compiled simulators to the next env of the same configuration.

Taichi compiles each simulator instance's kernels anew (seconds on a CPU), so
an env that is closed or collected gives its pool's simulators back, and the
next env built with the same configuration takes them, reset, instead of
compiling. These tests check that the taken simulator behaves exactly as a
fresh one (nothing of the earlier episodes leaks), that only an identical
configuration takes it, and that nothing held elsewhere is handed on.
"""
import pytest
import torch

from torchrl_fluid.envs import make_env

SMALL = dict(distribution={"resolutions": (64,)}, obs_grid=(8, 8), max_steps=20)


def rollout(env, seed: int, steps: int = 8) -> torch.Tensor:
    """Every state entry the env observes over ``steps`` steps of a seeded action sequence, after a seeded reset."""
    env.set_seed(seed)
    td = env.reset()
    gen = torch.Generator().manual_seed(seed)
    keys = [k for k in ("balls", "spoon", "spouts", "velocity", "key_hits", "key_hit_time") if k in td.keys()]
    out = []
    for _ in range(steps):
        action = torch.rand(env.action_spec.shape, generator=gen) * 2 - 1
        step = env.step(td.set("action", action))
        td = step["next"]
        out.append(torch.cat([td[k].flatten(1).float() for k in keys] + [td["reward"].flatten(1)], 1))
    return torch.stack(out)


def test_the_next_env_of_the_same_configuration_takes_the_simulators_and_rolls_out_as_a_fresh_one():
    first = make_env("Scoop2D", batch_size=2, seed=0, **SMALL)
    ids = [id(sim) for sim in first.pool.sims]  # not the simulators: a simulator held elsewhere is not handed on
    fresh = rollout(first, seed=7)
    rollout(first, seed=8)  # other episodes, so a leak of state would show
    first.close()
    second = make_env("Scoop2D", batch_size=2, seed=0, **SMALL)
    assert [id(sim) for sim in second.pool.sims] == ids, "the closed env's simulators were not reused"
    torch.testing.assert_close(rollout(second, seed=7), fresh, rtol=0, atol=0)
    # another batch size is another field layout: it builds its own
    other = make_env("Scoop2D", batch_size=1, seed=0, **SMALL)
    assert not {id(sim) for sim in other.pool.sims} & set(ids)
    second.close()
    other.close()


def test_a_closed_env_refuses_to_step_and_closing_twice_is_harmless():
    env = make_env("Scoop2D", batch_size=2, seed=0, **SMALL)
    td = env.reset()
    env.close()
    env.close(raise_if_closed=False)
    with pytest.raises(RuntimeError, match="released"):
        env.step(td.set("action", torch.zeros(env.action_spec.shape)))


def test_a_pool_held_elsewhere_is_not_handed_on():
    env = make_env("Scoop2D", batch_size=2, seed=0, **SMALL)
    held = env.pool
    env.close()
    assert not held.released
    taker = make_env("Scoop2D", batch_size=2, seed=0, **SMALL)
    assert not any(a is b for a, b in zip(taker.pool.sims, held.sims)), "a held pool's simulators served two owners"
    held.step(torch.zeros(2, 3))  # the holder still has working simulators
    taker.close()


def test_a_collected_env_hands_its_simulators_on():
    # three scenes: a configuration only this test builds, so no other handed-back simulator is waiting
    env = make_env("Scoop2D", batch_size=3, seed=0, **SMALL)
    ids = [id(sim) for sim in env.pool.sims]
    del env  # no gc.collect(): the next build collects a dropped env itself before it compiles
    taker = make_env("Scoop2D", batch_size=3, seed=0, **SMALL)
    assert [id(sim) for sim in taker.pool.sims] == ids
    taker.close()


def test_a_3d_env_takes_a_closed_ones_simulators_and_plays_as_a_fresh_one():
    """MusicPlayer3D keeps the most state (spouts, keys, the strainer, the script's progress)."""
    options = dict(distribution={"resolutions": (40,), "fixed": {"ball_radius": 0.06}}, script="twinkle")
    first = make_env("MusicPlayer3D", batch_size=1, seed=0, **options)
    ids = [id(sim) for sim in first.pool.sims]
    fresh = rollout(first, seed=3, steps=6)
    rollout(first, seed=4, steps=6)
    first.close()
    second = make_env("MusicPlayer3D", batch_size=1, seed=0, **options)
    assert [id(sim) for sim in second.pool.sims] == ids
    torch.testing.assert_close(rollout(second, seed=3, steps=6), fresh, rtol=0, atol=0)
    second.close()
