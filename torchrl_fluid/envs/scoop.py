"""The paper's two 2D benchmarks: solid scooping (5.1) and targeted solid scooping (5.2)."""
from __future__ import annotations

import torch
from tensordict import TensorDictBase

from .base import FluidScoopEnv2D
from .rewards import SCOOP_REWARD, TARGETED_SCOOP_REWARD, ScoopRewardConfig, scoop_reward, targeted_scoop_reward

TARGETED_BAD_BALLS = (4, 6, 8, 10)


class Scoop2D(FluidScoopEnv2D):
    """Solid scooping: scoop as many of 5 balls out of the pool as possible in 150 steps.

    The spoon starts above the water at the tank's centre; the balls rest on
    the floor or float (ball-to-water density ratio drawn per ball: 0.625-1.25,
    the paper's fluid-to-solid 0.8-1.6).

    * Action: (B, 3) in [-1, 1], the spoon's acceleration (x, y, angle)
      scaled to Table 9's bounds (+-50, +-50, +-150); out-of-range values are
      clipped, NaN/inf and wrong shapes raise ValueError.
    * Reward: equation 8 (:func:`~torchrl_fluid.envs.rewards.scoop_reward`,
      Table 9 coefficients, target x* = (0.5, 0.6)); the stationary terms pay
      within d0 of the target, as the paper's text says (its formula's
      indicator reads "> d0").
    * Metric: balls scooped at the end of the episode: in the spoon, clear of
      the still-water surface.
    * Episode end: truncation after ``max_steps`` (150) or a divergence.

    Args:
        batch_size: scenes. num_balls: balls per scene (paper: 5).
        reward: the equation's coefficients (a ScoopRewardConfig).
        **kwargs: see :class:`~torchrl_fluid.envs.base.FluidScoopEnv2D`.
    """

    metric_name = "balls_scooped"

    def __init__(self, batch_size: int = 1, *, num_balls: int = 5, reward: ScoopRewardConfig = SCOOP_REWARD, **kwargs):
        if not isinstance(num_balls, int) or not 1 <= num_balls <= 16:
            raise ValueError(f"num_balls must be an int in [1, 16]; got {num_balls!r}")
        self.reward_config = reward
        super().__init__(batch_size, num_balls=num_balls, **kwargs)

    def reward_fn(self, next_td: TensorDictBase, task: torch.Tensor | None = None) -> torch.Tensor:
        """Equation 8 of a post-step tensordict under ``task`` (default: its own)."""
        return scoop_reward(next_td, task, self.reward_config)

    def episode_metric(self, td: TensorDictBase) -> torch.Tensor:
        return (self.scooped(td) & (td.get("task") > 0.5)).sum(-1).float()


class TargetedScoop2D(FluidScoopEnv2D):
    """Targeted scooping: scoop the 2 good balls among ``num_bad`` bad ones, and no bad one.

    Which balls are good (the task) is drawn per episode, or fixed with
    :meth:`set_task`, or passed in the reset tensordict's ``"task"`` entry;
    it is observed as ``"task"`` (1 good, 0 bad). Good and bad balls are
    alike in shape; their densities are the distribution's draw: per ball by
    default, one per simulator with ``density_per="simulator"`` (the paper's
    literal reading and the targeted recipe's default, under which all balls
    of an episode are physically alike, as the task representation assumes).

    * Action, episode end: as :class:`Scoop2D`.
    * Reward: equation 9 (:func:`~torchrl_fluid.envs.rewards.targeted_scoop_reward`,
      w_right = 1, w_wrong = 0.4).
    * Metric: success, 1.0 when every good ball is scooped and no bad ball
      is in the spoon at the end.

    Args:
        num_bad: bad balls (paper: 4, 6, 8 or 10); num_good: good balls (2).
    """

    metric_name = "success"

    def __init__(self, batch_size: int = 1, *, num_bad: int = 4, num_good: int = 2,
                 reward: ScoopRewardConfig = TARGETED_SCOOP_REWARD, **kwargs):
        if not isinstance(num_bad, int) or not 0 <= num_bad <= 14:
            raise ValueError(f"num_bad must be an int in [0, 14] (paper: {TARGETED_BAD_BALLS}); got {num_bad!r}")
        if not isinstance(num_good, int) or not 1 <= num_good <= 4:
            raise ValueError(f"num_good must be an int in [1, 4] (paper: 2); got {num_good!r}")
        self.num_good, self.num_bad = num_good, num_bad
        self.reward_config = reward
        super().__init__(batch_size, num_balls=num_good + num_bad, **kwargs)

    def reward_fn(self, next_td: TensorDictBase, task: torch.Tensor | None = None) -> torch.Tensor:
        """Equation 9 of a post-step tensordict under ``task`` (default: its own)."""
        return targeted_scoop_reward(next_td, task, self.reward_config)

    def draw_task(self, n: int, ball_mask: torch.Tensor) -> torch.Tensor:
        keys = torch.rand(n, self.num_balls, generator=self._generator)
        good = keys.argsort(-1)[:, : self.num_good]
        task = torch.zeros(n, self.num_balls)
        task.scatter_(1, good, 1.0)
        return task

    def validate_task(self, task: torch.Tensor) -> None:
        counts = task.sum(-1)
        if not bool((counts == self.num_good).all()):
            raise ValueError(f"a TargetedScoop2D task marks exactly {self.num_good} good balls (1) among "
                             f"{self.num_balls}; got counts {counts.int().tolist()}")

    def episode_metric(self, td: TensorDictBase) -> torch.Tensor:
        good = td.get("task") > 0.5
        scooped = self.scooped(td)
        inside = td.get("in_spoon") & td.get("ball_mask")
        all_good = (scooped | ~good).all(-1)
        no_bad = ~(inside & ~good).any(-1)
        return (all_good & no_bad).float()
