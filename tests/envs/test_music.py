"""Music scripts (envs/music.py): validation, the shipped melodies, the target-ball rule, progress and hit rate."""
import math

import pytest
import torch
from tensordict import TensorDict

from torchrl_fluid.envs.music import (
    MELODIES,
    MISSED,
    PENDING,
    RIGHT,
    WRONG,
    MusicPlayer,
    MusicScript,
    default_key_centres,
    key_centres,
    load_melody,
    select_target_ball,
)
from torchrl_fluid.envs.rewards3d import music_reward

KEY_X = torch.tensor([0.1 + 0.2 * k for k in range(7)])  # Do at 0.1 ... Ti at 1.3


def ball_rows(pos, vel=None):
    pos = torch.tensor(pos, dtype=torch.float32)
    rows = torch.zeros(*pos.shape[:-1], 13)
    rows[..., 0:3] = pos
    rows[..., 3] = 1.0
    if vel is not None:
        rows[..., 7:10] = torch.tensor(vel, dtype=torch.float32)
    return rows


# ------------------------------------------------------------------ scripts
def test_script_from_names_and_indices():
    s = MusicScript.from_notes(["Do", "Sol", 6], [0.5, 1.0, 1.5], "x")
    assert s.keys == (0, 4, 6) and s.names == ("Do", "Sol", "Ti") and len(s) == 3


@pytest.mark.parametrize("notes, times, message", [
    (["Do", "Sa"], [0.5, 1.0], r"unknown note 'Sa'; valid notes: \['Do', 'Re', 'Mi', 'Fa', 'Sol', 'La', 'Ti'\]"),
    ([7], [0.5], "unknown note 7"),
    ([], [], "at least one note"),
    (["Do", "Re"], [1.0, 1.0], "strictly increasing"),
    (["Do", "Re"], [1.0, 0.5], "strictly increasing"),
    (["Do"], [-0.1], ">= 0"),
    (["Do"], [float("nan")], "finite"),
    (["Do", "Re"], [0.5], "one target time per note"),
    ("DoRe", [0.5], "not one string"),
])
def test_bad_scripts_raise(notes, times, message):
    with pytest.raises(ValueError, match=message):
        MusicScript.from_notes(notes, times)


def test_shipped_melodies_load_and_fit_one_episode():
    assert set(MELODIES) == {"c_major_scale", "frere_jacques", "ode_to_joy", "twinkle"}
    for name in MELODIES:
        s = load_melody(name)
        assert s.name == name and len(s) >= 7
        s.check_fits(1000 * 0.006)  # every window closes inside the 6 s episode
    assert load_melody("c_major_scale").names == ("Do", "Re", "Mi", "Fa", "Sol", "La", "Ti")
    with pytest.raises(ValueError, match=r"unknown melody 'yesterday'; valid: \['c_major_scale'"):
        load_melody("yesterday")
    with pytest.raises(ValueError, match="past the episode"):
        load_melody("twinkle").check_fits(4.0)


def test_random_script_is_reproducible():
    a = MusicScript.random(5, torch.Generator().manual_seed(3), start=1.0, interval=0.5)
    b = MusicScript.random(5, torch.Generator().manual_seed(3), start=1.0, interval=0.5)
    assert a == b and a.times == (1.0, 1.5, 2.0, 2.5, 3.0) and all(0 <= k < 7 for k in a.keys)


def test_key_centres_of_the_simulator():
    c = default_key_centres(80)
    # walls at 1.5 cells (0.03) and 1.55 in x; 7 keys of pitch 1.52 / 7; keys span the depth 0.03..0.59;
    # bottom 0.12 under the ceiling (0.91), 0.04 thick
    pitch = (1.55 - 0.03) / 7
    assert c.shape == (7, 3)
    assert c[:, 0].tolist() == pytest.approx([0.03 + (k + 0.5) * pitch for k in range(7)], abs=1e-5)
    assert c[:, 1].tolist() == pytest.approx([0.81] * 7, abs=1e-5)
    assert c[:, 2].tolist() == pytest.approx([0.31] * 7, abs=1e-5)
    with pytest.raises(ValueError, match=r"\(K, 6\)"):
        key_centres([[0.0, 1.0]])


# ------------------------------------------------------------------ target ball
def test_target_ball_inside_the_neighbourhood_the_lowest_wins():
    # note at x 0.5: all three within 0.15; ball 2 sits right under it but ball 1 is lowest
    balls = ball_rows([[[0.55, 0.6, 0.3], [0.4, 0.3, 0.3], [0.5, 0.9, 0.3]]])
    mask = torch.ones(1, 3, dtype=torch.bool)
    assert select_target_ball(balls, mask, torch.tensor([0.5])).tolist() == [1]
    mask[0, 1] = False  # ball 1 gone: the lowest of the others
    assert select_target_ball(balls, mask, torch.tensor([0.5])).tolist() == [0]


def test_target_ball_outside_the_neighbourhood_the_nearest_in_x_wins():
    balls = ball_rows([[[0.55, 0.1, 0.3], [0.4, 0.3, 0.3], [0.9, 0.9, 0.3]]])
    mask = torch.ones(1, 3, dtype=torch.bool)
    # note at x 1.2: none within 0.15 (0.65, 0.8, 0.3 away): the nearest, ball 2, although highest
    assert select_target_ball(balls, mask, torch.tensor([[1.2]])).tolist() == [2]
    mask[0, 2] = False
    assert select_target_ball(balls, mask, torch.tensor([[1.2]])).tolist() == [0]
    assert select_target_ball(balls, torch.zeros(1, 3, dtype=torch.bool), torch.tensor([1.2])).tolist() == [-1]


def test_prediction_five_steps_ahead_changes_the_choice():
    # ball 0 at x 0.8 moving +10 m/s: in 5 steps of 0.006 s it is at 1.1, inside the neighbourhood of 1.2
    balls = ball_rows([[[0.8, 0.5, 0.3], [0.4, 0.3, 0.3], [0.9, 0.2, 0.3]]],
                      [[[10.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]])
    mask = torch.ones(1, 3, dtype=torch.bool)
    assert select_target_ball(balls, mask, torch.tensor([1.2])).tolist() == [0]
    assert select_target_ball(balls, mask, torch.tensor([1.2]), lookahead=0.0).tolist() == [2]  # now: ball 2 is nearer


# ------------------------------------------------------------------ progress and hit rate
def step_td(pos, time, hits=()):
    key_hits = torch.zeros(1, 7, 3, dtype=torch.int32)
    key_time = torch.zeros(1, 7, 3)
    for k, n, t in hits:
        key_hits[0, k, n] = 1
        key_time[0, k, n] = t
    return TensorDict({"balls": ball_rows([pos]), "ball_mask": torch.ones(1, 3, dtype=torch.bool),
                       "contacts": torch.zeros(1, 3, 5, dtype=torch.bool), "key_hits": key_hits,
                       "key_hit_time": key_time, "time": torch.tensor([[time]])}, batch_size=[1])


POS = [[0.5, 0.3, 0.3], [0.1, 0.2, 0.3], [1.3, 0.4, 0.3]]  # ball 0 under Mi, ball 1 under Do, ball 2 under Ti


def test_player_follows_a_hand_made_hit_sequence():
    script = MusicScript.from_notes(["Mi", "Do", "Ti"], [1.0, 2.0, 3.0])
    player = MusicPlayer(1, KEY_X, window=0.15)
    player.reset(script, ball_rows([POS]), torch.ones(1, 3, dtype=torch.bool))
    task = player.task()
    assert task["note_key"].tolist() == [[2]] and task["target_ball"].tolist() == [[0]]
    assert task["note_time"].tolist() == [[1.0]] and task["note_x"].item() == pytest.approx(0.5)
    sequence = [
        (0.70, [(2, 0, 0.70)], PENDING),  # early hit of the right key: penalised, the note stays
        (1.05, [(2, 0, 1.02)], RIGHT),    # in the window: played; next note Do, target ball 1
        (2.00, [(0, 0, 1.99)], PENDING),  # ball 0 is not the target: the script does not move
        (2.20, [], MISSED),               # the window of Do closed at 2.15 without a target hit
        (3.10, [(5, 2, 3.05)], WRONG),    # ball 2 plays La instead of Ti inside the window
    ]
    outcomes, targets = [], []
    for time, hits, _ in sequence:
        td = step_td(POS, time, hits)
        td.update(player.task())
        if time == 1.05:  # the reward under the task in force: 35 - 0.6 * 0.02 + r_sep
            r_sep = -0.05 * (math.hypot(0.1 - 0.03, 0.3 - 0.59) + math.hypot(1.3 - 1.55, 0.3 - 0.59))
            assert music_reward(td).item() == pytest.approx(35.0 - 0.012 + r_sep, rel=1e-5)
        outcomes.append(player.step(td).item())
        targets.append(player.task()["target_ball"].item())
    assert outcomes == [s[2] for s in sequence]
    assert targets == [0, 1, 1, 2, -1]
    assert player.finished().tolist() == [True] and player.task()["note_key"].tolist() == [[-1]]
    assert player.hit_rate().tolist() == pytest.approx([1 / 3])


def test_player_partial_reset_and_bad_input():
    player = MusicPlayer(2, KEY_X)
    balls = ball_rows([POS, POS])
    mask = torch.ones(2, 3, dtype=torch.bool)
    player.reset([load_melody("ode_to_joy"), load_melody("c_major_scale")], balls, mask)
    assert player.task()["note_key"].reshape(-1).tolist() == [2, 0]  # Mi, Do
    player.next_index[0] = 3
    player.correct[0] = 2
    player.reset(load_melody("twinkle"), balls[1:], mask[1:], env_ids=[1])  # scene 1 only
    assert player.next_index.tolist() == [3, 0] and player.correct.tolist() == [2, 0]
    assert player.task()["note_key"].reshape(-1).tolist() == [4, 0]  # scene 0's 4th note Sol; twinkle's Do
    with pytest.raises(ValueError, match="one per reset scene"):
        player.reset([load_melody("twinkle")] * 3, balls, mask)
    with pytest.raises(ValueError, match="has 3 keys"):
        MusicPlayer(1, KEY_X[:3]).reset(load_melody("twinkle"), balls[:1], mask[:1])
