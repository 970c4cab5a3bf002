"""Equations 10-12 (envs/rewards3d.py) against values computed by hand, relabelling, masks, bad input."""
import math

import pytest
import torch
from tensordict import TensorDict

from torchrl_fluid.envs.rewards3d import (
    BALANCE_REWARD,
    JuggleRewardConfig,
    MusicRewardConfig,
    balance_reward,
    juggle_reward,
    music_reward,
    separation_targets,
)

WALL, BALL, CUBOID, STRAINER, KEY = range(5)


def ball_rows(pos, vel):
    """(B, N, 13) rows from (B, N, 3) positions and velocities (identity orientation, no spin)."""
    pos, vel = torch.tensor(pos, dtype=torch.float32), torch.tensor(vel, dtype=torch.float32)
    rows = torch.zeros(*pos.shape[:-1], 13)
    rows[..., 0:3] = pos
    rows[..., 3] = 1.0
    rows[..., 7:10] = vel
    return rows


def step_td(balls, mask, contacts=None, **extra):
    B, N = balls.shape[:2]
    c = torch.zeros(B, N, 5, dtype=torch.bool) if contacts is None else contacts
    return TensorDict({"balls": balls, "ball_mask": torch.tensor(mask), "contacts": c, **extra}, batch_size=[B])


# ------------------------------------------------------------------ equation 10
def balance_state():
    targets = torch.tensor([[[0.4, 0.5, 0.3], [0.8, 0.5, 0.3], [1.2, 0.5, 0.3]]])
    balls = ball_rows([[[0.4, 0.5, 0.3], [1.8, 0.5, 0.3], [5.0, 5.0, 5.0]]],
                      [[[0.0, 0.0, 0.0], [0.0, 2.0, 0.0], [9.0, 9.0, 9.0]]])
    contacts = torch.zeros(1, 3, 5, dtype=torch.bool)
    contacts[0, 2, CUBOID] = True  # the masked slot "hits": must not count
    return step_td(balls, [[True, True, False]], contacts, ball_target=targets)


def test_balance_reward_by_hand():
    td = balance_state()
    # ball 0 at its target, at rest: w_x + w_v = 2.5 + 1.5
    # ball 1 1 m off in x, speed 2: 2.5 e^-1 + 1.5 e^-4; ball 2 masked: 0
    expected = 2.5 + 1.5 + 2.5 * math.exp(-1.0) + 1.5 * math.exp(-4.0)
    r = balance_reward(td)
    assert r.shape == (1, 1) and r.dtype == torch.float32
    assert r.item() == pytest.approx(expected, rel=1e-6)


def test_balance_reward_hit_penalty_counts_cuboid_faces_only():
    td = balance_state()
    base = balance_reward(td).item()
    td["contacts"][0, 1, WALL] = True  # a box wall is not the cuboid's boundary
    assert balance_reward(td).item() == pytest.approx(base, rel=1e-6)
    td["contacts"][0, 1, CUBOID] = True  # ball 1 hits the cuboid: - w_hit
    assert balance_reward(td).item() == pytest.approx(base - 25.0, rel=1e-6)
    td["contacts"][0, 2, CUBOID] = True  # masked: still nothing
    td["ball_mask"][0, 2] = False
    assert balance_reward(td).item() == pytest.approx(base - 25.0, rel=1e-6)


def test_balance_reward_relabelled_task():
    td = balance_state()
    other = td["ball_target"].clone()
    other[0, 0] = torch.tensor([0.4, 1.0, 0.3])  # ball 0 now 0.5 under its target
    other[0, 1] = torch.tensor([1.8, 0.5, 0.3])  # ball 1 now at its target
    expected = 2.5 * math.exp(-0.25) + 1.5 + 2.5 + 1.5 * math.exp(-4.0)
    assert balance_reward(td, other).item() == pytest.approx(expected, rel=1e-6)
    assert balance_reward(td).item() != pytest.approx(expected, rel=1e-3)  # the td's own task is untouched


def test_balance_reward_is_batched_and_rejects_bad_tasks():
    td = balance_state()
    two = torch.cat([td, td], 0)
    two["ball_mask"][1] = False
    r = balance_reward(two)
    assert r.shape == (2, 1) and r[1].item() == 0.0 and r[0].item() == pytest.approx(balance_reward(td).item())
    with pytest.raises(ValueError, match=r"ball_target must have shape \(1, 3, 3\)"):
        balance_reward(td, torch.zeros(1, 3, 2))
    with pytest.raises(ValueError, match="hit_kinds"):
        type(BALANCE_REWARD)(hit_kinds=("floor",))


# ------------------------------------------------------------------ equation 11
def juggle_state():
    targets = torch.tensor([[[0.4, 0.5, 0.3], [0.8, 0.5, 0.3], [1.2, 0.5, 0.3]]])
    # ball 0: x, z far from target but at its height, moving at its target velocity +0.5
    # ball 1: 0.5 m below its target, vx 0 against target -0.5, vz 1
    balls = ball_rows([[[0.9, 0.5, 0.1], [0.8, 0.0, 0.3], [1.2, 0.5, 0.3]]],
                      [[[0.5, 7.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]])
    v_target = torch.tensor([[0.5, -0.5, 0.0]])
    contacts = torch.zeros(1, 3, 5, dtype=torch.bool)
    contacts[0, 1, WALL] = True
    return step_td(balls, [[True, True, False]], contacts, ball_target=targets, target_velocity=v_target)


def test_juggle_reward_by_hand_xz_plane():
    td = juggle_state()
    # ball 0: w_x e^0 + w_v e^0 = 1.5 + 3 (the vertical velocity 7 and the x-z offsets do not count)
    # ball 1: 1.5 e^-(0.5^2) + 3 e^-((0 + 0.5)^2 + 1^2) - 25; ball 2 masked
    expected = 1.5 + 3.0 + 1.5 * math.exp(-0.25) + 3.0 * math.exp(-1.25) - 25.0
    r = juggle_reward(td)
    assert r.shape == (1, 1) and r.dtype == torch.float32
    assert r.item() == pytest.approx(expected, rel=1e-6)


def test_juggle_reward_x_only_reading():
    td = juggle_state()
    # ball 1's vz no longer counts: 3 e^-(0.5^2)
    expected = 1.5 + 3.0 + 1.5 * math.exp(-0.25) + 3.0 * math.exp(-0.25) - 25.0
    r = juggle_reward(td, config=JuggleRewardConfig(horizontal_axes=(0,)))
    assert r.item() == pytest.approx(expected, rel=1e-6)
    with pytest.raises(ValueError, match="horizontal_axes"):
        JuggleRewardConfig(horizontal_axes=(1,))


def test_juggle_reward_relabelled_task_and_penalty():
    td = juggle_state()
    # another task: ball 1's target velocity 0 and its target 0.5 lower
    other_v = torch.tensor([[0.5, 0.0, 0.0]])
    other_x = td["ball_target"].clone()
    other_x[0, 1, 1] = 0.0
    expected = 1.5 + 3.0 + 1.5 + 3.0 * math.exp(-1.0) - 25.0
    r = juggle_reward(td, {"ball_target": other_x, "target_velocity": other_v})
    assert r.item() == pytest.approx(expected, rel=1e-6)
    # only the velocity relabelled: the position term keeps the td's target
    expected_v = 1.5 + 3.0 + 1.5 * math.exp(-0.25) + 3.0 * math.exp(-1.0) - 25.0
    assert juggle_reward(td, {"target_velocity": other_v}).item() == pytest.approx(expected_v, rel=1e-6)
    td["contacts"][0, 1, WALL] = False  # no wall hit: +25
    assert juggle_reward(td).item() == pytest.approx(1.5 + 3.0 + 1.5 * math.exp(-0.25) + 3.0 * math.exp(-1.25), rel=1e-6)
    with pytest.raises(ValueError, match="target_velocity must have shape"):
        juggle_reward(td, {"target_velocity": torch.zeros(1, 2)})


# ------------------------------------------------------------------ equation 12
def music_td(pos, mask, hits=(), note_key=2, note_time=1.0, note_x=0.5, target_ball=0):
    """One scene, 3 balls, 7 keys; ``hits`` = [(key, ball, time)]."""
    balls = ball_rows([pos], [[[0.0, 0.0, 0.0]] * 3])
    key_hits = torch.zeros(1, 7, 3, dtype=torch.int32)
    key_time = torch.zeros(1, 7, 3)
    for k, n, t in hits:
        key_hits[0, k, n] = 1
        key_time[0, k, n] = t
    return step_td(balls, [mask], key_hits=key_hits, key_hit_time=key_time,
                   note_key=torch.tensor([[note_key]]), note_time=torch.tensor([[note_time]]),
                   note_x=torch.tensor([[note_x]]), target_ball=torch.tensor([[target_ball]]))


ALONE = [[0.5, 0.7, 0.3], [0.2, 0.3, 0.1], [1.0, 0.3, 0.5]]  # balls 1 and 2 masked below: r_sep = 0


def test_music_reward_right_hit_in_window():
    td = music_td(ALONE, [True, False, False], hits=[(2, 0, 1.05)])
    # r_hit = w_right - w_t |1.05 - 1.0| = 35 - 0.6 * 0.05
    assert music_reward(td).item() == pytest.approx(35.0 - 0.03, rel=1e-5)


def test_music_reward_wrong_hit_in_window_scaled_by_x_distance():
    pos = [[0.7, 0.7, 0.3], [0.2, 0.3, 0.1], [1.0, 0.3, 0.5]]
    td = music_td(pos, [True, False, False], hits=[(3, 0, 0.95)])
    # r_hit = - w_wrong |0.7 - 0.5| - w_t |0.95 - 1.0| = -15 * 0.2 - 0.6 * 0.05
    assert music_reward(td).item() == pytest.approx(-3.0 - 0.03, rel=1e-5)


def test_music_reward_hit_outside_window_is_w_over():
    for t in (1.3, 0.8):  # late and early, 0.3 and 0.2 > dt = 0.15 from t* = 1.0
        td = music_td(ALONE, [True, False, False], hits=[(2, 0, t)])
        assert music_reward(td).item() == pytest.approx(-10.0)
    # a wider window makes the late hit a right hit: 35 - 0.6 * 0.3
    td = music_td(ALONE, [True, False, False], hits=[(2, 0, 1.3)])
    assert music_reward(td, config=MusicRewardConfig(window=0.5)).item() == pytest.approx(35.0 - 0.18, rel=1e-5)


def test_music_reward_separation_term_by_hand():
    td = music_td(ALONE, [True, True, True])
    # target ball 0 at x 0.5, z 0.3. Ball 1 (0.2, 0.1) is left and in front: x* = 0.03, z* = 0.03;
    # ball 2 (1.0, 0.5) right and behind: x* = 1.55, z* = 0.59. No hit: r = r_sep.
    d1 = math.hypot(0.2 - 0.03, 0.1 - 0.03)
    d2 = math.hypot(1.0 - 1.55, 0.5 - 0.59)
    assert music_reward(td).item() == pytest.approx(-0.05 * (d1 + d2), rel=1e-5)
    sep = separation_targets(td["balls"], td["target_ball"])
    assert sep[0, 1].tolist() == pytest.approx([0.03, 0.3, 0.03])
    assert sep[0, 2].tolist() == pytest.approx([1.55, 0.3, 0.59])


def test_music_reward_relabelled_target_ball_and_other_balls_hits():
    # ball 1 hits the right key in the window, but ball 0 is the target: only r_sep pays
    td = music_td(ALONE, [True, True, False], hits=[(2, 1, 1.0)])
    d1 = math.hypot(0.2 - 0.03, 0.1 - 0.03)
    assert music_reward(td).item() == pytest.approx(-0.05 * d1, rel=1e-5)
    # relabelled with ball 1 as the target: r_hit = 35 - 0; ball 0 (0.5, 0.3) is right of / behind
    # ball 1 (0.2, 0.1): x* = 1.55, z* = 0.59
    d0 = math.hypot(0.5 - 1.55, 0.3 - 0.59)
    r = music_reward(td, {"target_ball": torch.tensor([[1]])})
    assert r.item() == pytest.approx(35.0 - 0.05 * d0, rel=1e-5)
    # and with another note (key 4) the same hit is wrong: -15 |0.2 - 0.9| - 0
    r = music_reward(td, {"target_ball": torch.tensor([[1]]), "note_key": torch.tensor([[4]]), "note_x": torch.tensor([[0.9]])})
    assert r.item() == pytest.approx(-15.0 * 0.7 - 0.05 * d0, rel=1e-5)


def test_music_reward_no_note_and_bad_input():
    td = music_td(ALONE, [True, True, True], hits=[(2, 0, 1.0)], note_key=-1, target_ball=-1)
    assert music_reward(td).item() == 0.0
    with pytest.raises(ValueError, match=r"note_key must lie in \[-1, 6\]"):
        music_reward(td, {"note_key": torch.tensor([[7]]), "target_ball": torch.tensor([[0]])})
    with pytest.raises(KeyError, match="note_time"):
        music_reward(td.exclude("note_time"))
    with pytest.raises(ValueError, match="window"):
        MusicRewardConfig(window=0.0)
