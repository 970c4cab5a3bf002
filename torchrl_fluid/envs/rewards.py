"""The scooping rewards of the paper (equations 8 and 9) as pure, vectorised torch functions.

They read only entries an env writes into every step's tensordict ("spoon",
"in_spoon", "ball_mask") plus a task, so a replay buffer can recompute the
reward of any stored transition under another task (hindsight relabeling)
and get exactly what the env would have paid.

Equation 8 (solid scooping), with f(v) = n^2 exp(-|v|^2) and n the balls in
the spoon::

    r = w_x f(x - x*) + I(|x - x*| < d0) [w_xdot f(xdot) + w_w f(wdot)]

The paper prints the indicator as ``> d0`` but its text says the stationary
terms apply when the spoon is *within* d0 of the target; we follow the text.

Equation 9 (targeted scooping) replaces n^2 by
``w_right n_right^2 - w_wrong n_wrong^2``. Its indicator sums read literally
("in spoon = is good") would also count bad balls outside the spoon; we read
n_right as the good balls in the spoon and n_wrong as the bad balls in it,
which is what the text describes. With every present ball marked good and
w_wrong = 0 equation 9 is equation 8, so one function serves both.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase


@dataclass(frozen=True)
class ScoopRewardConfig:
    """Coefficients of equations 8/9 (Table 9) and the spoon's target.

    Attributes:
        w_x, w_xdot, w_w: weights of the position, linear-velocity and
            angular-velocity terms (Table 9: 2, 0.25, 0.25).
        d0: radius around the target inside which the stationary terms pay (0.2).
        w_right, w_wrong: weights of good and bad balls in the spoon
            (Table 9: 1, 0.4; Scoop2D uses w_wrong = 0).
        target: x*_spoon, the spoon's target position. The paper does not give
            it; we put it at the tank's centre line, 0.3 above the initial
            water surface (0.3 deep): (0.5, 0.6), high enough that a ball held
            there is clear of the splashes, low enough to reach in a
            fraction of an episode.
    """

    w_x: float = 2.0
    w_xdot: float = 0.25
    w_w: float = 0.25
    d0: float = 0.2
    w_right: float = 1.0
    w_wrong: float = 0.4
    target: tuple[float, float] = (0.5, 0.6)


SCOOP_REWARD = ScoopRewardConfig(w_wrong=0.0)
TARGETED_SCOOP_REWARD = ScoopRewardConfig()


def ball_counts(in_spoon: torch.Tensor, ball_mask: torch.Tensor, task: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(good balls in the spoon, bad balls in the spoon), each of shape (...)."""
    inside = in_spoon.bool() & ball_mask.bool()
    good = task > 0.5
    n_right = (inside & good).sum(-1).to(torch.float32)
    n_wrong = (inside & ~good).sum(-1).to(torch.float32)
    return n_right, n_wrong


def scoop_reward_terms(spoon: torch.Tensor, in_spoon: torch.Tensor, ball_mask: torch.Tensor,
                       task: torch.Tensor, config: ScoopRewardConfig) -> torch.Tensor:
    """Equation 9 (equation 8 when w_wrong = 0 and every ball is good) on raw tensors.

    Args:
        spoon: (..., 6) spoon state (x, y, angle, vx, vy, angular velocity).
        in_spoon, ball_mask: (..., N) bool.
        task: (..., N) ball labels, 1 good, 0 bad.

    Returns:
        (..., 1) float32 reward.
    """
    n_right, n_wrong = ball_counts(in_spoon, ball_mask, task)
    scale = config.w_right * n_right**2 - config.w_wrong * n_wrong**2
    target = torch.tensor(config.target, dtype=spoon.dtype, device=spoon.device)
    offset = spoon[..., 0:2] - target
    dist2 = (offset**2).sum(-1)
    near = (dist2 < config.d0**2).to(spoon.dtype)
    speed2 = (spoon[..., 3:5] ** 2).sum(-1)
    spin2 = spoon[..., 5] ** 2
    shaped = config.w_x * torch.exp(-dist2) + near * (config.w_xdot * torch.exp(-speed2) + config.w_w * torch.exp(-spin2))
    return (scale * shaped).unsqueeze(-1).to(torch.float32)


def _task_of(td: TensorDictBase, task: torch.Tensor | None) -> torch.Tensor:
    if task is None:
        if "task" not in td.keys():
            raise KeyError("the tensordict has no 'task' entry and no task was passed")
        task = td.get("task")
    mask = td.get("ball_mask")
    if task.shape[-1] != mask.shape[-1]:
        raise ValueError(f"task must have one label per ball slot ({mask.shape[-1]}); got shape {tuple(task.shape)}")
    return task


def scoop_reward(td: TensorDictBase, task: torch.Tensor | None = None,
                 config: ScoopRewardConfig = SCOOP_REWARD) -> torch.Tensor:
    """Equation 8 from a step's post-transition entries (pass ``td["next"]``).

    ``task`` (..., N) marks which balls count (default: the td's own "task",
    in Scoop2D every present ball).
    """
    task = _task_of(td, task)
    return scoop_reward_terms(td.get("spoon"), td.get("in_spoon"), td.get("ball_mask"), task, config)


def targeted_scoop_reward(td: TensorDictBase, task: torch.Tensor | None = None,
                          config: ScoopRewardConfig = TARGETED_SCOOP_REWARD) -> torch.Tensor:
    """Equation 9 from a step's post-transition entries (pass ``td["next"]``)."""
    task = _task_of(td, task)
    return scoop_reward_terms(td.get("spoon"), td.get("in_spoon"), td.get("ball_mask"), task, config)
