"""The shared base of the 3D spout benchmarks: a batched TorchRL env over a 3D simulator pool.

B scenes of :class:`~torchrl_fluid.sim.MPMSimulator3D` (one simulator per
drawn resolution, :class:`~torchrl_fluid.sim.SimulatorPool3D`): two water
spouts below, balls in the air. Resets, seeding, the task's set/draw, steps,
divergences and rendering are :class:`~torchrl_fluid.envs.common.FluidEnvBase`'s;
this class adds the 3D specs, the spouts' action scaling and the observation.
Tasks subclass it (:class:`~torchrl_fluid.envs.balance.Balance3D`).

Tensordict entries (B scenes, N ball slots, S = 2 spouts, K note keys):

========================  ======================  ==========================================
key                       shape                   meaning
========================  ======================  ==========================================
``velocity``              (B, 3, X, Y, Z)         water velocity on the observation grid
                                                  (default 20x12x8), any resolution
``spouts``                (B, S, 7)               q = (x_X, x_Z, w_XY), their velocities,
                                                  out-flux (SimState3D.spouts)
``balls``                 (B, N, 13)              position, quaternion, velocity, angular
                                                  velocity per ball; empty slots zero
``ball_mask``             (B, N) bool             slot holds a ball
``contacts``              (B, N, 5) bool          touched a wall / ball / cuboid face /
                                                  strainer / key in the last control step
``in_cuboid``             (B, N) bool             centre inside the scene's cuboid region,
                                                  whether or not its faces bounce
``key_hits``              (B, K, N) int64         hits of key k by ball n in the last step
                                                  (only in scenes with keys, K > 0)
``key_hit_time``          (B, K, N)               simulated time of the first such hit
                                                  (only with keys)
``time``                  (B, 1)                  simulated seconds since reset
``step_count``            (B, 1) int64            control steps since reset
``diverged``              (B, 1) bool             the scene blew up and was frozen
task entries              (B, ...)                the task's own (Balance3D: ``ball_target``)
``sim_params``            (B, ...)                the drawn z (not meant as policy input):
                                                  gravity, stiffness, jet_speed,
                                                  density_ratio, ball_radius, resolution,
                                                  cuboid (B, 6), cuboid_enabled
``action``                (B, S * 4) in [-1, 1]   per spout: accelerations of (x_X, x_Z,
                                                  w_XY) scaled to Table 10, out-flux
                                                  (-1 -> 0, 1 -> 1); (B, S, 4) accepted
``reward``                (B, 1)                  the task's reward (a pure function)
``done``/``terminated``/  (B, 1) bool             episodes end by truncation: after
``truncated``                                     ``max_steps`` or a divergence
========================  ======================  ==========================================
"""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Composite, Unbounded

from ..sim import DEFAULT_OBSERVATION_GRID_3D, MPM3DConfig, SimState3D, SimulatorPool3D
from ..sim.core.commands import checked_command
from .common import FluidEnvBase, check_batch_and_steps
from .distribution3d import SimulatorDistribution3D

_POOL_KEYS = ("resolution", "batch_size", "max_balls", "on_divergence")


class FluidSpoutEnv3D(FluidEnvBase):
    """Batched 3D env: two water spouts driven by accelerations and out-flux push balls.

    Args:
        batch_size: scenes B.
        num_balls: balls per scene (every slot filled).
        distribution: the per-episode simulator draw (a SimulatorDistribution3D
            or a mapping of its fields); default: resolutions (80, 100, 120)
            and the ranges of :mod:`.distribution3d`.
        obs_grid: (x, y, z) cells of the ``velocity`` observation.
        max_steps: control steps per episode.
        seed: seeds the env's generator (parameters, layouts, tasks).
        sim_kwargs: other :class:`~torchrl_fluid.sim.MPM3DConfig` fields shared by
            every simulator (e.g. ``domain``, ``keys``, ``strainer_height``,
            ``max_jet_speed``); not resolution, batch_size, max_balls, on_divergence.
        device: where the tensordicts live.
    """

    #: The policy inputs the gymnasium face observes (subclasses add their task's); what its action holds.
    gym_keys = ("velocity", "spouts", "balls", "ball_mask", "in_cuboid")
    action_doc = "per spout a_X, a_Z, a_w, flux in [-1, 1]"

    def __init__(
        self,
        batch_size: int = 1,
        *,
        num_balls: int = 3,
        distribution: SimulatorDistribution3D | dict | None = None,
        obs_grid: tuple[int, int, int] = DEFAULT_OBSERVATION_GRID_3D,
        max_steps: int = 1000,
        seed: int | None = None,
        sim_kwargs: dict | None = None,
        device: str | torch.device = "cpu",
    ):
        check_batch_and_steps(batch_size, max_steps)
        try:
            obs_grid = tuple(int(v) for v in obs_grid)
        except (TypeError, ValueError):
            raise ValueError(f"obs_grid must be three ints >= 2 (cells along x, y, z); got {obs_grid!r}") from None
        if len(obs_grid) != 3 or min(obs_grid) < 2:
            raise ValueError(f"obs_grid must be three ints >= 2 (cells along x, y, z); got {obs_grid}")
        if not isinstance(num_balls, int) or isinstance(num_balls, bool) or not 1 <= num_balls <= 16:
            raise ValueError(f"num_balls must be an int in [1, 16]; got {num_balls!r}")
        sim_kwargs = dict(sim_kwargs or {})
        bad = sorted(set(sim_kwargs) & set(_POOL_KEYS))
        if bad:
            raise ValueError(f"sim_kwargs must not set {bad}: the env sets them (resolution: use distribution)")
        super().__init__(batch_size, max_steps=max_steps, seed=seed, device=device)
        self.distribution = SimulatorDistribution3D.from_config(distribution)
        self.num_balls = num_balls
        self.obs_grid = obs_grid
        # every check that needs no simulator runs before the (slow) first build of the pool
        cfg = MPM3DConfig(resolution=self.distribution.resolutions[0], batch_size=batch_size, max_balls=num_balls,
                          **sim_kwargs).validate()
        self.distribution.check_time_step_bounds(cfg)
        self._check_options(cfg)
        self.pool = SimulatorPool3D(self.distribution.resolutions, batch_size, num_balls, obs_grid=obs_grid,
                                    config_kwargs=sim_kwargs)
        self.num_spouts, self.num_keys = self.pool.num_spouts, self.pool.num_keys
        lo, hi = self.pool.acceleration_bounds
        self._accel_lo = torch.tensor(lo, dtype=torch.float32)
        self._accel_hi = torch.tensor(hi, dtype=torch.float32)
        B, N = batch_size, num_balls
        self._sim_params = TensorDict(
            gravity=torch.zeros(B), stiffness=torch.zeros(B), jet_speed=torch.zeros(B),
            density_ratio=torch.zeros(B, N), ball_radius=torch.zeros(B, N),
            resolution=torch.zeros(B, dtype=torch.int64), cuboid=torch.zeros(B, 6),
            cuboid_enabled=torch.zeros(B, dtype=torch.bool), batch_size=[B],
        )
        self._make_specs()

    def _check_options(self, cfg: MPM3DConfig) -> None:
        """Subclass hook: check the task's options against the (first) simulator's config, before it is built."""

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        B, N, S, K = self.batch_size[0], self.num_balls, self.num_spouts, self.num_keys
        X, Y, Z = self.obs_grid
        obs = dict(
            velocity=Unbounded((B, 3, X, Y, Z), dtype=torch.float32),
            spouts=Unbounded((B, S, 7), dtype=torch.float32),
            balls=Unbounded((B, N, 13), dtype=torch.float32),
            ball_mask=Binary(n=N, shape=(B, N), dtype=torch.bool),
            contacts=Binary(n=5, shape=(B, N, 5), dtype=torch.bool),
            in_cuboid=Binary(n=N, shape=(B, N), dtype=torch.bool),
            time=Unbounded((B, 1), dtype=torch.float32),
            step_count=Bounded(0, self.max_steps, (B, 1), dtype=torch.int64),
            diverged=Binary(n=1, shape=(B, 1), dtype=torch.bool),
            sim_params=Composite(
                gravity=Unbounded((B,), dtype=torch.float32),
                stiffness=Unbounded((B,), dtype=torch.float32),
                jet_speed=Unbounded((B,), dtype=torch.float32),
                density_ratio=Unbounded((B, N), dtype=torch.float32),
                ball_radius=Unbounded((B, N), dtype=torch.float32),
                resolution=Unbounded((B,), dtype=torch.int64),
                cuboid=Unbounded((B, 6), dtype=torch.float32),
                cuboid_enabled=Binary(n=B, shape=(B,), dtype=torch.bool),
                shape=(B,),
            ),
        )
        if K:
            obs["key_hits"] = Unbounded((B, K, N), dtype=torch.int64)
            obs["key_hit_time"] = Unbounded((B, K, N), dtype=torch.float32)
        obs.update(self._task_specs())
        self.observation_spec = Composite(**obs, shape=(B,))
        self.action_spec = Bounded(-1.0, 1.0, (B, S * 4), dtype=torch.float32)
        self.reward_spec = Unbounded((B, 1), dtype=torch.float32)
        self.done_spec = self._done_spec()

    def _task_specs(self) -> dict:
        """Subclass hook: specs of the task's own observation entries (none by default)."""
        return {}

    # ------------------------------------------------------------------ reset
    def _store_reset(self, ids: torch.Tensor, params, variant: torch.Tensor, tensordict: TensorDictBase | None) -> None:
        """The reset scenes' drawn z in ``sim_params``."""
        n = int(ids.numel())
        sp = self._sim_params
        for key in ("gravity", "stiffness", "jet_speed", "density_ratio", "ball_radius"):
            sp[key][ids] = getattr(params, key).float()
        sp["resolution"][ids] = self.pool.resolution()[ids]
        sp["cuboid"][ids] = params.cuboid.float() if params.cuboid is not None else torch.zeros(n, 6)
        enabled = params.cuboid_enabled if params.cuboid_enabled is not None else torch.full((n,), params.cuboid is not None)
        sp["cuboid_enabled"][ids] = enabled.bool()

    # ------------------------------------------------------------------- step
    def _command(self, action) -> torch.Tensor:
        """(B, S, 4) simulator command: Table 10 accelerations and the out-flux in [0, 1]."""
        B, S = self.batch_size[0], self.num_spouts
        a = self._check_action(action).reshape(B, S, 4)
        accel = self._accel_lo + (a[..., :3] + 1.0) * 0.5 * (self._accel_hi - self._accel_lo)
        flux = (a[..., 3:] + 1.0) * 0.5
        return torch.cat([accel, flux], -1).contiguous()

    def _check_action(self, action) -> torch.Tensor:
        """(B, S * 4) float32 in [-1, 1] (clipped); ValueError for a wrong shape, dtype or NaN/inf."""
        B, S = self.batch_size[0], self.num_spouts
        if isinstance(action, torch.Tensor) and tuple(action.shape) == (B, S, 4):
            action = action.reshape(B, S * 4)
        action = checked_command(action, (B, S * 4), "action",
                                 f"(scenes, {S} spouts x [a_X, a_Z, a_w, flux] in [-1, 1]); (B, {S}, 4) is accepted too")
        return action.clamp(-1.0, 1.0)

    # ------------------------------------------------------------ observation
    def in_region(self, balls: torch.Tensor, ball_mask: torch.Tensor) -> torch.Tensor:
        """(B, N) bool: ball centre strictly inside its scene's cuboid region (faces on or off)."""
        cub = self._sim_params["cuboid"]
        pos = balls[..., :3]
        has = (cub[:, 3:] > cub[:, :3]).all(-1)
        inside = ((pos > cub[:, None, :3]) & (pos < cub[:, None, 3:])).all(-1)
        return inside & ball_mask & has[:, None]

    def _observation(self, state: SimState3D) -> TensorDict:
        B = self.batch_size[0]
        alive = ~state.diverged
        mask = state.ball_mask.clone()
        balls = state.balls.float()
        td = TensorDict(
            velocity=state.grid_velocity,
            spouts=state.spouts.float(),
            balls=balls,
            ball_mask=mask,
            contacts=state.contacts.clone() & alive[:, None, None],
            in_cuboid=self.in_region(balls, mask) & alive[:, None],
            time=state.time.float().reshape(B, 1),
            step_count=self._step_count.clone(),
            diverged=state.diverged.reshape(B, 1).clone(),
            sim_params=self._sim_params.clone(),
            batch_size=[B],
            device=self.device,
        )
        if self.num_keys:
            td.set("key_hits", state.key_hits.long())
            td.set("key_hit_time", state.key_hit_time.float())
        td.update(self._task_entries())
        return td

    def _task_entries(self) -> dict:
        """Subclass hook: the task's own observation entries (none by default)."""
        return {}
