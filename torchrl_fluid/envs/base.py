"""The shared base of the 2D scooping benchmarks: a batched TorchRL env over a simulator pool.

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

import logging
from typing import Callable

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from ..sim import DEFAULT_OBSERVATION_GRID, DIVERGENCE_REASONS, SimState2D, SimulatorPool2D, check_command
from .distribution import SimulatorDistribution

logger = logging.getLogger("torchrl_fluid.envs")


class FluidScoopEnv2D(EnvBase):
    """Batched 2D scooping env: water, balls and a spoon driven by accelerations.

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
        if not isinstance(batch_size, int) or isinstance(batch_size, bool) or batch_size < 1:
            raise ValueError(f"batch_size must be an int >= 1; got {batch_size!r}")
        if not isinstance(max_steps, int) or max_steps < 1:
            raise ValueError(f"max_steps must be an int >= 1; got {max_steps!r}")
        obs_grid = tuple(int(v) for v in obs_grid)
        if len(obs_grid) != 2 or min(obs_grid) < 4:
            raise ValueError(f"obs_grid must be two ints >= 4 (rows, columns); got {obs_grid}")
        super().__init__(device=device, batch_size=torch.Size([batch_size]))
        self.distribution = SimulatorDistribution.from_config(distribution)
        self.num_balls = int(num_balls)
        self.max_steps = max_steps
        self.obs_grid = obs_grid
        self.pool = SimulatorPool2D(self.distribution.variants, batch_size, self.num_balls,
                                    obs_grid=obs_grid, solver_kwargs=solver_kwargs)
        lo, hi = self.pool.acceleration_bounds
        self._accel_lo = torch.tensor(lo, dtype=torch.float32)
        self._accel_hi = torch.tensor(hi, dtype=torch.float32)
        self._generator = torch.Generator()
        self._generator.manual_seed(int(torch.empty((), dtype=torch.int64).random_().item()) if seed is None else int(seed))
        self._fixed_task: torch.Tensor | None = None
        self._next_simulators = None
        B, N = batch_size, self.num_balls
        self._task = torch.zeros(B, N)
        self._step_count = torch.zeros(B, 1, dtype=torch.int64)
        self._sim_params = self._empty_sim_params()
        self.divergences: list[dict] = []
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

    def set_next_simulators(self, params, variant: torch.Tensor | None = None) -> None:
        """Use these SceneParams2D (one per scene being reset) at the next reset instead of a draw.

        ``variant`` indexes :attr:`distribution.variants` (default: the first).
        The evaluation protocol uses it to replay the same unseen simulators.
        """
        variant = torch.zeros(params.n, dtype=torch.long) if variant is None else torch.as_tensor(variant).long().reshape(-1)
        if variant.numel() != params.n:
            raise ValueError(f"variant must have one entry per simulator ({params.n}); got {variant.numel()}")
        self._next_simulators = (params, variant)

    # ------------------------------------------------------------------ tasks
    def draw_task(self, n: int, ball_mask: torch.Tensor) -> torch.Tensor:
        """(n, N) labels for new episodes; subclasses override (default: every ball good)."""
        return ball_mask.float()

    def set_task(self, task: torch.Tensor | None) -> None:
        """Fix the task of every future episode: (N,) or (B, N) labels, 1 good 0 bad; None draws again."""
        if task is None:
            self._fixed_task = None
            return
        self._fixed_task = self._check_task(torch.as_tensor(task, dtype=torch.float32), self.batch_size[0])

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

    def validate_task(self, task: torch.Tensor) -> None:
        """Subclass hook: raise ValueError for tasks the benchmark does not allow."""

    # ------------------------------------------------------------------ reset
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        B = self.batch_size[0]
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(B).bool()
        else:
            mask = torch.ones(B, dtype=torch.bool)
        ids = torch.nonzero(mask).flatten()
        n = int(ids.numel())
        if n:
            if self._next_simulators is not None:
                params, variant = self._next_simulators
                self._next_simulators = None
                if params.n != n:
                    raise ValueError(f"set_next_simulators gave {params.n} simulators but {n} scenes are being reset")
            else:
                params, variant = self.distribution.sample(n, self.num_balls, self.num_balls, generator=self._generator)
            self.pool.reset(params, variant, env_ids=ids, generator=self._generator)
            realised = self.pool.state(grid=False)
            present = realised.ball_mask[ids]
            user_task = tensordict.get("task", None) if tensordict is not None else None
            if user_task is not None:
                task = self._check_task(user_task.reshape(B, -1)[ids].float(), n)
            elif self._fixed_task is not None:
                task = self._fixed_task[ids]
            else:
                task = self.draw_task(n, present)
            self._task[ids] = task * present
            self._step_count[ids] = 0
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
        out = self._observation(self.pool.state(grid=True))
        out.update(self.full_done_spec.zero())
        return out

    # ------------------------------------------------------------------- step
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = self._check_action(tensordict.get("action"))
        command = self._accel_lo + (action + 1.0) * 0.5 * (self._accel_hi - self._accel_lo)
        self.pool.step(command)
        state = self.pool.state(grid=True)
        self._step_count += 1
        out = self._observation(state)
        diverged = state.diverged.reshape(-1, 1)
        if diverged.any():
            self._log_divergence(torch.nonzero(diverged.flatten()).flatten().tolist())
        reward = self.reward_fn(out, None)
        truncated = (self._step_count >= self.max_steps) | diverged
        terminated = torch.zeros_like(truncated)
        out.set("reward", reward)
        out.set("terminated", terminated)
        out.set("truncated", truncated)
        out.set("done", terminated | truncated)
        return out

    def _check_action(self, action) -> torch.Tensor:
        return check_command(action, self.batch_size[0], ((-1.0,) * 3, (1.0,) * 3), what="action",
                             columns="[ax, ay, a_angle] in [-1, 1]")

    def _log_divergence(self, scenes: list[int]) -> None:
        for b in scenes:
            sim = self.pool.simulator(b)
            code = int(sim.diverged.to_torch()[b])
            record = {"scene": b, "step": int(self._step_count[b]), "reason": DIVERGENCE_REASONS.get(code, "unknown"),
                      "parameters": self.pool.scene_parameters(b)}
            self.divergences.append(record)
            logger.warning("scene %d diverged at step %d (%s); its episode ends (truncated). Parameters: %s",
                           b, record["step"], record["reason"], record["parameters"])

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

    # ---------------------------------------------------------------- seeding
    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        self._generator.manual_seed(int(seed))

    # -------------------------------------------------------------- rendering
    def render(self, scene: int = 0, size: int = 384):
        """An (H, W, 3) uint8 numpy frame of one scene (water, balls, spoon)."""
        B = self.batch_size[0]
        if not 0 <= int(scene) < B:
            raise ValueError(f"scene must lie in [0, {B - 1}]; got {scene}")
        frame = self.pool.render(int(scene), size=size)
        return frame.cpu().numpy() if isinstance(frame, torch.Tensor) else frame

    # ----------------------------------------------------------------- metric
    def scooped(self, td: TensorDictBase) -> torch.Tensor:
        """(B, N) bool: ball in the spoon with its bottom above the still-water level."""
        balls = td.get("balls")
        radius = td.get(("sim_params", "ball_radius"))
        level = td.get(("sim_params", "pool_box"))[..., 3:4]
        return td.get("in_spoon") & td.get("ball_mask") & (balls[..., 1] - radius > level)

    def episode_metric(self, td: TensorDictBase) -> torch.Tensor:
        """(B,) the benchmark's score of a final state (subclasses define it)."""
        raise NotImplementedError

    @property
    def metric_name(self) -> str:
        raise NotImplementedError
