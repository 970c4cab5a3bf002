"""The scripted scoop's choice of target and dip side (pure torch: no simulator needed)."""
import torch

from torchrl_fluid.sim.scripted import APPROACH, ScriptedScoop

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
