"""Cheap batched TorchRL envs that isolate what the meta-RL components are for.

They run in microseconds per step, so the components can be shown to learn in
CI, and users can sanity-check their own training code on them.

* :class:`HiddenGainEnv`: a point on a line, moved by ``x' = x + step * k * a``
  with a gain ``k`` drawn per episode whose *sign* is hidden. A policy that only
  sees x cannot know which way to push (its best is to stay put), a policy
  given z inferred from a few (s, a, s') tuples can: the setting of section 4.3.
* :class:`MultiGoalEnv`: a point agent ("spoon") among N balls laid out on a
  plane; one (or more) of them is labelled good by a per-ball ``"task"``.
  Reward is sparse: +1 per good ball within the catch radius at each step.
  Keys follow the real envs' contract ("spoon", "balls", "ball_mask",
  "in_spoon", "task"), so the task reordering and the trajectory HER apply.

Both expose ``reward_fn(next_td, task)``, a pure function of the next state and
a task, and ``"sim_params"`` (the drawn hidden parameters, for logging only).
"""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs import EnvBase


class _ToyEnvBase(EnvBase):
    """Shared batch handling: masked resets, step counter, truncation at ``horizon``."""

    def __init__(self, batch_size: int, horizon: int, device=None, seed: int | None = None):
        if not isinstance(batch_size, int) or batch_size < 1:
            raise ValueError(f"batch_size must be an int >= 1; got {batch_size!r}")
        if not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"horizon must be an int >= 1; got {horizon!r}")
        super().__init__(device=device, batch_size=[batch_size])
        self.horizon = horizon
        self.rng = torch.Generator()
        self.rng.manual_seed(0 if seed is None else int(seed))
        self._t = torch.zeros(batch_size, dtype=torch.long)
        b = self.batch_size
        self.done_spec = Composite(
            done=Binary(n=1, shape=(*b, 1), dtype=torch.bool),
            terminated=Binary(n=1, shape=(*b, 1), dtype=torch.bool),
            truncated=Binary(n=1, shape=(*b, 1), dtype=torch.bool),
            shape=b,
        )

    def _set_seed(self, seed: int | None) -> None:
        self.rng.manual_seed(0 if seed is None else int(seed))

    def _reset_rows(self, tensordict: TensorDictBase | None) -> torch.Tensor:
        if tensordict is not None and "_reset" in tensordict.keys():
            return tensordict.get("_reset").reshape(self.batch_size)
        return torch.ones(self.batch_size, dtype=torch.bool)

    def _done_flags(self):
        truncated = (self._t >= self.horizon).unsqueeze(-1)
        terminated = torch.zeros_like(truncated)
        return {"done": truncated | terminated, "terminated": terminated, "truncated": truncated}


class HiddenGainEnv(_ToyEnvBase):
    """1-D point; dynamics ``x' = clip(x + step * k * a)`` with a hidden per-episode gain k.

    Observation ``"observation"`` (B, 1) = x. Action (B, 1) in [-1, 1].
    Reward ``-|x'|``. Start ``|x0|`` uniform in [0.5, 1] with a random sign;
    ``k = +-U(gain_low, gain_high)`` with a random sign. Truncated after ``horizon`` steps.
    ``"sim_params"``: ``{"gain": (B, 1)}`` (logging only, not a policy input).

    :meth:`pin_params` fixes the gain for later resets (an "unseen simulator"
    on which to adapt); ``pin_params(None)`` draws again.
    """

    def __init__(self, batch_size: int = 16, horizon: int = 20, step_size: float = 0.3,
                 gain_range: tuple[float, float] = (0.5, 1.0), device=None, seed: int | None = None):
        super().__init__(batch_size, horizon, device, seed)
        lo, hi = gain_range
        if not 0 < lo <= hi:
            raise ValueError(f"gain_range must satisfy 0 < low <= high; got {gain_range}")
        self.step_size, self.gain_range = float(step_size), (float(lo), float(hi))
        b = self.batch_size
        self._x = torch.zeros(batch_size, 1)
        self._gain = torch.ones(batch_size, 1)
        self._pinned: torch.Tensor | None = None
        self.observation_spec = Composite(
            observation=Bounded(-2.0, 2.0, shape=(*b, 1)),
            sim_params=Composite(gain=Unbounded(shape=(*b, 1)), shape=b),
            shape=b,
        )
        self.action_spec = Bounded(-1.0, 1.0, shape=(*b, 1))
        self.reward_spec = Unbounded(shape=(*b, 1))

    def pin_params(self, gain: torch.Tensor | float | None) -> None:
        """Use this gain (scalar or (B, 1)) at every later reset; None: draw per episode again."""
        if gain is None:
            self._pinned = None
            return
        g = torch.as_tensor(gain, dtype=torch.float32).expand(*self.batch_size, 1).clone()
        if (g == 0).any():
            raise ValueError("gain must be non-zero")
        self._pinned = g

    @staticmethod
    def reward_fn(next_td: TensorDictBase, task=None) -> torch.Tensor:
        """-|x'| (the task is unused: one task)."""
        return -next_td.get("observation").abs()

    def _obs(self):
        return {"observation": self._x.clone(), "sim_params": {"gain": self._gain.clone()}}

    def _reset(self, tensordict: TensorDictBase | None) -> TensorDictBase:
        rows = self._reset_rows(tensordict)
        n = int(rows.sum())
        sign = torch.randint(0, 2, (n, 1), generator=self.rng) * 2.0 - 1.0
        self._x[rows] = sign * (0.5 + 0.5 * torch.rand(n, 1, generator=self.rng))
        if self._pinned is not None:
            self._gain[rows] = self._pinned[rows]
        else:
            lo, hi = self.gain_range
            gsign = torch.randint(0, 2, (n, 1), generator=self.rng) * 2.0 - 1.0
            self._gain[rows] = gsign * (lo + (hi - lo) * torch.rand(n, 1, generator=self.rng))
        self._t[rows] = 0
        out = TensorDict(self._obs(), batch_size=self.batch_size)
        out.update(self.full_done_spec.zero())
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        a = tensordict.get("action").clamp(-1.0, 1.0)
        self._x = (self._x + self.step_size * self._gain * a).clamp(-2.0, 2.0)
        self._t += 1
        out = TensorDict(self._obs(), batch_size=self.batch_size)
        out.set("reward", self.reward_fn(out))
        out.update(self._done_flags())
        return out


class MultiGoalEnv(_ToyEnvBase):
    """A point agent among N static balls; reward +1 per good ball within ``catch_radius``, each step.

    Observations: ``"spoon"`` (B, 2) agent position; ``"balls"`` (B, N, 2) ball
    centres; ``"ball_mask"`` (B, N) bool (all present); ``"in_spoon"`` (B, N)
    bool, ball within ``catch_radius`` of the agent; ``"task"`` (B, N) float32,
    1.0 for the ``num_good`` good balls, drawn per episode. Action (B, 2) in
    [-1, 1]: ``p' = clip(p + step_size * a, -1, 1)``. Balls are drawn in the
    square at least ``2 * catch_radius`` apart and from the start (the origin).
    ``"sim_params"``: ``{"layout_seed": (B, 1)}`` (logging only).
    """

    def __init__(self, batch_size: int = 16, num_balls: int = 4, num_good: int = 1, horizon: int = 20,
                 step_size: float = 0.15, catch_radius: float = 0.15, device=None, seed: int | None = None):
        super().__init__(batch_size, horizon, device, seed)
        if not 1 <= num_good <= num_balls:
            raise ValueError(f"need 1 <= num_good <= num_balls; got num_good={num_good}, num_balls={num_balls}")
        self.num_balls, self.num_good = int(num_balls), int(num_good)
        self.step_size, self.catch_radius = float(step_size), float(catch_radius)
        b, n = self.batch_size, self.num_balls
        self._p = torch.zeros(batch_size, 2)
        self._balls = torch.zeros(batch_size, n, 2)
        self._task = torch.zeros(batch_size, n)
        self._layout = torch.zeros(batch_size, 1)
        self.observation_spec = Composite(
            spoon=Bounded(-1.0, 1.0, shape=(*b, 2)),
            balls=Bounded(-1.0, 1.0, shape=(*b, n, 2)),
            ball_mask=Binary(n=n, shape=(*b, n), dtype=torch.bool),
            in_spoon=Binary(n=n, shape=(*b, n), dtype=torch.bool),
            task=Bounded(0.0, 1.0, shape=(*b, n)),
            sim_params=Composite(layout_seed=Unbounded(shape=(*b, 1)), shape=b),
            shape=b,
        )
        self.action_spec = Bounded(-1.0, 1.0, shape=(*b, 2))
        self.reward_spec = Unbounded(shape=(*b, 1))

    @staticmethod
    def reward_fn(next_td: TensorDictBase, task: torch.Tensor) -> torch.Tensor:
        """Number of good balls (task 1) caught: sum_i in_spoon_i * task_i, shape (..., 1)."""
        caught = next_td.get("in_spoon") & next_td.get("ball_mask")
        return (caught.to(task.dtype) * task).sum(-1, keepdim=True)

    def _obs(self):
        d = (self._balls - self._p.unsqueeze(1)).norm(dim=-1)
        return {
            "spoon": self._p.clone(),
            "balls": self._balls.clone(),
            "ball_mask": torch.ones(self._task.shape, dtype=torch.bool),
            "in_spoon": d < self.catch_radius,
            "task": self._task.clone(),
            "sim_params": {"layout_seed": self._layout.clone()},
        }

    def _draw_layout(self, n_rows: int) -> torch.Tensor:
        """Balls uniform in [-0.9, 0.9]^2, rejecting overlaps and the start's neighbourhood."""
        out = torch.zeros(n_rows, self.num_balls, 2)
        gap = 2.0 * self.catch_radius
        for r in range(n_rows):
            placed, tries = [], 0
            while len(placed) < self.num_balls:
                tries += 1
                if tries > 20000:
                    raise ValueError(f"cannot place {self.num_balls} balls {gap:.2f} apart in the square: "
                                     "use fewer balls or a smaller catch_radius")
                if tries % 2000 == 0:
                    placed = []  # jammed: start this layout again
                c = (torch.rand(2, generator=self.rng) * 2.0 - 1.0) * 0.9
                if c.norm() < gap or any((c - q).norm() < gap for q in placed):
                    continue
                placed.append(c)
            out[r] = torch.stack(placed)
        return out

    def _reset(self, tensordict: TensorDictBase | None) -> TensorDictBase:
        rows = self._reset_rows(tensordict)
        n = int(rows.sum())
        if n:
            self._p[rows] = 0.0
            self._balls[rows] = self._draw_layout(n)
            order = torch.rand(n, self.num_balls, generator=self.rng).argsort(-1)
            task = torch.zeros(n, self.num_balls)
            task.scatter_(1, order[:, : self.num_good], 1.0)
            self._task[rows] = task
            self._layout[rows] = torch.randint(0, 2**30, (n, 1), generator=self.rng).float()
            self._t[rows] = 0
        out = TensorDict(self._obs(), batch_size=self.batch_size)
        out.update(self.full_done_spec.zero())
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        a = tensordict.get("action").clamp(-1.0, 1.0)
        self._p = (self._p + self.step_size * a).clamp(-1.0, 1.0)
        self._t += 1
        out = TensorDict(self._obs(), batch_size=self.batch_size)
        out.set("reward", self.reward_fn(out, out.get("task")))
        out.update(self._done_flags())
        return out
