"""The 2D scooping benchmarks' env: a batched TorchRL env over a 2D simulator pool.

One env holds B scenes. Every episode draws its simulator (the paper's z:
gravity, stiffness, density ratios, spoon shape, resolution, solver) from a
:class:`~torchrl_fluid.envs.distribution.SimulatorDistribution` with the env's
torch Generator, so a seed fixes the whole sequence of episodes. Tasks
subclass it and define only the task draw, the reward function and the
episode metric.

Tensordict entries (B is the batch size, N the ball slots):

========================  ==================  =========================================
key                       shape               meaning
========================  ==================  =========================================
``velocity``              (B, 2, H, W)        water velocity on the observation grid
                                              (row 0 = floor), any solver/resolution
``spoon``                 (B, 6)              q: x, y, angle, vx, vy, angular velocity
``balls``                 (B, N, 6)           c: the same per ball; empty slots zero
``ball_mask``             (B, N) bool         slot holds a ball
``in_spoon``              (B, N) bool         ball centre inside the spoon's bowl
``task``                  (B, N) float        1 good ball, 0 bad (or absent)
``step_count``            (B, 1) int64        control steps since reset
``diverged``              (B, 1) bool         the scene blew up and was frozen
``sim_params``            (B, ...)            the drawn z (not meant as policy input):
                                              gravity, stiffness, density_ratio,
                                              ball_radius, spoon_shape, resolution,
                                              solver (index), pool_box
``action``                (B, 3) in [-1, 1]   spoon acceleration, scaled to Table 9
``reward``                (B, 1)              the task's reward (a pure function)
``done``/``terminated``/  (B, 1) bool         episodes end by truncation: after
``truncated``                                 ``max_steps`` or a divergence
========================  ==================  =========================================
"""
from __future__ import annotations

from typing import Callable

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded

from ..sim import DEFAULT_OBSERVATION_GRID, SimState2D, SimulatorPool2D, check_command
from .common import FluidEnvBase, check_batch_and_steps
from .distribution import SimulatorDistribution


class FluidScoopEnv2D(FluidEnvBase):
    """Batched 2D scooping env: water, balls and a spoon driven by accelerations.

    Resets, seeding, the task's set/draw, steps, divergences and rendering are
    :class:`~torchrl_fluid.envs.common.FluidEnvBase`'s; this class adds the 2D
    specs, the spoon's action scaling and the observation.

    Args:
        batch_size: number of scenes B simulated together.
        num_balls: balls per scene (all slots are filled).
        distribution: the per-episode simulator draw (a SimulatorDistribution
            or a mapping of its fields); default: the paper's training ranges
            at resolution 128 with the MPM solver.
        obs_grid: (rows, columns) of the ``velocity`` observation.
        max_steps: control steps per episode (Table 9: 150 of 0.012 s).
        seed: seeds the env's torch Generator (parameters, layouts, tasks).
        solver_kwargs: per-solver config overrides, e.g. ``{"mpm": {"water_depth": 0.3}}``.
        device: where the tensordicts live (the simulation runs where Taichi
            was initialised).
    """

    #: The task's pure reward function ``reward_fn(next_td, task) -> (..., 1)``.
    reward_fn: Callable[[TensorDictBase, torch.Tensor | None], torch.Tensor]
    #: The policy inputs the gymnasium face observes; what its action holds.
    gym_keys = ("velocity", "spoon", "balls", "ball_mask", "in_spoon", "task")
    action_doc = "spoon acceleration x, y, angle in [-1, 1]"

    def __init__(
        self,
        batch_size: int = 1,
        *,
        num_balls: int,
        distribution: SimulatorDistribution | dict | None = None,
        obs_grid: tuple[int, int] = DEFAULT_OBSERVATION_GRID,
        max_steps: int = 150,
        seed: int | None = None,
        solver_kwargs: dict | None = None,
        device: str | torch.device = "cpu",
    ):
        check_batch_and_steps(batch_size, max_steps)
        obs_grid = tuple(int(v) for v in obs_grid)
        if len(obs_grid) != 2 or min(obs_grid) < 4:
            raise ValueError(f"obs_grid must be two ints >= 4 (rows, columns); got {obs_grid}")
        super().__init__(batch_size, max_steps=max_steps, seed=seed, device=device)
        self.distribution = SimulatorDistribution.from_config(distribution)
        self.num_balls = int(num_balls)
        self.obs_grid = obs_grid
        self.pool = SimulatorPool2D(self.distribution.variants, batch_size, self.num_balls,
                                    obs_grid=obs_grid, solver_kwargs=solver_kwargs)
        lo, hi = self.pool.acceleration_bounds
        self._accel_lo = torch.tensor(lo, dtype=torch.float32)
        self._accel_hi = torch.tensor(hi, dtype=torch.float32)
        B, N = batch_size, self.num_balls
        self._task = torch.zeros(B, N)
        self._sim_params = self._empty_sim_params()
        self._make_specs()

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        B, N = self.batch_size[0], self.num_balls
        H, W = self.obs_grid
        n_solvers = len(self.distribution.solvers)
        self.observation_spec = Composite(
            velocity=Unbounded((B, 2, H, W), dtype=torch.float32),
            spoon=Unbounded((B, 6), dtype=torch.float32),
            balls=Unbounded((B, N, 6), dtype=torch.float32),
            ball_mask=Binary(n=N, shape=(B, N), dtype=torch.bool),
            in_spoon=Binary(n=N, shape=(B, N), dtype=torch.bool),
            task=Bounded(0.0, 1.0, (B, N), dtype=torch.float32),
            step_count=Bounded(0, self.max_steps, (B, 1), dtype=torch.int64),
            diverged=Binary(n=1, shape=(B, 1), dtype=torch.bool),
            sim_params=Composite(
                gravity=Unbounded((B,), dtype=torch.float32),
                stiffness=Unbounded((B,), dtype=torch.float32),
                density_ratio=Unbounded((B, N), dtype=torch.float32),
                ball_radius=Unbounded((B, N), dtype=torch.float32),
                spoon_shape=Unbounded((B, 5), dtype=torch.float32),
                resolution=Unbounded((B,), dtype=torch.int64),
                solver=Categorical(n_solvers, (B,), dtype=torch.int64),
                pool_box=Unbounded((B, 4), dtype=torch.float32),
                shape=(B,),
            ),
            shape=(B,),
        )
        self.action_spec = Bounded(-1.0, 1.0, (B, 3), dtype=torch.float32)
        self.reward_spec = Unbounded((B, 1), dtype=torch.float32)
        self.done_spec = Composite(
            done=Categorical(2, (B, 1), dtype=torch.bool),
            terminated=Categorical(2, (B, 1), dtype=torch.bool),
            truncated=Categorical(2, (B, 1), dtype=torch.bool),
            shape=(B,),
        )

    def _empty_sim_params(self) -> TensorDict:
        B, N = self.batch_size[0], self.num_balls
        return TensorDict(
            gravity=torch.zeros(B), stiffness=torch.zeros(B), density_ratio=torch.zeros(B, N),
            ball_radius=torch.zeros(B, N), spoon_shape=torch.zeros(B, 5),
            resolution=torch.zeros(B, dtype=torch.int64), solver=torch.zeros(B, dtype=torch.int64),
            pool_box=torch.zeros(B, 4), batch_size=[B],
        )

    # ------------------------------------------------------------------ tasks
    def draw_task(self, n: int, ball_mask: torch.Tensor) -> torch.Tensor:
        """(n, N) labels for new episodes; subclasses override (default: every ball good)."""
        return ball_mask.float()

    def set_task(self, task: torch.Tensor | None) -> None:
        """Fix the task of every future episode: (N,) or (B, N) labels, 1 good 0 bad; None draws again."""
        super().set_task(task)

    def _check_task(self, task: torch.Tensor, n: int) -> torch.Tensor:
        N = self.num_balls
        if task.dim() == 1:
            task = task.expand(n, -1)
        if tuple(task.shape) != (n, N):
            raise ValueError(f"task must have shape ({N},) or ({n}, {N}) (one label per ball slot); got {tuple(task.shape)}")
        if not torch.isfinite(task).all() or not bool(((task == 0) | (task == 1)).all()):
            raise ValueError(f"task labels must be 0 (bad) or 1 (good); got {task.unique().tolist()}")
        self.validate_task(task)
        return task.clone()

    # ------------------------------------------------------------------ reset
    def _store_reset(self, ids: torch.Tensor, params, variant: torch.Tensor, tensordict: TensorDictBase | None) -> None:
        """The reset scenes' task (drawn after their layout) and their drawn z in ``sim_params``."""
        n = int(ids.numel())
        present = self.pool.state(grid=False).ball_mask[ids]
        task = self._chosen_task(ids, tensordict, lambda: self.draw_task(n, present))
        self._task[ids] = task * present
        sp = self._sim_params
        sp["gravity"][ids] = params.gravity
        sp["stiffness"][ids] = params.stiffness
        sp["density_ratio"][ids] = params.density_ratio
        sp["ball_radius"][ids] = params.ball_radius
        sp["spoon_shape"][ids] = params.spoon_shape
        sp["resolution"][ids] = self.pool.resolution()[ids]
        solver_names = self.distribution.solvers
        solver_idx = torch.tensor([solver_names.index(self.pool.variants[int(v)][0]) for v in variant], dtype=torch.int64)
        sp["solver"][ids] = solver_idx
        sp["pool_box"][ids] = self.pool.pool_box()[ids]

    # ------------------------------------------------------------------- step
    def _command(self, action) -> torch.Tensor:
        action = self._check_action(action)
        return self._accel_lo + (action + 1.0) * 0.5 * (self._accel_hi - self._accel_lo)

    def _check_action(self, action) -> torch.Tensor:
        return check_command(action, self.batch_size[0], ((-1.0,) * 3, (1.0,) * 3), what="action",
                             columns="[ax, ay, a_angle] in [-1, 1]")

    # ------------------------------------------------------------ observation
    def _observation(self, state: SimState2D) -> TensorDict:
        B = self.batch_size[0]
        alive = ~state.diverged
        in_spoon = state.in_spoon & alive[:, None]
        td = TensorDict(
            velocity=state.grid_velocity,
            spoon=state.spoon.float(),
            balls=state.balls.float(),
            ball_mask=state.ball_mask.clone(),
            in_spoon=in_spoon,
            task=self._task.clone(),
            step_count=self._step_count.clone(),
            diverged=state.diverged.reshape(B, 1).clone(),
            sim_params=self._sim_params.clone(),
            batch_size=[B],
            device=self.device,
        )
        return td

    # -------------------------------------------------------------- rendering
    def render(self, scene: int = 0, size: int = 384):
        """An (H, W, 3) uint8 numpy frame of one scene (water, balls, spoon)."""
        return super().render(scene, size=size)

    # ----------------------------------------------------------------- metric
    def scooped(self, td: TensorDictBase) -> torch.Tensor:
        """(B, N) bool: ball in the spoon with its bottom above the still-water level."""
        balls = td.get("balls")
        radius = td.get(("sim_params", "ball_radius"))
        level = td.get(("sim_params", "pool_box"))[..., 3:4]
        return td.get("in_spoon") & td.get("ball_mask") & (balls[..., 1] - radius > level)
