"""Balance3D over the 3D simulator: TorchRL and gymnasium compliance, seeding, partial reset, bad
input, the pure reward (on a rollout and by hand), and balls that fall without flux.

Every test runs on two envs built once per module at resolution 40 (40x24x16 cells of 4 cm in the
paper's 1.6 x 0.96 x 0.64 m box; balls of 6 cm, the coarsest grid's 1.5 cells)."""
import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

import torchrl_fluid
from torchrl_fluid.envs import BALANCE_REWARD, Balance3D, SimulatorDistribution3D, balance_reward, make_env
from torchrl_fluid.sim import resample_velocity_3d

from .spout_actions import random_spout_actions as _actions

SMALL = dict(distribution={"resolutions": (40,), "fixed": {"ball_radius": 0.06}})


@pytest.fixture(scope="module")
def env4():
    return make_env("Balance3D", batch_size=4, seed=0, max_steps=80, **SMALL)


@pytest.fixture(scope="module")
def gym_env():
    return gym.make("torchrl_fluid/Balance3D-v0", max_steps=5, **SMALL)


@pytest.fixture(scope="module")
def env1(gym_env):
    """The gymnasium env's one-scene TorchRL env (one simulator build for both)."""
    return gym_env.unwrapped.env


def _run(env, actions, td=None):
    td = env.reset() if td is None else td
    out = []
    for a in actions:
        td = env.step(td.set("action", a))["next"]
        out.append(td.clone())
    return td, out


def test_check_env_specs_b1_and_b4(env1, env4):
    check_env_specs(env1, seed=0)
    check_env_specs(env4, seed=0)
    td = env4.reset()
    assert td["velocity"].shape == (4, 3, 20, 12, 8) and td["balls"].shape == (4, 3, 13)
    assert td["spouts"].shape == (4, 2, 7) and td["contacts"].shape == (4, 3, 5)
    assert "key_hits" not in td.keys()  # no keys in this scene
    # the balls start at rest at their targets, inside the region, with the faces on (training)
    assert torch.allclose(td["balls"][..., :3], td["ball_target"], atol=1e-6)
    assert bool(td["in_cuboid"].all()) and bool(td["sim_params", "cuboid_enabled"].all())
    assert (td["sim_params", "resolution"] == 40).all() and env4.max_steps == 80


def test_gymnasium_check_env_on_the_id(gym_env):
    assert torchrl_fluid.GYM_IDS["Balance3D"] == "torchrl_fluid/Balance3D-v0"
    genv = gym_env
    check_env(genv.unwrapped, skip_render_check=True)
    obs, info = genv.reset(seed=2)
    assert genv.observation_space.contains(obs) and obs["ball_target"].shape == (3, 3)
    assert genv.action_space.shape == (8,) and info["sim_params"]["resolution"] == 40
    steps = 0
    while True:
        obs, reward, terminated, truncated, info = genv.step(genv.action_space.sample())
        steps += 1
        assert np.isfinite(reward)
        if terminated or truncated:
            break
    assert truncated and not terminated and steps == 5 and info["frames_balanced"].shape == (1,)
    with pytest.raises(ValueError, match=r"shape \(8,\)"):
        genv.step(np.zeros(3, np.float32))


def test_seeded_reset_is_reproducible(env4):
    firsts = []
    for seed in (3, 3, 4):
        env4.set_seed(seed)
        td = env4.reset()
        nxt = env4.step(td.clone().set("action", _actions(1, 4, 0)[0]))["next"]
        firsts.append((td, nxt))
    (a, an), (b, bn), (c, _) = firsts
    for key in ("ball_target", "balls", "velocity", "spouts", ("sim_params", "gravity"), ("sim_params", "jet_speed"),
                ("sim_params", "density_ratio")):
        assert torch.equal(a[key], b[key]), key
    for key in ("balls", "velocity", "spouts", "reward"):
        assert torch.equal(an[key], bn[key]), key
    assert not torch.equal(a["ball_target"], c["ball_target"])
    assert not torch.equal(a["sim_params", "gravity"], c["sim_params", "gravity"])


def test_partial_reset_changes_only_the_flagged_scenes(env4):
    actions = _actions(4, 4, seed=1, flux=0.5)

    def run(partial):
        env4.set_seed(5)
        td, _ = _run(env4, actions[:3])
        before = td.clone()
        if partial:
            # as a collector does: the last step's data, only "_reset" passed to the env (the task is redrawn)
            flags = torch.tensor([[False], [True], [False], [False]])
            td = env4.reset(td.clone().set("_reset", flags), select_reset_only=True)
        after = td.clone()
        return before, after, env4.step(td.set("action", actions[3]))["next"]

    _, _, reference = run(False)
    before, after, nxt = run(True)
    keep = torch.tensor([0, 2, 3])
    for key in ("balls", "spouts", "velocity", "ball_target", "step_count", "frames_balanced", ("sim_params", "gravity")):
        assert torch.equal(after[key][keep], before[key][keep]), key
    assert int(after["step_count"][1]) == 0 and int(before["step_count"][1]) == 3
    assert int(after["frames_balanced"][1]) == 0 and float(after["time"][1]) == 0.0
    assert not torch.equal(after["ball_target"][1], before["ball_target"][1])
    assert torch.allclose(after["balls"][1, :, :3], after["ball_target"][1], atol=1e-6)
    for key in ("balls", "spouts", "velocity", "reward"):
        assert torch.equal(nxt[key][keep], reference[key][keep]), key


def test_bad_actions_raise_and_out_of_range_actions_are_clipped(env4):
    td = env4.reset()
    for action, message in ((torch.zeros(4, 7), r"shape \(4, 8\)"), (torch.zeros(4, 8, dtype=torch.int64), "floating-point"),
                            (torch.full((4, 8), float("nan")), r"finite; scenes \[0, 1, 2, 3\]")):
        with pytest.raises(ValueError, match=message):
            env4.step(td.clone().set("action", action))
    with pytest.raises(ValueError, match="torch.Tensor"):
        env4._command(np.zeros((4, 8)))
    a = torch.tensor([[2.0, -3.0, 0.0, 5.0] * 2] * 4)
    command = env4._command(a)
    assert command.shape == (4, 2, 4)
    assert torch.allclose(command[0, 0], torch.tensor([1500.0, -1000.0, 0.0, 1.0]))  # Table 10 bounds; flux 1
    assert torch.equal(env4._command(a.reshape(4, 2, 4)), command)  # (B, 2, 4) is the same action
    assert torch.allclose(env4._command(torch.full((4, 8), -1.0))[..., 3], torch.zeros(4, 2))  # flux 0


def test_bad_options_resolutions_and_tasks_raise_with_the_valid_values(env4):
    with pytest.raises(ValueError, match=r"divisible by 5.*train \(80, 100, 120\), test \(320, 400\)"):
        make_env("Balance3D", distribution={"resolutions": (42,)})
    with pytest.raises(ValueError, match=r"ints in \[20, 400\]"):
        SimulatorDistribution3D(resolutions=(500,))
    with pytest.raises(ValueError, match=r"within the valid range \[0.5, 12.0\]"):
        SimulatorDistribution3D(ranges={"jet_speed": (0.1, 5.0)})
    with pytest.raises(ValueError, match="unknown range 'softness'"):
        SimulatorDistribution3D(ranges={"softness": (1.0, 2.0)})
    with pytest.raises(ValueError, match="exceeds the simulator's max_gravity=20.0"):
        make_env("Balance3D", distribution={"resolutions": (40,), "ranges": {"gravity": (10.0, 30.0)}})
    with pytest.raises(ValueError, match="obs_grid must be three ints"):
        make_env("Balance3D", obs_grid=(20, 12), **SMALL)
    with pytest.raises(ValueError, match="cuboid must have x0 < x1.*inside the walls"):
        make_env("Balance3D", cuboid=(0.2, 0.3, 0.1, 2.0, 0.7, 0.5), **SMALL)
    with pytest.raises(ValueError, match="cuboid_enabled must be True"):
        make_env("Balance3D", cuboid_enabled="no", **SMALL)
    with pytest.raises(ValueError, match=r"valid keys: \[.*'cuboid_enabled'.*\]"):
        make_env("Balance3D", num_bad=4)
    with pytest.raises(ValueError, match=r"'Balance3D'.*\(3D\)"):
        make_env("Balance2D")
    with pytest.raises(ValueError, match=r"ball_target must have shape \(3, 3\) or \(4, 3, 3\)"):
        env4.set_task(torch.zeros(2, 3))
    with pytest.raises(ValueError, match="inside the cuboid region"):
        env4.set_task(torch.zeros(3, 3))


def test_a_fixed_task_places_the_balls_at_their_targets(env4):
    target = env4.cuboid[:3] + (env4.cuboid[3:] - env4.cuboid[:3]) * torch.tensor([[0.3, 0.5, 0.5], [0.5, 0.6, 0.4], [0.7, 0.5, 0.6]])
    env4.set_task(target)
    try:
        td = env4.reset()
    finally:
        env4.set_task(None)
    assert torch.allclose(td["ball_target"], target.expand(4, 3, 3)) and torch.allclose(td["balls"][..., :3], td["ball_target"], atol=1e-6)


def test_pure_reward_equals_the_env_reward_on_a_rollout(env4):
    env4.set_seed(7)
    _, rollout = _run(env4, _actions(6, 4, seed=2, flux=1.0))
    other = rollout[0]["ball_target"] + torch.tensor([0.1, 0.0, -0.05])
    for td in rollout:
        assert torch.equal(balance_reward(td), td["reward"])
        shifted = balance_reward(td, other)
        assert shifted.shape == (4, 1) and not torch.equal(shifted, td["reward"])
    # the jets reached the balls: some moved off their targets and gained speed
    assert float(rollout[-1]["balls"][..., 7:10].norm(dim=-1).max()) > 0.1


def test_reward_matches_a_hand_computed_value():
    balls = torch.zeros(2, 3, 13)
    balls[0, 0, :3] = torch.tensor([0.5, 0.5, 0.3])
    balls[0, 1, :3] = torch.tensor([0.8, 0.6, 0.3])
    balls[0, 1, 7:10] = torch.tensor([1.0, 0.0, 0.0])
    balls[0, 2, :3] = torch.tensor([1.0, 0.5, 0.3])
    balls[0, 2, 7:10] = torch.tensor([0.0, -2.0, 0.0])
    target = torch.tensor([[0.5, 0.5, 0.3], [0.8, 0.5, 0.3], [1.1, 0.5, 0.1]]).expand(2, 3, 3).clone()
    contacts = torch.zeros(2, 3, 5, dtype=torch.bool)
    contacts[0, 2, 2] = True  # ball 2 hits a cuboid face
    contacts[0, 0, 0] = True  # a wall contact is no boundary hit
    contacts[1, 1, 2] = True  # a masked slot's hit counts for nothing
    mask = torch.tensor([[True, True, True], [True, False, False]])
    td = TensorDict(balls=balls, ball_target=target, ball_mask=mask, contacts=contacts, batch_size=[2])
    r = balance_reward(td)
    # scene 0: ball 0 on target at rest: 2.5 + 1.5; ball 1 0.1 m off at 1 m/s: 2.5 e^-0.01 + 1.5 e^-1;
    # ball 2 (0.1, 0, 0.2) off at 2 m/s: 2.5 e^-0.05 + 1.5 e^-4, minus 25 for its hit
    expected0 = 4.0 + 2.5 * math.exp(-0.01) + 1.5 * math.exp(-1) + 2.5 * math.exp(-0.05) + 1.5 * math.exp(-4) - 25.0
    # scene 1: only ball 0 counts, at (0, 0, 0) against its target (0.5, 0.5, 0.3): |d|^2 = 0.59, at rest
    expected1 = 2.5 * math.exp(-0.59) + 1.5
    assert r.shape == (2, 1) and r.dtype == torch.float32
    assert r[:, 0].tolist() == pytest.approx([expected0, expected1], rel=1e-6)
    assert BALANCE_REWARD.w_x == 2.5 and BALANCE_REWARD.w_v == 1.5 and BALANCE_REWARD.w_hit == 25.0


@pytest.mark.parametrize("faces", [True, False])
def test_zero_flux_lets_the_balls_fall_and_ends_the_balance(env4, faces):
    env4.set_cuboid_enabled(faces)
    try:
        env4.set_seed(11)
        td = env4.reset()
        start_y = td["balls"][..., 1].clone()
        _, rollout = _run(env4, torch.full((80, 4, 8), -1.0), td=td)
    finally:
        env4.set_cuboid_enabled(True)
    final = rollout[-1]
    frames = final["frames_balanced"].flatten()
    # a free fall from the middle of the region to its floor takes 0.17-0.26 s (42-64 steps) at g 6-14
    assert ((frames >= 30) & (frames < 75)).all(), frames
    # the count stops at the first step that ends with a ball outside the region or on its faces
    ok = torch.stack([(t["in_cuboid"] & ~t["contacts"][..., 2]).all(-1) for t in rollout])
    first_fail = (~ok).float().argmax(0)
    assert torch.equal(frames, first_fail.long()) and torch.equal(Balance3D.episode_metric(env4, final), frames.float())
    assert (final["balls"][..., 1] < start_y).all()
    if faces:  # bounced by the region's floor: still in it, and penalised in the reward at the hit
        hit_rewards = torch.stack([t["reward"][:, 0] for t in rollout])[first_fail, torch.arange(4)]
        assert (hit_rewards < 0).all() and bool(final["in_cuboid"].all())
    else:  # nothing stops them: below the region, with no hit penalty
        assert not bool(final["in_cuboid"].any()) and not any(bool(t["contacts"][..., 2].any()) for t in rollout)


def test_velocity_is_resampled_to_one_grid_whatever_the_resolution():
    for shape in ((40, 24, 16), (80, 48, 32), (100, 60, 40), (120, 72, 48), (400, 240, 160)):
        field = torch.full((1, 3, *shape), 2.0) if shape[0] <= 120 else torch.full((1, 1, *shape), 2.0)
        out = resample_velocity_3d(field)
        assert out.shape[-3:] == (20, 12, 8) and torch.allclose(out, torch.full_like(out, 2.0))
    ramp = torch.arange(80.0).reshape(1, 1, 80, 1, 1).expand(1, 1, 80, 48, 32)
    out = resample_velocity_3d(ramp)
    assert torch.allclose(out[0, 0, :, 0, 0], torch.arange(20.0) * 4 + 1.5)  # each cell averages 4 columns
    with pytest.raises(ValueError, match=r"\(B, C, X, Y, Z\)"):
        resample_velocity_3d(torch.zeros(1, 3, 8, 8))
