"""Equations 8 and 9 against values worked out by hand for a few spoon states (no simulator).

Table 9: w_x = 2, w_xdot = 0.25, w_w = 0.25, d0 = 0.2, w_right = 1, w_wrong = 0.4; the spoon's
target is (0.5, 0.6). f(v) = n^2 exp(-|v|^2) with n the counted balls in the spoon.
"""
import math

import pytest
import torch
from tensordict import TensorDict

from torchrl_fluid.envs import SCOOP_REWARD, TARGETED_SCOOP_REWARD, scoop_reward, targeted_scoop_reward


def step_entries(spoon, in_spoon, ball_mask, task):
    """A post-step tensordict of one scene with the entries the rewards read."""
    return TensorDict({
        "spoon": torch.tensor([spoon], dtype=torch.float32),
        "in_spoon": torch.tensor([in_spoon]),
        "ball_mask": torch.tensor([ball_mask]),
        "task": torch.tensor([task], dtype=torch.float32),
    }, batch_size=[1])


def test_the_coefficients_are_table_9s():
    assert (SCOOP_REWARD.w_x, SCOOP_REWARD.w_xdot, SCOOP_REWARD.w_w, SCOOP_REWARD.d0) == (2.0, 0.25, 0.25, 0.2)
    assert (TARGETED_SCOOP_REWARD.w_right, TARGETED_SCOOP_REWARD.w_wrong) == (1.0, 0.4)
    assert SCOOP_REWARD.w_wrong == 0.0 and SCOOP_REWARD.target == (0.5, 0.6)


@pytest.mark.parametrize("spoon, in_spoon, expected", [
    # at the target and at rest, 2 balls in: 2^2 * (2 e^0 + 0.25 e^0 + 0.25 e^0) = 4 * 2.5
    ((0.5, 0.6, 0.0, 0.0, 0.0, 0.0), (True, True, False), 10.0),
    # 0.5 from the target (offset (0.3, -0.4)), outside d0: only the position term, 1 ball: 2 e^-0.25
    ((0.8, 0.2, 0.3, 1.0, 2.0, 3.0), (True, False, False), 2.0 * math.exp(-0.25)),
    # 0.1 from the target, inside d0, moving at (1, 0) and spinning at 2 rad/s, 3 balls in:
    # 9 * (2 e^-0.01 + 0.25 e^-1 + 0.25 e^-4)
    ((0.6, 0.6, 0.0, 1.0, 0.0, 2.0), (True, True, True),
     9.0 * (2.0 * math.exp(-0.01) + 0.25 * math.exp(-1.0) + 0.25 * math.exp(-4.0))),
    # no ball in the spoon pays nothing wherever the spoon is
    ((0.5, 0.6, 0.0, 0.0, 0.0, 0.0), (False, False, False), 0.0),
])
def test_equation_8_matches_hand_computed_values(spoon, in_spoon, expected):
    td = step_entries(spoon, in_spoon, (True, True, True), (1.0, 1.0, 1.0))
    assert scoop_reward(td).item() == pytest.approx(expected, rel=1e-6, abs=1e-7)


def test_equation_8_ignores_empty_slots_flagged_in_the_spoon():
    td = step_entries((0.5, 0.6, 0, 0, 0, 0), (True, True, True), (True, False, False), (1.0, 1.0, 1.0))
    assert scoop_reward(td).item() == pytest.approx(2.5)  # n = 1: 1 * (2 + 0.25 + 0.25)


@pytest.mark.parametrize("in_spoon, task, expected", [
    # one good and two bad balls in, at the target at rest: (1 * 1^2 - 0.4 * 2^2) * 2.5 = -0.6 * 2.5
    ((True, True, True, False), (1.0, 0.0, 0.0, 1.0), -1.5),
    # both good balls in, no bad one: (1 * 2^2) * 2.5
    ((True, False, False, True), (1.0, 0.0, 0.0, 1.0), 10.0),
    # only bad balls outside the spoon: nothing in it counts, so 0 (not a penalty for bad balls outside)
    ((False, False, False, False), (1.0, 0.0, 0.0, 1.0), 0.0),
])
def test_equation_9_matches_hand_computed_values(in_spoon, task, expected):
    td = step_entries((0.5, 0.6, 0, 0, 0, 0), in_spoon, (True, True, True, True), task)
    assert targeted_scoop_reward(td).item() == pytest.approx(expected, rel=1e-6)


def test_equation_9_relabelled_with_another_task_pays_what_the_hand_computation_says():
    td = step_entries((0.5, 0.6, 0, 0, 0, 0), (True, True, False, False), (True, True, True, True),
                      (1.0, 0.0, 0.0, 1.0))
    own = targeted_scoop_reward(td).item()            # 1 good, 1 bad in: (1 - 0.4) * 2.5
    other = targeted_scoop_reward(td, torch.tensor([[1.0, 1.0, 0.0, 0.0]])).item()  # 2 good in: 4 * 2.5
    assert own == pytest.approx(1.5) and other == pytest.approx(10.0)
