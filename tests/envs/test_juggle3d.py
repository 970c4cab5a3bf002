"""Juggle3D over the 3D simulator: TorchRL and gymnasium compliance, seeding, the pure reward (on a
rollout, after relabelling with another instruction and by hand), online instruction changes, bad
input, and the swaps_completed count.

The envs are built once per module at resolution 40 (40x24x16 cells of 4 cm, balls of 6 cm). There
the floor's face is at 0.06 m, so a fallen ball rests with its centre at about 0.12 m: the test env
calls a ball below 0.15 m fallen (the default 0.1 m is for the 80-cell box, whose floor is at 0.03 m).
The main env re-decides the categories every 30 steps, so short rollouts cross a periodic decision."""
import inspect
import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs, step_mdp

import torchrl_fluid
from torchrl_fluid.data import TrajectoryHER
from torchrl_fluid.envs import Juggle3D, make_env
from torchrl_fluid.envs.juggle import count_swaps, other_swaps
from torchrl_fluid.envs.juggle_tasks import swap_targets, target_velocity
from torchrl_fluid.envs.rewards3d import juggle_reward

from .spout_actions import random_spout_actions as _actions

SMALL = dict(distribution={"resolutions": (40,), "fixed": {"ball_radius": 0.06}})
KEEP = 30
FLOOR = 0.2  # at 40 cells a fallen ball rests at 0.13-0.16 m (on the nozzles), above the default 0.1


@pytest.fixture(scope="module")
def env4():
    return make_env("Juggle3D", batch_size=4, seed=0, max_steps=100, keep_steps=KEEP, floor_height=FLOOR, **SMALL)


@pytest.fixture(scope="module")
def gym_env():
    return gym.make("torchrl_fluid/Juggle3D-v0", max_steps=5, **SMALL)


@pytest.fixture(scope="module")
def env1(gym_env):
    """The gymnasium env's one-scene TorchRL env (one simulator build for both)."""
    return gym_env.unwrapped.env


def _run(env, actions, td):
    """Step through ``actions``; the stepped tensordicts (root and "next") of every step."""
    out = []
    for a in actions:
        stepped = env.step(td.set("action", a))
        out.append(stepped.clone())
        td = step_mdp(stepped)
    return out


def _rollout(env, seed, swap, actions):
    env.set_seed(seed)
    env.set_task(swap)
    try:
        td = env.reset()
    finally:
        env.set_task(None)
    return td, _run(env, actions, td)


def test_check_env_specs_b1_and_b4(env1, env4):
    check_env_specs(env1, seed=0)
    check_env_specs(env4, seed=0)
    td = env4.reset()
    assert td["start_target"].shape == (4, 3, 3) and td["swap"].shape == (4, 2) and td["swap"].dtype == torch.int64
    assert td["target_velocity"].shape == (4, 3) and td["swaps_completed"].shape == (4, 1)
    assert "key_hits" not in td.keys()
    # the balls start at rest at their start targets, left to right in Balance3D's region, which has no faces
    assert torch.allclose(td["balls"][..., :3], td["start_target"], atol=1e-6)
    assert bool((td["balls"][..., 7:13] == 0).all()) and bool(td["in_cuboid"].all())
    assert not bool(td["sim_params", "cuboid_enabled"].any())
    assert bool((td["start_target"][..., 1:, 0] > td["start_target"][..., :-1, 0]).all())
    # the instruction: an adjacent pair; its two balls exchange start targets and head for them at 0.5 m/s
    left = td["swap"][:, 0]
    assert torch.equal(td["swap"][:, 1], left + 1) and bool(((left == 0) | (left == 1)).all())
    for b in range(4):
        i = int(left[b])
        assert torch.equal(td["ball_target"][b, i], td["start_target"][b, i + 1])
        assert torch.equal(td["ball_target"][b, i + 1], td["start_target"][b, i])
        assert torch.equal(td["ball_target"][b, 2 - 2 * i], td["start_target"][b, 2 - 2 * i])  # the third stays
        expected = [0.0, 0.0, 0.0]
        expected[i], expected[i + 1] = 0.5, -0.5
        assert td["target_velocity"][b].tolist() == expected
    assert not bool(td["swaps_completed"].any())
    # Table 10's defaults
    params = inspect.signature(Juggle3D.__init__).parameters
    assert params["max_steps"].default == 200 and params["keep_steps"].default == 200
    assert env4.metric_name == "swaps_completed" and env4.task_key == "swap"


def test_gymnasium_check_env_on_the_id(gym_env):
    assert torchrl_fluid.GYM_IDS["Juggle3D"] == "torchrl_fluid/Juggle3D-v0"
    check_env(gym_env.unwrapped, skip_render_check=True)
    obs, info = gym_env.reset(seed=2, options={"task": (2, 1)})
    assert gym_env.observation_space.contains(obs)
    assert obs["swap"].tolist() == [1.0, 2.0] and obs["ball_target"].shape == (3, 3)
    assert obs["target_velocity"].tolist() == [0.0, 0.5, -0.5] and info["swaps_completed"].tolist() == [0]
    steps = 0
    while True:
        obs, reward, terminated, truncated, info = gym_env.step(gym_env.action_space.sample())
        steps += 1
        assert np.isfinite(reward) and obs["swap"].tolist() == [1.0, 2.0]
        if terminated or truncated:
            break
    assert truncated and not terminated and steps == 5
    with pytest.raises(ValueError, match=r"shape \(8,\)"):
        gym_env.step(np.zeros(3, np.float32))


def test_seeded_reset_is_reproducible_whichever_the_instruction(env4):
    action = _actions(1, 4, 0)[0]
    runs = []
    for seed, swap in ((3, None), (3, None), (3, (1, 2)), (4, None)):
        td, (stepped,) = _rollout(env4, seed, swap, [action])
        runs.append((td, stepped["next"]))
    (a, an), (b, bn), (f, fn), (c, _) = runs
    for key in ("start_target", "swap", "ball_target", "balls", "velocity", ("sim_params", "gravity"),
                ("sim_params", "density_ratio")):
        assert torch.equal(a[key], b[key]), key
    for key in ("balls", "velocity", "spouts", "reward"):
        assert torch.equal(an[key], bn[key]), key
    # a fixed instruction leaves the draws of the simulator, the start targets and the physics as they were
    assert torch.equal(f["swap"], torch.tensor([[1, 2]] * 4))
    for key in ("start_target", ("sim_params", "gravity"), "balls"):
        assert torch.equal(f[key], a[key]), key
    assert torch.equal(fn["balls"], an["balls"]) and torch.equal(fn["velocity"], an["velocity"])
    assert not torch.equal(a["start_target"], c["start_target"])
    assert not torch.equal(a["sim_params", "gravity"], c["sim_params", "gravity"])


def test_pure_reward_equals_the_env_reward_also_after_relabelling(env4):
    actions = _actions(KEEP + 6, 4, seed=2, flux=1.0)
    _, run_a = _rollout(env4, 7, (0, 1), actions)
    _, run_b = _rollout(env4, 7, (1, 2), actions)
    decided = False
    for sa, sb in zip(run_a, run_b):
        na, nb = sa["next"], sb["next"]
        assert torch.equal(na["balls"], nb["balls"])  # the physics does not depend on the instruction
        assert torch.equal(juggle_reward(na), na["reward"]) and torch.equal(env4.reward_fn(nb), nb["reward"])
        # A's transitions rewarded under B's instruction: exactly what the env paid in B
        assert torch.equal(env4.reward_fn(na, nb["swap"]), nb["reward"])
        assert torch.equal(env4.reward_fn(na, {"swap": (1, 2)}), nb["reward"])
        task = env4.relabel(na, (2, 1))
        for key in ("swap", "ball_target", "target_velocity"):
            assert torch.equal(task[key], nb[key]), key
        assert not torch.equal(na["reward"], nb["reward"])
        step = int(na["step_count"][0])
        if step == KEEP:  # the periodic decision: made from the balls' positions now, which have moved
            decided = True
            assert torch.equal(na["decision_x"], na["balls"][..., 0])
        expected_x = na["start_target"][..., 0] if step < KEEP else run_a[KEEP - 1]["next", "balls"][..., 0]
        assert torch.equal(na["decision_x"], expected_x)
    moved = run_a[KEEP - 1]["next", "balls"][..., 0] - run_a[0]["balls"][..., 0]
    assert decided and float(moved.abs().max()) > 1e-3

    # the same through TrajectoryHER: each trajectory relabelled with the other pair, kept if its return rises
    trajs_a, trajs_b = torch.stack(run_a, 1), torch.stack(run_b, 1)
    mask = torch.ones(4, len(actions), dtype=torch.bool)
    her = TrajectoryHER(env4.reward_fn, num_relabels=1, task_key="swap", ball_keys=None, task_sampler=other_swaps)
    new = her.relabel(trajs_a, mask)
    ret_a = trajs_a["next", "reward"].sum((1, 2))
    ret_b = trajs_b["next", "reward"].sum((1, 2))
    keep = ret_b > ret_a
    assert new.batch_size[0] == int(keep.sum())
    assert torch.equal(new["next", "reward"], trajs_b["next", "reward"][keep])
    assert torch.equal(new["swap"], trajs_b["swap"][keep])


def test_other_swaps_draws_the_other_adjacent_pair():
    g = torch.Generator().manual_seed(0)
    cand = other_swaps(torch.tensor([[0, 1], [1, 2]]), None, 3, g)
    assert cand.shape == (2, 3, 2) and cand.tolist() == [[[1, 2]] * 3, [[0, 1]] * 3]
    five = other_swaps(torch.tensor([[2, 3]] * 200), None, 1, g, num_balls=5)[:, 0]
    assert torch.equal(five[:, 1], five[:, 0] + 1) and set(five[:, 0].tolist()) == {0, 1, 3}


def test_reward_and_relabel_match_hand_computed_values(env4):
    balls = torch.zeros(1, 3, 13)
    balls[0, :, :3] = torch.tensor([[0.5, 0.5, 0.3], [0.7, 0.4, 0.3], [1.0, 0.6, 0.3]])
    balls[0, 1, 7:10] = torch.tensor([0.2, 0.0, 0.1])
    balls[0, 2, 7:10] = torch.tensor([-0.5, 1.0, 0.0])
    start = torch.tensor([[[0.4, 0.5, 0.3], [0.7, 0.45, 0.3], [1.0, 0.55, 0.3]]])
    contacts = torch.zeros(1, 3, 5, dtype=torch.bool)
    contacts[0, 2, 0] = True  # ball 2 touches a wall
    contacts[0, 0, 2] = True  # a cuboid contact is no scene-boundary hit
    td = TensorDict(balls=balls, ball_mask=torch.ones(1, 3, dtype=torch.bool), contacts=contacts, start_target=start,
                    decision_x=torch.tensor([[0.4, 0.7, 1.0]]), batch_size=[1])
    task = env4.relabel(td, (1, 2))
    # ranks (1, 2): balls 1 and 2 exchange start targets; ball 1 is 0.3 m left of its new one, ball 2 0.3 m right
    assert torch.equal(task["ball_target"], start[:, [0, 2, 1]])
    # decided from decision_x, not from where the balls are now (ball 0, 0.1 m right of its target, stays "still")
    assert task["target_velocity"].tolist() == [[0.0, 0.5, -0.5]]
    r = env4.reward_fn(td, torch.tensor([1, 2]))
    # ball 0: dy 0, v 0 against v* 0: 1.5 + 3
    # ball 1: dy 0.4 - 0.55; horizontal error (0.2 - 0.5, 0.1): 1.5 e^-0.0225 + 3 e^-0.1
    # ball 2: dy 0.6 - 0.45; (-0.5 + 0.5, 0), the vertical speed is free: 1.5 e^-0.0225 + 3, minus 25 for the wall
    expected = 4.5 + 1.5 * math.exp(-0.0225) + 3 * math.exp(-0.1) + 1.5 * math.exp(-0.0225) + 3 - 25
    assert r.shape == (1, 1) and r.item() == pytest.approx(expected, rel=1e-6)
    # the same with the task's entries given directly, and under the other pair: balls 0 and 1 swap
    assert torch.equal(env4.reward_fn(td, {k: task[k] for k in ("ball_target", "target_velocity")}), r)
    other = env4.relabel(td, (0, 1))
    assert other["target_velocity"].tolist() == [[0.5, -0.5, 0.0]]


def test_online_instruction_change_takes_effect_at_that_step(env4):
    actions = _actions(4, 4, seed=3, flux=1.0)
    _, base = _rollout(env4, 9, (0, 1), actions[:2])
    td = base[-1]["next"].clone()
    swap = td["swap"].clone()
    swap[1:3] = torch.tensor([1, 2])  # scenes 1 and 2 get the other pair, 0 and 3 keep theirs
    changed = env4.step(td.set("swap", swap).set("action", actions[2]))["next"]
    after = env4.step(changed.clone().set("action", actions[3]))["next"]
    assert torch.equal(changed["swap"], swap) and torch.equal(after["swap"], swap)
    assert torch.equal(changed["ball_target"], swap_targets(changed["start_target"], swap))
    assert torch.equal(changed["ball_target"][[0, 3]], td["ball_target"][[0, 3]])
    assert not torch.equal(changed["ball_target"][1:3], td["ball_target"][1:3])
    # the changed scenes' categories re-decided from the positions after the step; the others' kept
    decided = target_velocity(changed["balls"], changed["ball_target"])
    assert torch.equal(changed["target_velocity"][1:3], decided[1:3])
    assert torch.equal(changed["target_velocity"][[0, 3]], td["target_velocity"][[0, 3]])
    assert changed["target_velocity"][1].tolist() == [0.0, 0.5, -0.5]
    assert torch.equal(changed["reward"], juggle_reward(changed))
    assert torch.equal(after["target_velocity"], changed["target_velocity"]) and torch.equal(after["reward"],
                                                                                           juggle_reward(after))
    # the step count went on through the change
    assert torch.equal(after["step_count"], td["step_count"] + 2)


def test_bad_actions_raise(env4):
    td = env4.reset()
    for action, message in ((torch.zeros(4, 7), r"shape \(4, 8\)"),
                            (torch.full((4, 8), float("nan")), r"finite; scenes \[0, 1, 2, 3\]"),
                            (torch.zeros(4, 8).index_fill_(0, torch.tensor([2]), float("inf")),
                             r"finite; scenes \[2\]"),
                            (torch.zeros(4, 8, dtype=torch.int64), "floating-point")):
        with pytest.raises(ValueError, match=message):
            env4.step(td.clone().set("action", action))


def test_bad_options_and_swaps_raise_with_the_valid_values(env4):
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['num_bad'\].*'keep_steps'"):
        make_env("Juggle3D", num_bad=4)
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['num_balls'\]"):
        make_env("Juggle3D", num_balls=4)
    with pytest.raises(ValueError, match="keep_steps must be an int >= 1"):
        make_env("Juggle3D", keep_steps=0, **SMALL)
    with pytest.raises(ValueError, match="floor_height must be a finite number"):
        make_env("Juggle3D", floor_height=float("nan"), **SMALL)
    with pytest.raises(ValueError, match="reward must be a JuggleRewardConfig"):
        make_env("Juggle3D", reward=(1.5, 3, 25), **SMALL)
    with pytest.raises(ValueError, match=r"'Juggle3D'.*\(3D\)"):
        make_env("Juggle2D")
    for bad, message in (((0, 2), r"adjacent.*valid: \[\(0, 1\), \(1, 2\)\]"), ((0.5, 1.5), "integer"),
                         ((2, 3), r"lie in \[0, 2\]"), (torch.zeros(4, 3), "exactly two balls"),
                         (torch.tensor([[0, 1]] * 3), r"shape \(2,\) or \(4, 2\)")):
        with pytest.raises(ValueError, match=message):
            env4.set_task(bad)
        bad_td = torch.as_tensor(bad)
        bad_td = bad_td.expand(4, *bad_td.shape) if bad_td.dim() == 1 else bad_td
        if bad_td.shape[0] == 4:  # a reset tensordict holds one instruction per scene
            with pytest.raises(ValueError, match=message):
                env4.reset(TensorDict(swap=bad_td, batch_size=[4]))
    # online: the step is refused before anything moves
    td = env4.reset()
    with pytest.raises(ValueError, match="adjacent"):
        env4.step(td.clone().set("action", torch.zeros(4, 8)).set("swap", torch.tensor([[0, 2]] * 4)))
    nxt = env4.step(td.clone().set("action", torch.zeros(4, 8)))["next"]
    assert torch.equal(nxt["step_count"], torch.ones(4, 1, dtype=torch.int64)) and torch.equal(nxt["swap"], td["swap"])


def test_count_swaps_counts_each_instruction_once_until_a_ball_falls():
    # start targets left to right; ranks (0, 1): slot 0 goes to x 0.7, slot 1 to x 0.4, slot 2 stays at 1.0
    start = torch.tensor([[[0.4, 0.5, 0.3], [0.7, 0.5, 0.3], [1.0, 0.5, 0.3]]]).expand(3, 3, 3)
    mask = torch.ones(3, 3, dtype=torch.bool)

    def balls(*scenes):
        rows = torch.zeros(3, 3, 13)
        rows[..., :3] = torch.tensor(scenes)
        return rows

    at_start = [[0.4, 0.5, 0.3], [0.7, 0.5, 0.3], [1.0, 0.5, 0.3]]
    swapped = [[0.68, 0.52, 0.3], [0.45, 0.5, 0.28], [1.0, 0.2, 0.3]]  # both within 0.1 m of their new targets
    fell = [[0.5, 0.5, 0.3], [0.6, 0.5, 0.3], [1.0, 0.05, 0.3]]  # the third ball below the floor height (0.1 m)
    swap = torch.tensor([[0, 1]] * 3)
    state = (torch.zeros(3, 1, dtype=torch.int64), torch.zeros(3, dtype=torch.bool), torch.ones(3, dtype=torch.bool))
    state = count_swaps(*state, balls(at_start, at_start, at_start), mask, start, swap)
    assert state[0].flatten().tolist() == [0, 0, 0]
    # scene 0 completes the swap, in scene 1 a ball falls, scene 2 is still on the way
    state = count_swaps(*state, balls(swapped, fell, at_start), mask, start, swap)
    assert state[0].flatten().tolist() == [1, 0, 0] and state[2].tolist() == [True, False, True]
    # staying complete counts nothing more; the fallen scene stays out even once its balls are swapped
    state = count_swaps(*state, balls(swapped, swapped, at_start), mask, start, swap)
    assert state[0].flatten().tolist() == [1, 0, 0]
    # a new instruction, ranks (1, 2) (slot 1 to x 1.0, slot 2 to 0.7), not yet counted: scenes 0 and 2 complete it
    back = [[0.4, 0.5, 0.3], [1.0, 0.5, 0.3], [0.7, 0.5, 0.3]]
    count, _, alive = state
    state = count_swaps(count, torch.zeros(3, dtype=torch.bool), alive, balls(back, back, back), mask, start,
                        torch.tensor([[1, 2]] * 3))
    assert state[0].flatten().tolist() == [2, 0, 1] and state[1].tolist() == [True, False, True]
    # a masked slot on the floor is no fallen ball
    empty = mask.clone()
    empty[:, 2] = False
    fresh = (torch.zeros(3, 1, dtype=torch.int64), torch.zeros(3, dtype=torch.bool), torch.ones(3, dtype=torch.bool))
    state = count_swaps(*fresh, balls(fell, swapped, fell), empty, start, swap)
    assert state[2].tolist() == [True, True, True] and state[0].flatten().tolist() == [0, 1, 0]


def test_zero_flux_lets_the_balls_fall_and_no_swap_completes(env4):
    env4.set_seed(11)
    td = env4.reset()
    run = _run(env4, torch.full((90, 4, 8), -1.0), td)
    final = run[-1]["next"]
    assert (final["balls"][..., 1] < FLOOR).any(-1).all()  # every scene has a fallen ball
    assert not any(bool(s["next", "swaps_completed"].any()) for s in run)
    assert torch.equal(env4.episode_metric(final), torch.zeros(4))
    # the categories of the periodic decisions: the swapped balls fell straight down, still far from their targets
    assert torch.equal(final["target_velocity"], td["target_velocity"])
