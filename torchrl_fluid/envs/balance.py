"""3D multi-solid balancing (the paper's section 5.3): two spouts keep three balls in a cuboid region.

Our readings of the paper:

* **Scene**: no pool; three balls start at rest inside a cuboid region above
  the two spouts, left to right along x. The region spans the spouts'
  x and z bounds (Table 10: x in [0.2, 1.4], z in [0.1, 0.54] of the
  1.6 x 0.96 x 0.64 m box, scaled to other boxes) and 30%-85% of the height
  between the floor's and the ceiling's faces of the distribution's first
  resolution (y in [0.294, 0.778] m at 80 cells, [0.289, 0.808] at 400), so
  a ball over a nozzle is over the region's floor. Water that reaches the floor drains and feeds the spouts.
* **Targets** x_i* (the task, ``"ball_target"`` (B, N, 3)) are the balls'
  start positions: drawn per episode, ball i near x0 + (i + 1)/4 of the
  region's width (+- 20% of the spacing), at 40-60% of its height and
  30-70% of its depth; or fixed with :meth:`set_task` / a reset
  tensordict's ``"ball_target"``, which then also places the balls.
* **Cuboid faces** bounce the balls inside during training
  (``cuboid_enabled=True``); the paper removes them at test
  (``cuboid_enabled=False``). "Hits the boundary" (equation 10's
  indicator) is a cuboid-face contact in the last control step
  (``contacts[..., 2]``); without faces the indicator is zero and a ball
  may leave the region.
* **Reward**: equation 10 with Table 10's (w_x, w_v, w_hit) = (2.5, 1.5, 25),
  distances in metres and speeds in m/s (the units in which we read
  Table 10), so a 0.3 m miss costs 9% of the position term.
* **Metric** ``frames_balanced`` (Table 8): control steps before the first
  one that ends with a ball outside the region or touching its faces: "a
  ball is balanced when it is confined in the cuboid region without hitting
  its boundary". It is written to every tensordict, so the final one holds
  the episode's score.
* 1000 control steps of 0.004 s (Table 10).
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Unbounded

from .base3d import FluidSpoutEnv3D
from .rewards3d import BALANCE_REWARD, BalanceRewardConfig, balance_reward

NUM_BALLS_3D = 3
REGION_HEIGHT = (0.3, 0.85)  # fractions of the box's height spanned by the default cuboid region


class Balance3D(FluidSpoutEnv3D):
    """Keep three balls balanced in a cuboid region with two water spouts (section 5.3).

    * Action: (B, 8) in [-1, 1] (or (B, 2, 4)): per spout the accelerations
      of (x_X, x_Z, w_XY) scaled to Table 10's bounds and the out-flux
      (-1 -> 0, 1 -> 1); out-of-range values are clipped, NaN/inf and wrong
      shapes raise ValueError.
    * Observation: as :class:`~torchrl_fluid.envs.base3d.FluidSpoutEnv3D`
      (no keys: ``key_hits`` and ``key_hit_time`` are left out), plus the
      task ``ball_target`` (B, 3, 3) and ``frames_balanced`` (B, 1).
    * Reward: :func:`balance_reward`. Metric: ``frames_balanced``.
    * Episode end: truncation after ``max_steps`` (1000) or a divergence.

    Args:
        batch_size: scenes.
        cuboid: (x0, y0, z0, x1, y1, z1) of the region in metres (default:
            the spouts' x/z bounds, 30%-85% of the box's height).
        cuboid_enabled: its faces bounce the balls (training, default) or not (test).
        reward: the equation's coefficients.
        **kwargs: see :class:`~torchrl_fluid.envs.base3d.FluidSpoutEnv3D`
            (distribution, obs_grid, max_steps, seed, sim_kwargs, device).
    """

    metric_name = "frames_balanced"
    task_key = "ball_target"
    gym_keys = FluidSpoutEnv3D.gym_keys + ("ball_target",)

    def __init__(self, batch_size: int = 1, *, cuboid: tuple | None = None, cuboid_enabled: bool = True,
                 reward: BalanceRewardConfig = BALANCE_REWARD, max_steps: int = 1000, **kwargs):
        if not isinstance(cuboid_enabled, bool):
            raise ValueError(f"cuboid_enabled must be True (training: the faces bounce) or False (test); got {cuboid_enabled!r}")
        if not isinstance(reward, BalanceRewardConfig):
            raise ValueError(f"reward must be a BalanceRewardConfig; got {type(reward).__name__}")
        if "num_balls" in kwargs:
            raise ValueError("Balance3D always has 3 balls (the paper's benchmark); num_balls is not an option")
        self.reward_config = reward
        self.cuboid_enabled = cuboid_enabled
        self._cuboid_arg = cuboid
        super().__init__(batch_size, num_balls=NUM_BALLS_3D, max_steps=max_steps, **kwargs)
        B = self.batch_size[0]
        self._target = torch.zeros(B, NUM_BALLS_3D, 3)
        self._balanced = torch.zeros(B, 1, dtype=torch.int64)
        self._still = torch.ones(B, dtype=torch.bool)

    def set_cuboid_enabled(self, enabled: bool) -> None:
        """Turn the cuboid's bouncing faces on (training) or off (test) from the next reset on."""
        if not isinstance(enabled, bool):
            raise ValueError(f"cuboid_enabled must be True (training: the faces bounce) or False (test); got {enabled!r}")
        self.cuboid_enabled = enabled

    def _check_options(self, cfg) -> None:
        self.cuboid = self._checked_cuboid(self._cuboid_arg, cfg)

    @staticmethod
    def _checked_cuboid(cuboid, cfg) -> torch.Tensor:
        lo, hi = cfg.walls()
        if cuboid is None:
            (px0, pz0, _), (px1, pz1, _) = cfg.position_bounds
            h = hi[1] - lo[1]
            return torch.tensor([px0, lo[1] + REGION_HEIGHT[0] * h, pz0, px1, lo[1] + REGION_HEIGHT[1] * h, pz1],
                                dtype=torch.float32)
        try:
            c = torch.as_tensor(cuboid, dtype=torch.float32).reshape(-1)
        except (TypeError, ValueError):
            c = torch.zeros(0)
        if c.numel() != 6 or not torch.isfinite(c).all():
            raise ValueError(f"cuboid must be six finite numbers (x0, y0, z0, x1, y1, z1) in metres; got {cuboid!r}")
        inside = all(lo[d] <= float(c[d]) < float(c[d + 3]) <= hi[d] for d in range(3))
        if not inside:
            raise ValueError(f"cuboid must have x0 < x1, y0 < y1, z0 < z1 and lie inside the walls "
                             f"{tuple(round(v, 4) for v in lo)} - {tuple(round(v, 4) for v in hi)}; got {c.tolist()}")
        return c

    # ------------------------------------------------------------------ specs
    def _task_specs(self) -> dict:
        B = self.batch_size[0]
        return dict(ball_target=Unbounded((B, NUM_BALLS_3D, 3), dtype=torch.float32),
                    frames_balanced=Bounded(0, self.max_steps, (B, 1), dtype=torch.int64))

    def _task_entries(self) -> dict:
        return dict(ball_target=self._target.clone(), frames_balanced=self._balanced.clone())

    # ------------------------------------------------------------------ tasks
    def draw_targets(self, n: int) -> torch.Tensor:
        """(n, 3, 3) start positions = targets, left to right in the region (see the module's docstring)."""
        g = self._generator
        c = self.cuboid
        size = c[3:] - c[:3]
        N = NUM_BALLS_3D
        spacing = size[0] / (N + 1)
        slot = torch.arange(1, N + 1, dtype=torch.float32)
        x = c[0] + slot * spacing + (torch.rand(n, N, generator=g) - 0.5) * 0.4 * spacing
        y = c[1] + size[1] * (0.4 + 0.2 * torch.rand(n, N, generator=g))
        z = c[2] + size[2] * (0.3 + 0.4 * torch.rand(n, N, generator=g))
        return torch.stack([x, y, z], -1)

    def set_task(self, task: torch.Tensor | None) -> None:
        """Fix the targets (and so the start positions) of every future episode: (3, 3) or (B, 3, 3); None draws again."""
        super().set_task(task)

    def _check_task(self, task: torch.Tensor, n: int) -> torch.Tensor:
        N = NUM_BALLS_3D
        if task.numel() == N * 3:
            task = task.reshape(1, N, 3).expand(n, N, 3)
        elif task.numel() == n * N * 3:
            task = task.reshape(n, N, 3)
        else:
            raise ValueError(f"ball_target must have shape ({N}, 3) or ({n}, {N}, 3) (a target x, y, z per ball); "
                             f"got {tuple(task.shape)}")
        if not torch.isfinite(task).all():
            raise ValueError("ball_target must be finite")
        c = self.cuboid
        inside = ((task > c[:3]) & (task < c[3:])).all()
        if not bool(inside):
            raise ValueError(f"ball_target must lie inside the cuboid region {c.tolist()} (x0, y0, z0, x1, y1, z1)")
        self.validate_task(task)
        return task.clone()

    # ------------------------------------------------------------------ reset
    def _before_reset(self, ids: torch.Tensor, params, tensordict: TensorDictBase | None):
        """The targets (drawn or given) become the balls' start positions, at rest, in the cuboid."""
        n = int(ids.numel())
        target = self._chosen_task(ids, tensordict, lambda: self.draw_targets(n))
        self._target[ids] = target
        self._balanced[ids] = 0
        self._still[ids] = True
        return params.replace(ball_position=target.clone(), ball_velocity=torch.zeros(n, NUM_BALLS_3D, 3),
                              cuboid=self.cuboid.expand(n, 6).clone(),
                              cuboid_enabled=torch.full((n,), self.cuboid_enabled))

    # ------------------------------------------------------------------- step
    def _after_step(self, state) -> None:
        """Count the steps every ball stays in the region without touching its faces, until the first that fails."""
        mask = state.ball_mask
        inside = self.in_region(state.balls.float(), mask) | ~mask
        hit = state.contacts[..., 2] & mask
        ok = (inside & ~hit).all(-1) & ~state.diverged
        self._still &= ok
        self._balanced += self._still.long()[:, None]

    def reward_fn(self, next_td: TensorDictBase, task: torch.Tensor | None = None) -> torch.Tensor:
        """Equation 10 of a post-step tensordict under ``task`` (default: its own targets)."""
        return balance_reward(next_td, task, self.reward_config)

    # ----------------------------------------------------------------- metric
    def episode_metric(self, td: TensorDictBase) -> torch.Tensor:
        """(B,) control steps balanced (Table 8's frames) in the tensordict's episode so far."""
        return td.get("frames_balanced").reshape(-1).float()

    def metric_settled(self, td: TensorDictBase) -> torch.Tensor:
        """(B,) bool: a ball has left the region (the count stopped below the step count), so the score is final."""
        return (td.get("frames_balanced") < td.get("step_count")).reshape(-1)
