"""The scripted scoop's choice of target and dip side (pure torch: no simulator needed)."""
import pytest
import torch

from torchrl_fluid.sim.scene2d.scripted import APPROACH, ScriptedScoop

WATER, FLOOR, R = 0.31, 0.012, 0.03
SHAPE = torch.tensor([[0.2, 0.08, 0.0, 0.15, 0.025]])


def _balls(xs_ys):
    """(1, N, 6) ball rows at rest from (x, y) pairs."""
    rows = torch.zeros(1, len(xs_ys), 6)
    rows[0, :, :2] = torch.tensor(xs_ys)
    return rows


def _first_command(ctrl, balls, spoon_x=0.3):
    N = balls.shape[1]
    spoon = torch.tensor([[spoon_x, 0.45, 0.0, 0.0, 0.0, 0.0]])
    return ctrl(balls, torch.ones(1, N, dtype=torch.bool), torch.full((1, N), R), spoon, SHAPE)


def test_a_floating_pair_is_chosen_before_a_nearer_single_ball_and_sunk_balls_last():
    # a sunk ball right under the spoon, a single floating ball near it, a floating pair further off
    balls = _balls([(0.30, FLOOR + R), (0.36, WATER - 0.01), (0.62, WATER - 0.01), (0.70, WATER - 0.01)])
    ctrl = ScriptedScoop(1, WATER, FLOOR, prefer_pairs=True)
    _first_command(ctrl, balls)
    assert {int(ctrl.target), int(ctrl.partner)} == {2, 3}
    assert int(ctrl.phase) == APPROACH
    # without the pair preference (the default) the nearest floating ball wins; no partner is in reach
    single = ScriptedScoop(1, WATER, FLOOR)
    _first_command(single, balls)
    assert int(single.target) == 1 and int(single.partner) == -1


def test_a_pair_too_wide_for_the_bowl_is_not_paired():
    # 0.15 apart: two balls of radius 0.03 do not both fit a 0.2-wide bowl
    balls = _balls([(0.36, WATER - 0.01), (0.62, WATER - 0.01), (0.77, WATER - 0.01)])
    ctrl = ScriptedScoop(1, WATER, FLOOR, prefer_pairs=True)
    _first_command(ctrl, balls)
    assert int(ctrl.target) == 0 and int(ctrl.partner) == -1


def test_the_dip_avoids_the_side_where_another_floating_ball_sits():
    # target at 0.5 with a floating neighbour 0.2 to its right (too far to pair): dip on the left
    balls = _balls([(0.5, WATER - 0.01), (0.7, WATER - 0.01)])
    ctrl = ScriptedScoop(1, WATER, FLOOR, pair_span=0.0)
    cmd = _first_command(ctrl, balls, spoon_x=0.5)
    assert int(ctrl.target) == 0 and float(ctrl.side) == -1.0
    assert float(cmd[0, 0]) < 0.0, "the spoon should head left, toward the clear side"


def test_choice_rank_keeps_the_nearest_ball_for_non_positive_choices_and_bins_the_rest():
    ctrl = ScriptedScoop(7, WATER, FLOOR, choice_bins=4)
    choice = torch.tensor([-1.0, 0.0, 0.1, 0.3, 0.6, 0.9, 1.0])
    assert ctrl.choice_rank(choice).tolist() == [0, 0, 0, 1, 2, 3, 3]
    with pytest.raises(ValueError, match="choice_bins"):
        ScriptedScoop(1, WATER, FLOOR, choice_bins=0)


def _retarget_once(ctrl, balls, rank, spoon_x=0.3):
    """Choose on the first call, then retarget to ``rank`` on the second; returns the targets after each."""
    _first_command(ctrl, balls, spoon_x)
    first = int(ctrl.target)
    N = balls.shape[1]
    spoon = torch.tensor([[spoon_x + 0.05, 0.45, 0.0, 0.0, 0.0, 0.0]])  # it moved a little: ranks use the start
    ctrl(balls, torch.ones(1, N, dtype=torch.bool), torch.full((1, N), R), spoon, SHAPE,
         retarget=torch.tensor([rank]))
    return first, int(ctrl.target)


def test_retargeting_picks_the_ranked_floating_ball_from_where_the_spoon_started():
    # floating balls at distances 0.06, 0.32, 0.45 from the start x = 0.3; a sunk ball right under it
    balls = _balls([(0.30, FLOOR + R), (0.36, WATER - 0.01), (0.62, WATER - 0.01), (0.75, WATER - 0.01)])
    assert _retarget_once(ScriptedScoop(1, WATER, FLOOR, pair_span=0.0), balls, 0) == (1, 1)
    assert _retarget_once(ScriptedScoop(1, WATER, FLOOR, pair_span=0.0), balls, 1) == (1, 2)
    assert _retarget_once(ScriptedScoop(1, WATER, FLOOR, pair_span=0.0), balls, 2) == (1, 3)
    # beyond the floating balls the rank is capped at the last of them: the sunk ball is never picked
    assert _retarget_once(ScriptedScoop(1, WATER, FLOOR, pair_span=0.0), balls, 3) == (1, 3)
    # -1 keeps the controller's own choice
    assert _retarget_once(ScriptedScoop(1, WATER, FLOOR, pair_span=0.0), balls, -1) == (1, 1)


def test_retargeting_also_takes_the_new_targets_partner_and_only_while_approaching():
    # the second-nearest floating ball (0.62) has a floating neighbour (0.70) close enough to share the bowl
    balls = _balls([(0.36, WATER - 0.01), (0.62, WATER - 0.01), (0.70, WATER - 0.01)])
    ctrl = ScriptedScoop(1, WATER, FLOOR)
    _retarget_once(ctrl, balls, 1)
    assert int(ctrl.target) == 1 and int(ctrl.partner) == 2
    # once the spoon dips, the target is locked
    late = ScriptedScoop(1, WATER, FLOOR)
    _first_command(late, balls)
    late.phase[:] = 1  # DIP
    late(balls, torch.ones(1, 3, dtype=torch.bool), torch.full((1, 3), R),
         torch.tensor([[0.3, 0.45, 0.0, 0.0, 0.0, 0.0]]), SHAPE, retarget=torch.tensor([1]))
    assert int(late.target) == 0


def _aim_once(ctrl, balls, aim, spoon_x=0.5):
    """First call chooses by itself; the second aims at ``aim`` (x). Returns the second call's command."""
    _first_command(ctrl, balls, spoon_x)
    N = balls.shape[1]
    spoon = torch.tensor([[spoon_x, 0.45, 0.0, 0.0, 0.0, 0.0]])
    return ctrl(balls, torch.ones(1, N, dtype=torch.bool), torch.full((1, N), R), spoon, SHAPE,
                aim_x=torch.tensor([aim]), aim_mask=torch.tensor([True]))


def test_an_aim_targets_the_floating_ball_nearest_the_point_and_centres_the_bowl_there():
    # a sunk ball right at the aim point, a floating ball at 0.36 and a floating pair at 0.54, 0.58
    balls = _balls([(0.40, FLOOR + R), (0.36, WATER - 0.01), (0.54, WATER - 0.01), (0.58, WATER - 0.01)])
    ctrl = ScriptedScoop(1, WATER, FLOOR)
    _aim_once(ctrl, balls, 0.40)
    assert int(ctrl.target) == 1 and int(ctrl.partner) == -1  # the sunk ball is not what an aim picks
    assert float(ctrl.aim_offset) == pytest.approx(0.04)
    # between the pair: the nearer of the two is the target, the bowl centred between them, the dip on the
    # target's outer side (a dip there must fit inside the tank: a target near the wall falls back to the clear side)
    ctrl = ScriptedScoop(1, WATER, FLOOR)
    cmd = _aim_once(ctrl, balls, 0.565)
    assert int(ctrl.target) == 3 and float(ctrl.aim_offset) == pytest.approx(-0.015, abs=1e-6)
    assert float(ctrl.side) == 1.0, "dip on the target's outer side, away from the aim"
    assert float(cmd[0, 0]) > 0.0, "the spoon heads right, toward the dip beside the pair"
    # an aim far off a ball's centre is capped at aim_span bowl widths (0.3 x 0.2)
    ctrl = ScriptedScoop(1, WATER, FLOOR)
    _aim_once(ctrl, balls, 0.80)
    assert int(ctrl.target) == 3 and float(ctrl.aim_offset) == pytest.approx(0.06)
    ctrl.reset()
    assert float(ctrl.aim_offset) == 0.0 and int(ctrl.target) == -1
    # a pair against the right wall: the target's outer side has no room for the bowl, so the dip
    # falls back to the clear side (left of the pair, inside the tank)
    wall = _balls([(0.74, WATER - 0.01), (0.78, WATER - 0.01)])
    ctrl = ScriptedScoop(1, WATER, FLOOR)
    _aim_once(ctrl, wall, 0.765)
    assert int(ctrl.target) == 1 and float(ctrl.aim_offset) < 0.0
    assert float(ctrl.side) == -1.0, "a dip right of a ball at 0.78 would put the bowl into the wall"
    with pytest.raises(ValueError, match="aim_span"):
        ScriptedScoop(1, WATER, FLOOR, aim_span=0.8)


def test_an_aim_is_ignored_once_the_spoon_dips():
    balls = _balls([(0.36, WATER - 0.01), (0.64, WATER - 0.01)])
    ctrl = ScriptedScoop(1, WATER, FLOOR)
    _first_command(ctrl, balls, spoon_x=0.3)
    ctrl.phase[:] = 1  # DIP
    ctrl(balls, torch.ones(1, 2, dtype=torch.bool), torch.full((1, 2), R),
         torch.tensor([[0.3, 0.45, 0.0, 0.0, 0.0, 0.0]]), SHAPE, aim_x=torch.tensor([0.64]),
         aim_mask=torch.tensor([True]))
    assert int(ctrl.target) == 0 and float(ctrl.aim_offset) == 0.0
