"""3D multi-solid juggling (the paper's section 5.4): two spouts swap two adjacent balls in the air.

Our readings of the paper (the task's pure parts are :mod:`.juggle_tasks`, the
reward is :func:`~torchrl_fluid.envs.rewards3d.juggle_reward`):

* **Scene**: as Balance3D's test setup: no pool, three balls start at rest
  in the air, left to right, at their *start targets*, drawn as
  :meth:`Balance3D.draw_targets <torchrl_fluid.envs.balance.Balance3D.draw_targets>`
  draws balancing targets, in the same default region. The region has no
  faces (``cuboid_enabled`` is False): it only says where the start targets
  lie (``in_cuboid`` tells whether a ball is still in it). "Hits the scene
  boundary" is a wall contact.
* **Instruction** ``"swap"`` (B, 2) int64: two adjacent ball ranks (rank 0
  has the smallest start-target x), in increasing order. Drawn per episode,
  uniformly over the adjacent pairs; or fixed with :meth:`set_task`; or
  given in the reset tensordict's ``"swap"``. It can change *online*: a step
  tensordict whose ``"swap"`` differs from the one in force gives the scene a
  new instruction from that step on (its targets recomputed from the start
  targets, its categories re-decided at once from the post-step positions,
  and its reward paid under the new instruction). Instructions always refer
  to the episode's start layout, not to where an earlier swap left the balls.
* **Targets and categories**: ``"ball_target"`` = :func:`swap_targets` of the
  start targets; ``"target_velocity"`` (v*_x, m/s) re-decided at reset, every
  ``keep_steps`` control steps (Table 10: 200; the step count is that of the
  post-step state, so with 200 steps per episode at the last step too, whose
  reward it enters) and at an online change.
* **Reward**: equation 11 with Table 10's (w_x, w_v, w_hit) = (1.5, 3, 25).
* **Metric** ``"swaps_completed"`` (B, 1) int64: the instructions of the
  episode completed (:func:`swaps_completed`: both swapped balls within 0.1 m
  of their new targets) while no ball has fallen; the first step that ends
  with a ball below ``floor_height`` ends the counting for the episode. With
  one instruction per episode it is 0 or 1.
* 200 control steps of 0.004 s (Table 10).

**Relabelling.** The physics does not depend on the instruction, so a stored
transition can be rewarded under another one exactly:
:meth:`Juggle3D.relabel` rebuilds the task entries the env would have
written under a swap held for the whole episode, from the step's
``"start_target"`` and ``"decision_x"`` (the balls' x at the last periodic
category decision), and ``reward_fn(next_td, swap)`` pays them.
:func:`other_swaps` draws such swaps for
:class:`~torchrl_fluid.data.TrajectoryHER` (``task_key="swap"``,
``ball_keys=None``).
"""
from __future__ import annotations

from collections.abc import Mapping

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Unbounded

from .balance import Balance3D
from .base3d import FluidSpoutEnv3D
from .juggle_tasks import (
    FLOOR_HEIGHT,
    KEEP_STEPS,
    SWAP_SPEED,
    check_swap,
    swap_targets,
    swaps_completed,
    target_velocity,
    update_target_velocity,
)
from .rewards3d import JUGGLE_REWARD, JuggleRewardConfig, juggle_reward

NUM_BALLS_3D = 3


def count_swaps(count: torch.Tensor, counted: torch.Tensor, alive: torch.Tensor, balls: torch.Tensor,
                ball_mask: torch.Tensor, start_target: torch.Tensor, swap: torch.Tensor,
                floor_height: float = FLOOR_HEIGHT) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One step of the ``swaps_completed`` count: the state after a post-step ball state.

    Args:
        count: (B, 1) int64 instructions completed so far in the episode.
        counted: (B,) bool the instruction in force has been counted already.
        alive: (B,) bool no ball has fallen yet in the episode.
        balls, ball_mask: the post-step "balls" (B, N, >= 3) and "ball_mask" (B, N).
        start_target: (B, N, 3) the episode's start targets.
        swap: (B, 2) the instruction in force.
        floor_height: a present ball whose centre is below it has fallen (m).

    Returns:
        (count, counted, alive), new tensors: a scene still alive counts its
        instruction once, at the first step it is complete.
    """
    mask = ball_mask.bool()
    fallen = (mask & (balls[..., 1] < floor_height)).any(-1)
    alive = alive & ~fallen
    done = swaps_completed(balls, mask, start_target, swap, floor_height=floor_height)
    new = done & alive & ~counted
    return count + new.long().unsqueeze(-1), counted | new, alive


def other_swaps(task: torch.Tensor, present: torch.Tensor | None, num: int,
                generator: torch.Generator | None = None, num_balls: int = NUM_BALLS_3D) -> torch.Tensor:
    """(n, num, 2) instructions other than each trajectory's own, uniform over the other adjacent pairs.

    The ``task_sampler`` of :class:`~torchrl_fluid.data.TrajectoryHER` for
    Juggle3D (``task_key="swap"``): ``task`` is the (n, 2) swap of each
    trajectory; ``present`` is ignored (every slot holds a ball).
    """
    own = check_swap(task, num_balls)[:, 0]  # (n,) the left rank of each pair
    pairs = num_balls - 1
    if pairs < 2:
        raise ValueError(f"relabelling needs at least two adjacent pairs (num_balls >= 3); got num_balls={num_balls}")
    shift = torch.randint(1, pairs, (own.shape[0], int(num)), generator=generator)
    left = (own.unsqueeze(1) + shift) % pairs
    return torch.stack([left, left + 1], -1)


class Juggle3D(FluidSpoutEnv3D):
    """Swap two adjacent balls in the air with two water spouts, the third one staying (section 5.4).

    * Action: (B, 8) in [-1, 1] (or (B, 2, 4)): per spout the accelerations
      of (x_X, x_Z, w_XY) scaled to Table 10's bounds and the out-flux
      (-1 -> 0, 1 -> 1); out-of-range values are clipped, NaN/inf and wrong
      shapes raise ValueError.
    * Task: the instruction ``"swap"`` (B, 2) int64, two adjacent ranks
      (rank 0 = smallest start-target x), drawn per episode uniformly over the
      adjacent pairs, fixed with :meth:`set_task` ((2,) or (B, 2)), or given in
      the reset tensordict. **Online change**: when the tensordict passed to
      :meth:`step` holds a ``"swap"`` that differs from the one in force (a
      collector passes the last observation back, so an unchanged one is a
      no-op), the scene's instruction changes from that step on: targets
      recomputed from the start targets, categories re-decided at once from the
      post-step positions, the step's reward paid under the new instruction.
      Invalid instructions (not two adjacent integer ranks, wrong shape) raise
      ValueError before anything moves.
    * Observation: as :class:`~torchrl_fluid.envs.base3d.FluidSpoutEnv3D`
      (no keys), plus ``start_target`` (B, 3, 3), ``swap`` (B, 2),
      ``ball_target`` (B, 3, 3) (after the swap), ``target_velocity`` (B, 3)
      (v*_x in {-0.5, 0, 0.5}), ``decision_x`` (B, 3) (the balls' x at the last
      periodic category decision: the relabelling input) and
      ``swaps_completed`` (B, 1) int64.
    * Reward: :func:`~torchrl_fluid.envs.rewards3d.juggle_reward` (equation
      11). Metric: ``swaps_completed``.
    * Episode end: truncation after ``max_steps`` (200) or a divergence.

    The generator draws the simulator, the start targets and then a swap at
    every reset, used or not, so a seed gives the same physics whichever
    instruction is in force.

    Args:
        batch_size: scenes.
        cuboid: (x0, y0, z0, x1, y1, z1) of the region the start targets are
            drawn in (default: Balance3D's region); it has no faces.
        keep_steps: control steps a category is kept before it is re-decided (Table 10: 200).
        floor_height: a ball whose centre is below it has fallen (m; default 0.1).
        reward: the equation's coefficients (a JuggleRewardConfig).
        max_steps: control steps per episode (Table 10: 200).
        **kwargs: see :class:`~torchrl_fluid.envs.base3d.FluidSpoutEnv3D`
            (distribution, obs_grid, seed, sim_kwargs, device).
    """

    metric_name = "swaps_completed"
    task_key = "swap"
    gym_keys = FluidSpoutEnv3D.gym_keys + ("start_target", "swap", "ball_target", "target_velocity")

    def __init__(self, batch_size: int = 1, *, cuboid: tuple | None = None, keep_steps: int = KEEP_STEPS,
                 floor_height: float = FLOOR_HEIGHT, reward: JuggleRewardConfig = JUGGLE_REWARD,
                 max_steps: int = 200, **kwargs):
        if not isinstance(keep_steps, int) or isinstance(keep_steps, bool) or keep_steps < 1:
            raise ValueError(f"keep_steps must be an int >= 1 (control steps a category is kept; Table 10: "
                             f"{KEEP_STEPS}); got {keep_steps!r}")
        if isinstance(floor_height, bool) or not isinstance(floor_height, (int, float)) \
                or not 0.0 <= floor_height < 1e3:
            raise ValueError(f"floor_height must be a finite number of metres >= 0 (default {FLOOR_HEIGHT}); "
                             f"got {floor_height!r}")
        if not isinstance(reward, JuggleRewardConfig):
            raise ValueError(f"reward must be a JuggleRewardConfig; got {type(reward).__name__}")
        if "num_balls" in kwargs:
            raise ValueError("Juggle3D always has 3 balls (the paper's benchmark); num_balls is not an option")
        self.keep_steps = keep_steps
        self.floor_height = float(floor_height)
        self.reward_config = reward
        self._cuboid_arg = cuboid
        self._pending_swap: torch.Tensor | None = None
        super().__init__(batch_size, num_balls=NUM_BALLS_3D, max_steps=max_steps, **kwargs)
        B, N = self.batch_size[0], NUM_BALLS_3D
        self._start = torch.zeros(B, N, 3)
        self._swap = torch.zeros(B, 2, dtype=torch.int64)
        self._swap[:, 1] = 1
        self._target = torch.zeros(B, N, 3)
        self._velocity = torch.zeros(B, N)
        self._decision_x = torch.zeros(B, N)
        self._count = torch.zeros(B, 1, dtype=torch.int64)
        self._counted = torch.zeros(B, dtype=torch.bool)
        self._alive = torch.ones(B, dtype=torch.bool)

    def _check_options(self, cfg) -> None:
        self.cuboid = Balance3D._checked_cuboid(self._cuboid_arg, cfg)

    # ------------------------------------------------------------------ specs
    def _task_specs(self) -> dict:
        B, N = self.batch_size[0], NUM_BALLS_3D
        return dict(
            start_target=Unbounded((B, N, 3), dtype=torch.float32),
            swap=Bounded(0, N - 1, (B, 2), dtype=torch.int64),
            ball_target=Unbounded((B, N, 3), dtype=torch.float32),
            target_velocity=Bounded(-SWAP_SPEED, SWAP_SPEED, (B, N), dtype=torch.float32),
            decision_x=Unbounded((B, N), dtype=torch.float32),
            swaps_completed=Bounded(0, self.max_steps, (B, 1), dtype=torch.int64),
        )

    def _task_entries(self) -> dict:
        return dict(start_target=self._start.clone(), swap=self._swap.clone(), ball_target=self._target.clone(),
                    target_velocity=self._velocity.clone(), decision_x=self._decision_x.clone(),
                    swaps_completed=self._count.clone())

    # ------------------------------------------------------------------ tasks
    def draw_targets(self, n: int) -> torch.Tensor:
        """(n, 3, 3) start targets, left to right in the region, as Balance3D draws its targets."""
        return Balance3D.draw_targets(self, n)

    def draw_swaps(self, n: int) -> torch.Tensor:
        """(n, 2) instructions, uniform over the adjacent pairs of ranks."""
        left = torch.randint(0, NUM_BALLS_3D - 1, (n,), generator=self._generator)
        return torch.stack([left, left + 1], -1)

    def set_task(self, task) -> None:
        """Fix the instruction of every future episode: (2,) or (B, 2) adjacent ranks; None draws again."""
        if task is None:
            self._fixed_task = None
            return
        self._fixed_task = self._check_task(task, self.batch_size[0])

    def _check_task(self, task, n: int) -> torch.Tensor:
        return check_swap(task, NUM_BALLS_3D, n)

    # ------------------------------------------------------------------ reset
    def _before_reset(self, ids: torch.Tensor, params, tensordict: TensorDictBase | None):
        """Start targets drawn (the balls start there, at rest), the instruction chosen, categories decided."""
        n, B = int(ids.numel()), self.batch_size[0]
        user = tensordict.get("swap", None) if tensordict is not None else None
        user = None if user is None else self._check_task(user, B)[ids]
        start = self.draw_targets(n)
        drawn = self.draw_swaps(n)  # drawn whatever the source, so the physics does not depend on it
        swap = user if user is not None else self._fixed_task[ids] if self._fixed_task is not None else drawn
        target = swap_targets(start, swap)
        self._start[ids] = start
        self._swap[ids] = swap
        self._target[ids] = target
        self._decision_x[ids] = start[..., 0]
        self._velocity[ids] = target_velocity(start[..., 0:1], target)
        self._count[ids] = 0
        self._counted[ids] = False
        self._alive[ids] = True
        return params.replace(ball_position=start.clone(), ball_velocity=torch.zeros(n, NUM_BALLS_3D, 3),
                              cuboid=self.cuboid.expand(n, 6).clone(), cuboid_enabled=torch.zeros(n, dtype=torch.bool))

    # ------------------------------------------------------------------- step
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        """A step; a ``"swap"`` in ``tensordict`` that differs from the one in force changes the instruction."""
        swap = tensordict.get("swap", None)
        self._pending_swap = None if swap is None else self._check_task(swap, self.batch_size[0])
        try:
            return super()._step(tensordict)
        finally:
            self._pending_swap = None

    def _after_step(self, state) -> None:
        """Apply an online instruction, re-decide the categories when due, count completed swaps."""
        balls, mask = state.balls.float(), state.ball_mask
        if self._pending_swap is not None:
            changed = (self._pending_swap != self._swap).any(-1)
            if bool(changed.any()):
                self._swap[changed] = self._pending_swap[changed]
                self._target = swap_targets(self._start, self._swap)
                self._velocity[changed] = target_velocity(balls, self._target)[changed]
                self._counted[changed] = False
        due = (self._step_count.reshape(-1) % self.keep_steps) == 0
        self._decision_x[due] = balls[due, :, 0]
        self._velocity = update_target_velocity(self._velocity, self._step_count, self._decision_x.unsqueeze(-1),
                                                self._target, self.keep_steps)
        alive = self._alive & ~state.diverged.reshape(-1)
        self._count, self._counted, self._alive = count_swaps(self._count, self._counted, alive, balls, mask,
                                                              self._start, self._swap, self.floor_height)

    # ----------------------------------------------------------------- reward
    def relabel(self, next_td: TensorDictBase, swap) -> dict:
        """The task entries this env writes at the step of ``next_td`` when ``swap`` is in force all episode.

        ``"ball_target"`` is :func:`swap_targets` of the step's
        ``"start_target"``; ``"target_velocity"`` the categories decided from
        ``"decision_x"`` (the periodic decisions do not depend on the
        instruction, since the physics does not). Any leading batch shape.

        Args:
            next_td: post-step entries "start_target" (..., 3, 3) and "decision_x" (..., 3).
            swap: (2,) or (..., 2) adjacent ranks.

        Returns:
            dict of "swap" (..., 2) int64, "ball_target" (..., 3, 3), "target_velocity" (..., 3).
        """
        start = next_td.get("start_target")
        lead, N = tuple(start.shape[:-2]), start.shape[-2]
        s = torch.as_tensor(swap)
        if s.dim() > 1:
            if tuple(s.shape) != (*lead, 2):
                raise ValueError(f"swap must have shape (2,) or {(*lead, 2)} (two adjacent ranks per step); "
                                 f"got {tuple(s.shape)}")
            s = s.reshape(-1, 2)
        flat = start.reshape(-1, N, 3)
        s = check_swap(s, N, flat.shape[0])
        target = swap_targets(flat, s)
        velocity = target_velocity(next_td.get("decision_x").reshape(-1, N, 1), target)
        return {"swap": s.reshape(*lead, 2), "ball_target": target.reshape(*lead, N, 3),
                "target_velocity": velocity.reshape(*lead, N)}

    def reward_fn(self, next_td: TensorDictBase, task=None) -> torch.Tensor:
        """Equation 11 of a post-step tensordict (its own task by default), or under another task.

        ``task`` may be None (the tensordict's own entries), a swap tensor
        ((2,) or (..., 2): :meth:`relabel`), or a mapping holding ``"swap"``
        (relabelled likewise) or ``"ball_target"`` / ``"target_velocity"``
        (used as given, as :func:`juggle_reward` does).
        """
        if task is None:
            return juggle_reward(next_td, None, self.reward_config)
        if isinstance(task, (Mapping, TensorDictBase)):
            if "swap" in task.keys():
                task = self.relabel(next_td, task["swap"])
            return juggle_reward(next_td, task, self.reward_config)
        return juggle_reward(next_td, self.relabel(next_td, task), self.reward_config)

    # ----------------------------------------------------------------- metric
    def episode_metric(self, td: TensorDictBase) -> torch.Tensor:
        """(B,) instructions completed with no ball fallen in the tensordict's episode so far."""
        return td.get("swaps_completed").reshape(-1).float()
