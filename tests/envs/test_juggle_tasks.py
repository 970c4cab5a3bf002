"""The juggling task (envs/juggle_tasks.py): instructions, targets after a swap, categories, completion."""
import pytest
import torch

from torchrl_fluid.envs.juggle_tasks import (
    ball_ranks,
    check_swap,
    swap_slots,
    swap_targets,
    swaps_completed,
    target_velocity,
    update_target_velocity,
)

# slots out of left-to-right order: slot 1 is leftmost (x 0.4), then slot 2 (0.7), then slot 0 (1.0)
START = torch.tensor([[[1.0, 0.5, 0.3], [0.4, 0.5, 0.3], [0.7, 0.5, 0.3]]])


def balls_at(pos):
    rows = torch.zeros(1, 3, 13)
    rows[..., 0:3] = torch.tensor(pos)
    rows[..., 3] = 1.0
    return rows


def test_ranks_and_swap_targets_follow_left_to_right_order():
    assert ball_ranks(START).tolist() == [[1, 2, 0]]
    # ranks (0, 1): the leftmost two, slots 1 and 2, exchange targets; slot 0 keeps its own
    assert swap_slots(START, (0, 1)).tolist() == [[1, 2]]
    t = swap_targets(START, (1, 0))
    assert t[0, 1].tolist() == pytest.approx([0.7, 0.5, 0.3])
    assert t[0, 2].tolist() == pytest.approx([0.4, 0.5, 0.3])
    assert t[0, 0].tolist() == pytest.approx([1.0, 0.5, 0.3])
    # batched: a different instruction per scene
    two = START.expand(2, 3, 3)
    t2 = swap_targets(two, torch.tensor([[0, 1], [1, 2]]))
    assert t2[1, 0].tolist() == pytest.approx([0.7, 0.5, 0.3]) and t2[1, 2].tolist() == pytest.approx([1.0, 0.5, 0.3])
    assert t2[1, 1].tolist() == pytest.approx([0.4, 0.5, 0.3])


@pytest.mark.parametrize("swap, message", [
    ((0,), "exactly two balls"),
    ((0, 1, 2), "exactly two balls"),
    ((0, 2), "adjacent"),
    ((1, 1), "adjacent"),
    ((2, 3), r"lie in \[0, 2\]"),
    ((-1, 0), r"lie in \[0, 2\]"),
    ((0.5, 1.5), "integer"),
])
def test_bad_swap_instructions_raise(swap, message):
    with pytest.raises(ValueError, match=message):
        check_swap(swap, 3)


def test_check_swap_orders_and_broadcasts():
    assert check_swap((2, 1), 3).tolist() == [[1, 2]]
    assert check_swap(torch.tensor([1.0, 0.0]), 3, batch_size=2).tolist() == [[0, 1], [0, 1]]
    with pytest.raises(ValueError, match=r"shape \(2,\) or \(3, 2\)"):
        check_swap(torch.tensor([[0, 1], [1, 2]]), 3, batch_size=3)


def test_target_velocity_categories_with_tolerance():
    targets = torch.tensor([[[0.5, 0.5, 0.3]] * 4])
    x = torch.tensor([[[0.2], [0.8], [0.48], [0.54]]])  # 0.3 left, 0.3 right, 0.02 left and 0.04 right
    assert target_velocity(x, targets).tolist() == [[0.5, -0.5, 0.0, 0.0]]
    assert target_velocity(x, targets, tolerance=0.01).tolist() == [[0.5, -0.5, 0.5, -0.5]]
    with pytest.raises(ValueError, match="tolerance"):
        target_velocity(x, targets, tolerance=-1.0)


def test_categories_are_redecided_only_every_keep_steps():
    targets = swap_targets(START.expand(3, 3, 3), (0, 1))
    # every scene's balls at their start targets: slot 1 must move right, slot 2 left, slot 0 stays
    positions = START.expand(3, 3, 3)
    current = torch.full((3, 3), 9.0)  # stale values, to see which scenes decide
    steps = torch.tensor([[0], [5], [200]])
    v = update_target_velocity(current, steps, positions, targets, keep_steps=200)
    assert v[0].tolist() == [0.0, 0.5, -0.5] and v[2].tolist() == [0.0, 0.5, -0.5]
    assert v[1].tolist() == [9.0, 9.0, 9.0]
    with pytest.raises(ValueError, match="keep_steps"):
        update_target_velocity(current, steps, positions, targets, keep_steps=0)


def test_swaps_completed():
    mask = torch.ones(1, 3, dtype=torch.bool)
    # swap ranks (0, 1): slot 1 goes to x 0.7, slot 2 to x 0.4
    done = balls_at([[1.0, 0.5, 0.3], [0.75, 0.5, 0.3], [0.4, 0.45, 0.3]])
    assert swaps_completed(done, mask, START, (0, 1)).tolist() == [True]
    # slot 2 still 0.15 m from its new target (> 0.1)
    half = balls_at([[1.0, 0.5, 0.3], [0.7, 0.5, 0.3], [0.55, 0.5, 0.3]])
    assert swaps_completed(half, mask, START, (0, 1)).tolist() == [False]
    assert swaps_completed(half, mask, START, (0, 1), tolerance=0.2).tolist() == [True]
    # the third ball has fallen to the floor
    fallen = balls_at([[1.0, 0.05, 0.3], [0.7, 0.5, 0.3], [0.4, 0.5, 0.3]])
    assert swaps_completed(fallen, mask, START, (0, 1)).tolist() == [False]
    # before the swap the balls are at their start targets: not complete
    assert swaps_completed(balls_at(START[0].tolist()), mask, START, (0, 1)).tolist() == [False]
