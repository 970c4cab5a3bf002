"""What the 2D solvers share outside their fluid: the config, body fields and their reset, the state.

:class:`Scenes2D` is the base of :class:`~torchrl_fluid.sim.mpm2d.MPMSimulator2D`
and :class:`~torchrl_fluid.sim.sph2d.SPHSimulator2D`, and :class:`Scene2DConfig`
the base of their configs. The tank, the balls and the spoon are the same on
both (the rigid funcs are in :mod:`.rigid2d`), so their settings, Taichi fields,
reset, the spoon command and the :class:`SimState2D` read out of them are
written once, here. A solver adds its fluid's settings, fields and kernels and
fills in three hooks:

* ``_advance(n_steps)``: run the control steps (see :class:`.batching.BatchedScenes`);
* ``_fluid_mass()``: (B,) water mass in the tank, for :class:`SimState2D`;
* ``_solver_parameters(b)``: the solver's own entries of :meth:`scene_parameters`.
"""

from dataclasses import asdict, dataclass

import taichi as ti
import torch

from . import layout as _layout
from ..core.batching import BatchedScenes, check_command
from .params import SceneParams2D, VALID_RANGES
from .rigid import RigidBodies2D
from ..core.runtime import ensure_taichi
from .spoon import balls_in_spoon
from .state import SimState2D


# Table 9 of the paper: bounds on the spoon's pose, velocity and acceleration (x, y, angle).
TABLE9_POSITION_BOUNDS = ((0.0, 0.0, -3.0), (1.0, 1.0, 3.0))
TABLE9_VELOCITY_BOUNDS = ((-4.0, -4.0, -12.0), (4.0, 4.0, 12.0))
TABLE9_ACCELERATION_BOUNDS = ((-50.0, -50.0, -150.0), (50.0, 50.0, 150.0))

RESOLUTION_RANGE = (32, 1024)


def need(cond: bool, msg: str) -> None:
    """Raise ValueError(msg) unless ``cond``: one line per checked setting."""
    if not cond:
        raise ValueError(msg)


@dataclass
class Scene2DConfig:
    """The settings every 2D solver shares: the tank, the spoon's bounds, the time step's limits.

    What these fix is fixed per simulator (field sizes, substep counts); all
    else is per scene, see SceneParams2D.

    Attributes:
        resolution: grid cells per side of the unit tank (paper: 128-192 for
            training, 512 for test; valid 32-1024).
        batch_size: number of independent scenes.
        max_balls: ball slots per scene (a scene uses ``num_balls`` of them).
        water_depth: height of the initial pool, as a fraction of the tank.
        particles_per_cell: particles per cell along each axis (2 gives 4 per
            cell); the particle count follows resolution.
        control_dt: seconds per control step (paper: 0.012).
        cfl: Courant number of the time step (see the solver's config).
        max_stiffness, max_gravity: the largest values a scene may use; the
            substep count is sized for them, so every scene's trajectory is
            independent of its batch mates.
        spoon_*_bounds: (low, high) for (x, y, angle) of the spoon's pose,
            velocity and acceleration (Table 9 of the paper).
        restitution, friction: of rigid contacts.
        arch: Taichi arch when this simulator starts the runtime.
        on_divergence: ``"raise"`` a SimulationDiverged error, or ``"flag"``
            the scene (it freezes; ``state().diverged`` says so; reset revives it).
        boundary_cells: wall thickness in cells; the tank's faces sit where
            :func:`layout.tank_walls` puts them, the same on both solvers.
    """

    resolution: int = 128
    batch_size: int = 1
    max_balls: int = 6
    water_depth: float = 0.3
    particles_per_cell: int = 2
    control_dt: float = 0.012
    cfl: float = 0.5
    max_stiffness: float = 1000.0
    max_gravity: float = 100.0
    spoon_position_bounds: tuple = TABLE9_POSITION_BOUNDS
    spoon_velocity_bounds: tuple = TABLE9_VELOCITY_BOUNDS
    spoon_acceleration_bounds: tuple = TABLE9_ACCELERATION_BOUNDS
    restitution: float = 0.1
    friction: float = 0.5
    arch: str = "cpu"
    on_divergence: str = "raise"
    boundary_cells: int = 3

    resolution_hint = "paper: 128-192 train, 512 test"

    def validate(self) -> "Scene2DConfig":
        """Check the shared settings (a solver's config checks its own after); returns self."""
        lo, hi = RESOLUTION_RANGE
        need(isinstance(self.resolution, int) and lo <= self.resolution <= hi,
             f"resolution must be an int in [{lo}, {hi}] ({self.resolution_hint}); got {self.resolution!r}")
        need(isinstance(self.batch_size, int) and self.batch_size >= 1, f"batch_size must be an int >= 1; got {self.batch_size!r}")
        need(isinstance(self.max_balls, int) and 0 <= self.max_balls <= 32, f"max_balls must be an int in [0, 32]; got {self.max_balls!r}")
        need(0.0 <= self.water_depth <= 0.8, f"water_depth must lie in [0, 0.8] (0 is an empty tank); got {self.water_depth}")
        need(0.0 < self.control_dt <= 0.1, f"control_dt must lie in (0, 0.1] seconds; got {self.control_dt}")
        s_lo, s_hi = VALID_RANGES["stiffness"]
        need(s_lo <= self.max_stiffness <= s_hi, f"max_stiffness must lie in [{s_lo}, {s_hi}]; got {self.max_stiffness}")
        g_lo, g_hi = VALID_RANGES["gravity"]
        need(0.0 < self.max_gravity <= g_hi, f"max_gravity must lie in (0, {g_hi}]; got {self.max_gravity}")
        for name in ("spoon_position_bounds", "spoon_velocity_bounds", "spoon_acceleration_bounds"):
            b = getattr(self, name)
            ok = len(b) == 2 and all(len(x) == 3 for x in b) and all(l <= h for l, h in zip(*b))
            need(ok, f"{name} must be ((lo_x, lo_y, lo_angle), (hi_x, hi_y, hi_angle)) with lo <= hi; got {b!r}")
        need(0.0 <= self.restitution <= 1.0, f"restitution must lie in [0, 1]; got {self.restitution}")
        need(0.0 <= self.friction <= 2.0, f"friction must lie in [0, 2]; got {self.friction}")
        need(self.on_divergence in ("raise", "flag"), f"on_divergence must be 'raise' or 'flag'; got {self.on_divergence!r}")
        need(isinstance(self.boundary_cells, int) and 2 <= self.boundary_cells <= 8,
             f"boundary_cells must be an int in [2, 8]; got {self.boundary_cells!r}")
        return self

    @property
    def dx(self) -> float:
        return 1.0 / self.resolution

    @property
    def reference_speed(self) -> float:
        """Largest material speed the time step allows for: the spoon's bound plus free-fall headroom."""
        vmax = max(abs(v) for v in self.spoon_velocity_bounds[0][:2] + self.spoon_velocity_bounds[1][:2])
        return vmax + 2.0

    @property
    def num_substeps(self) -> int:
        """Substeps per control step: each solver's stability limits set it (see its config)."""
        raise NotImplementedError(
            f"{type(self).__name__} has no substep count: Scene2DConfig is the shared part of a solver's config; "
            "use MPM2DConfig or SPH2DConfig (or subclass it with a num_substeps property)")

    @property
    def substep_dt(self) -> float:
        return self.control_dt / self.num_substeps


@ti.data_oriented
class Scenes2D(RigidBodies2D, BatchedScenes):
    """Batched 2D scenes of balls and one spoon: the host side both 2D solvers share.

    A solver's ``__init__`` calls :meth:`_init_scenes` first, then sets
    ``min_thickness``, ``min_radius`` and ``speed_limit`` (its resolution
    limits) and allocates its fields, calling :meth:`_alloc_bodies`.
    """

    def _init_scenes(self, config_cls: type, config: Scene2DConfig | None, overrides: dict) -> None:
        """The validated config (``config`` or the defaults, with keyword overrides), the Taichi
        runtime, and the sizes every 2D solver derives from it."""
        cfg = config if config is not None else config_cls()
        if overrides:
            cfg = config_cls(**{**asdict(cfg), **overrides})
        self.cfg = cfg.validate()
        self.runtime = ensure_taichi(cfg.arch)
        self.B, self.N, self.n = cfg.batch_size, cfg.max_balls, cfg.resolution
        self._nb = max(self.N, 1)  # ball fields keep one slot when a scene has none
        self.dx = 1.0 / cfg.resolution
        # the tank's faces, the same on both solvers (see layout.tank_walls)
        self.wall_lo, self.wall_hi = _layout.tank_walls(cfg)
        self.P = _layout.max_particles(cfg)
        self.n_substeps = cfg.num_substeps
        self.dt = cfg.substep_dt
        self._set_spoon_bounds()
        self._params: SceneParams2D | None = None
        self._has_reset = False

    def _set_spoon_bounds(self) -> None:
        """The spoon's velocity and position bounds (Table 9), as the rigid funcs read them."""
        cfg = self.cfg
        self._vel_lo = [float(v) for v in cfg.spoon_velocity_bounds[0]]
        self._vel_hi = [float(v) for v in cfg.spoon_velocity_bounds[1]]
        self._pos_lo = [float(v) for v in cfg.spoon_position_bounds[0]]
        self._pos_hi = [float(v) for v in cfg.spoon_position_bounds[1]]

    def _alloc_bodies(self) -> None:
        """Per-scene bookkeeping, ball and spoon fields."""
        B, Nb, f32 = self.B, self._nb, ti.f32
        self.n_part = ti.field(ti.i32, shape=B)
        self.active = ti.field(ti.i32, shape=B)
        self.diverged = ti.field(ti.i32, shape=B)
        self.time = ti.field(ti.f64, shape=B)
        self.gravity = ti.field(f32, shape=B)
        # balls
        self.bx = ti.Vector.field(2, f32, shape=(B, Nb))
        self.bv = ti.Vector.field(2, f32, shape=(B, Nb))
        self.btheta = ti.field(f32, shape=(B, Nb))
        self.bomega = ti.field(f32, shape=(B, Nb))
        self.br = ti.field(f32, shape=(B, Nb))
        self.bmass = ti.field(f32, shape=(B, Nb))
        self.bactive = ti.field(ti.i32, shape=(B, Nb))
        self.bimpulse = ti.Vector.field(2, f32, shape=(B, Nb))  # water impulse over the control step
        self.bcontact = ti.field(ti.i32, shape=(B, Nb, 3))  # wall, ball, spoon contact this control step
        # spoon
        self.s_pose = ti.Vector.field(3, f32, shape=B)
        self.s_vel = ti.Vector.field(3, f32, shape=B)
        self.s_cmd = ti.Vector.field(3, f32, shape=B)
        self.s_shape = ti.Vector.field(5, f32, shape=B)
        self.s_aabb = ti.Vector.field(4, f32, shape=B)
        self.s_impulse = ti.Vector.field(3, f32, shape=B)  # water impulse on the spoon (x, y, angular)

    @ti.func
    def _reset_bodies(self, b, q, npart: ti.template(), gravity, balls: ti.template(), spoon: ti.template()):
        """Scene ``b`` from row ``q`` of a reset's arrays: live, not diverged, time 0, bodies at rest.

        ``balls`` rows are (x, y, radius, mass, active) per slot, ``spoon`` rows
        the pose (x, y, angle) and the shape (5 numbers, see SceneParams2D).
        """
        self.n_part[b] = npart[q]
        self.gravity[b] = gravity
        self.time[b] = 0.0
        self.active[b] = 1
        self.diverged[b] = 0
        for k in range(self._nb):
            self.bx[b, k] = ti.Vector([balls[q, k, 0], balls[q, k, 1]])
            self.br[b, k] = balls[q, k, 2]
            self.bmass[b, k] = balls[q, k, 3]
            self.bactive[b, k] = ti.cast(balls[q, k, 4], ti.i32)
            self.bv[b, k] = ti.Vector([0.0, 0.0])
            self.btheta[b, k] = 0.0
            self.bomega[b, k] = 0.0
        self.s_pose[b] = ti.Vector([spoon[q, 0], spoon[q, 1], spoon[q, 2]])
        self.s_vel[b] = ti.Vector([0.0, 0.0, 0.0])
        self.s_cmd[b] = ti.Vector([0.0, 0.0, 0.0])
        self.s_shape[b] = ti.Vector([spoon[q, 3], spoon[q, 4], spoon[q, 5], spoon[q, 6], spoon[q, 7]])
        self._begin_control_step(b)  # no impulse or contact carried over
        self._update_spoon_aabb(b)

    @ti.func
    def _begin_control_step(self, b):
        """Clear scene ``b``'s water impulses and contact flags: they add up over one control step."""
        self.s_impulse[b] = ti.Vector([0.0, 0.0, 0.0])
        for k in range(self._nb):
            self.bimpulse[b, k] = ti.Vector([0.0, 0.0])
            for c in ti.static(range(3)):
                self.bcontact[b, k, c] = 0

    def reset(self, params: SceneParams2D | None = None, env_ids=None, generator: torch.Generator | None = None) -> None:
        """Re-initialise some scenes (all by default) with new parameters and layouts.

        Args:
            params: parameters for the scenes being reset (first dim = their
                number); ``None`` uses :meth:`SceneParams2D.default`. On SPH its
                optional ``viscosity`` / ``vorticity`` default to the config's.
            env_ids: which scenes: ``None`` (all), a bool mask of shape (B,)
                or a 1-D tensor/list of indices.
            generator: torch Generator for the drawn ball layout.

        The scenes not named keep their whole state untouched.
        """
        ids = self._reset_ids(env_ids)
        if len(ids) == 0:
            return
        params = self._checked_params(params, len(ids))
        init = _layout.initial_layout(self.cfg, params, self.P, generator=generator)
        ids_t = torch.as_tensor(ids, dtype=torch.int32)
        self._reset_scenes(ids_t, params, init)
        # keep the parameters (with the realised layout) for state() and error messages
        realised = params.replace(ball_position=init.balls[:, : self.N, :2].clone(), spoon_pose=init.spoon[:, :3].clone())
        self._store_params(realised, ids_t)

    def _reset_scenes(self, ids: torch.Tensor, params: SceneParams2D, init) -> None:
        """Write the scenes ``ids`` from validated ``params`` and their drawn layout ``init``."""
        raise NotImplementedError

    def _checked_params(self, params, n: int) -> SceneParams2D:
        """``params`` for ``n`` reset scenes (default values when None), validated against
        this simulator's limits."""
        if params is None:
            params = SceneParams2D.default(n, max_balls=self.N, num_balls=min(5, self.N))
        if not isinstance(params, SceneParams2D):
            raise ValueError(f"params must be a SceneParams2D; got {type(params).__name__}")
        if params.n != n:
            raise ValueError(f"params describe {params.n} scenes but {n} scenes are being reset")
        return params.validate(
            self.N, min_thickness=self.min_thickness, max_stiffness=self.cfg.max_stiffness,
            max_gravity=self.cfg.max_gravity, min_radius=self.min_radius,
        )

    # ------------------------------------------------------------------ command
    def _check_command(self, command) -> torch.Tensor:
        return check_command(command, self.B, self.cfg.spoon_acceleration_bounds)

    def _write_command(self, command: torch.Tensor) -> None:
        self.s_cmd.from_torch(command)

    def pool_box(self) -> tuple[float, float, float, float]:
        """(x0, x1, y0, y1) of the initial pool: y1 is the still-water level (the same on both solvers)."""
        return _layout.pool_box(self.cfg)

    # -------------------------------------------------------------------- state
    def scene_parameters(self, b: int) -> dict:
        """The physical parameters of scene ``b`` as plain numbers (for logs and errors)."""
        p = self._params
        nb = int(p.num_balls[b])
        return {
            **self._solver_parameters(b),
            "num_balls": nb,
            "density_ratio": [round(float(x), 4) for x in p.density_ratio[b, :nb]],
            "ball_radius": [round(float(x), 4) for x in p.ball_radius[b, :nb]],
            "spoon_shape": [round(float(x), 4) for x in p.spoon_shape[b]],
        }

    def _solver_parameters(self, b: int) -> dict:
        p = self._params
        return {"resolution": self.n, "gravity": float(p.gravity[b]), "stiffness": float(p.stiffness[b])}

    def _fluid_mass(self) -> torch.Tensor:
        raise NotImplementedError

    def state(self, grid: bool = True) -> SimState2D:
        """Everything observable, as torch tensors on CPU (no per-element Python loops).

        Args:
            grid: also export the (B, 2, H, W) grid velocity (the costly part).
        """
        if not self._has_reset:
            raise RuntimeError("call reset() before state()")
        N = self.N
        bx = self.bx.to_torch()[:, :N]
        bv = self.bv.to_torch()[:, :N]
        balls = torch.cat([bx, self.btheta.to_torch()[:, :N, None], bv, self.bomega.to_torch()[:, :N, None]], -1)
        mask = self.bactive.to_torch()[:, :N] == 1
        spoon = torch.cat([self.s_pose.to_torch(), self.s_vel.to_torch()], -1)
        shape = self.s_shape.to_torch()
        diverged = self.diverged.to_torch() != 0
        s_imp = self.s_impulse.to_torch() / self.cfg.control_dt
        b_imp = self.bimpulse.to_torch()[:, :N] / self.cfg.control_dt
        contacts = self.bcontact.to_torch()[:, :N] == 1
        radius = self.br.to_torch()[:, :N]
        in_spoon = balls_in_spoon(bx, spoon[:, :3], shape, radius) & mask
        state = SimState2D(
            balls=balls * mask[..., None],
            ball_mask=mask,
            ball_radius=radius * mask,
            spoon=spoon,
            spoon_shape=shape,
            spoon_force=s_imp[:, :2],
            spoon_torque=s_imp[:, 2],
            ball_fluid_force=b_imp * mask[..., None],
            in_spoon=in_spoon,
            contacts=contacts & mask[..., None],
            fluid_mass=self._fluid_mass(),
            particle_count=self.n_part.to_torch().long(),
            time=self.time.to_torch().float(),
            diverged=diverged,
            grid_velocity=self.grid_velocity() if grid else None,
        )
        if diverged.any():
            state = state.sanitized(diverged)
        return state

    def render(self, scene: int = 0, size: int = 384):
        """An (H, W, 3) uint8 frame of one scene: water, balls (a colour each) and spoon."""
        from .render import render_scene

        return render_scene(self, scene, size=size)
