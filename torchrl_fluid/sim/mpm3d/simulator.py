"""Batched 3D MLS-MPM water with two actuated water spouts and two-way coupled rigid balls.

One :class:`MPMSimulator3D` holds ``batch_size`` independent scenes and steps
them together. A scene is a box of weakly compressible water (MLS-MPM, the
pressure ``p = stiffness * (1 - J)`` of Taichi's mpm88/mpm3d, ``J <= 1``), with:

* up to ``max_balls`` rigid spheres, each with position, orientation
  quaternion, velocity and angular velocity, two-way coupled to the water by
  the implicit grid exchange of the 2D simulator (free slip: the water pushes
  along the normal, which passes through the centre, so it exerts no torque),
  and with sphere/sphere, sphere/wall, sphere/key, sphere/strainer and
  sphere/cuboid-face impulse contacts with Coulomb friction (which spins them);
* ``num_spouts`` water spouts: kinematic emitters whose q = (x_X, x_Z, w_XY)
  moves in the horizontal X-Z plane at ``spout_height`` and turns in the
  vertical X-Y plane (w = pi/2 points up), driven by clipped accelerations as
  in the paper's section 4; the out-flux f in [0, 1] sets the cross-section
  of the emitted column (area f * pi * nozzle_radius^2) and the jet speed is
  a scene parameter, so the volume flux is f * A * jet_speed exactly;
* recycling: water that reaches the floor (``drain``) leaves the scene and
  its particle slot goes back to the spouts, so the particle count stays
  below ``max_particles`` however long an episode runs. A spout that finds
  no free slot waits (its column thins) until water drains;
* optional scene elements: a strainer (a horizontal mesh that stops balls and
  lets water through), note keys under the ceiling that report which ball
  hit which key and when, and a per-scene cuboid whose faces bounce the
  balls inside it (the paper's training aid, off at test).

Two layouts run the same physics (see docs/simulator.md): ``"owned"`` on CPU
(one thread per scene, one launch per call, plain grid writes over the
particles' bounding box, deterministic at any thread count) and ``"atomic"``
on GPU (parallel over (scene, particle) with atomic scatter).
"""


import taichi as ti
import torch

from ..core.batching import BatchedScenes
from ..core.divergence import DIVERGENCE_REASONS
from ..core.mpm import MPMBase, resolve_layout
from . import layout as _layout
from .balls import Balls3D
from .config import MPM3DConfig
from .fluid import Water3D
from .params import DEFAULT_BALL_RADIUS_3D, SceneParams3D
from .spouts import Spouts3D
from .state import SimState3D


@ti.data_oriented
class MPMSimulator3D(Water3D, Balls3D, Spouts3D, MPMBase, BatchedScenes):
    """B scenes of 3D water, spouts and balls, stepped together.

    The water is :class:`~.fluid.Water3D` (with the phases and the ball
    coupling of :class:`~torchrl_fluid.sim.core.mpm.MPMBase`), the balls
    :class:`~.balls.Balls3D`, the spouts and the recycling
    :class:`~.spouts.Spouts3D`; this class sizes them from the config and
    composes one substep out of them.

    Typical use::

        sim = MPMSimulator3D(MPM3DConfig(resolution=80, batch_size=4))
        sim.reset(SceneParams3D.sample(4, generator=torch.Generator().manual_seed(0)))
        cmd = torch.zeros(4, 2, 4); cmd[..., 3] = 0.8   # (a_X, a_Z, a_w, flux) per spout
        for _ in range(250):
            sim.step(cmd)
        state = sim.state()                               # torch tensors, see SimState3D
    """

    divergence_reasons = DIVERGENCE_REASONS
    params_type = SceneParams3D
    state_type = SimState3D

    def __init__(self, config: MPM3DConfig | None = None, **overrides):
        self._init_batch(MPM3DConfig, config, overrides)
        cfg = self.cfg
        self.layout = resolve_layout(cfg.layout, self.runtime)

        self.B, self.N, self.S = cfg.batch_size, cfg.max_balls, cfg.num_spouts
        self.K = cfg.num_keys if cfg.keys else 0
        self.grid_shape = cfg.grid_shape
        self.nx, self.ny, self.nz = self.grid_shape
        self.dx = cfg.dx
        self.inv_dx = 1.0 / self.dx
        self.bound = cfg.boundary_cells
        self.wall_lo, self.wall_hi = cfg.walls()
        self.h = self.dx / cfg.particles_per_cell
        self.p_vol = self.h**3
        self.p_mass = self.p_vol  # water density 1
        self.P = _layout.max_particles(cfg)
        self.n_substeps = cfg.num_substeps
        self.dt = cfg.substep_dt
        self.speed_limit = self.dx / self.dt
        self.min_radius = round(1.5 * self.dx, 6)  # 1.5 cells: the coupling band needs nodes inside the ball
        self._nb, self._sb, self._kb = max(self.N, 1), max(self.S, 1), max(self.K, 1)
        self.coupling_band = cfg.coupling_band * self.dx
        self.inner_lift = False  # normal-only exchange inside the balls too (see MPMBase._exchange)
        # the crowding check of MPMBase._next_J is 2D only (this G2P passes crowd_J 1)
        self.crowd_relax, self.crowd_tolerance = 0.0, 0.0
        # particles stay a cell inside the grid (their 3x3x3 stencils stay on it), ball centres inside it
        self._particle_lo = [self.dx] * 3
        self._particle_hi = [(n - 2) * self.dx for n in self.grid_shape]
        self._ball_hi = [n * self.dx for n in self.grid_shape]
        self.drain_y = cfg.drain_height
        self.has_strainer = cfg.strainer_height is not None
        self.strainer_y = float(cfg.strainer_height) if self.has_strainer else -1.0
        self._init_spouts()
        self._alloc()
        self._init_nozzle()
        self._init_keys()

    def _alloc(self):
        self._alloc_scene_fields()
        self._alloc_fluid()
        self._alloc_spheres()
        self._alloc_spouts()

    # --------------------------------------------------------------- a substep
    @ti.func
    def _move_bodies(self, b, dt, owned: ti.template()):
        """The balls take the water's impulse and collide, the spouts follow their commands."""
        self._couple_balls(b, dt, owned)
        self._rigid_step(b, dt)
        self._spout_kinematics(b, dt)

    @ti.func
    def _owned_substep(self, b, dt):
        """One substep of scene ``b`` by its own thread, over the grid blocks its water touches."""
        self._emit(b, dt, True)
        self._grid_box_from_particles(b)
        self._each_live_node(b, dt, False)
        for p in range(self.n_part[b]):
            self._p2g(b, p, dt, True)
        self.fluid_mass[b] = 0.0
        self._each_live_node(b, dt, True)
        self._move_bodies(b, dt, True)
        # G2P marks the blocks of the particles' new stencils in the other set
        par = self.bpar[b]
        self._clear_marks(b, 1 - par)
        self.pbox[b] = ti.Vector(self._no_particles_box)
        for p in range(self.n_part[b]):
            self._g2p(b, p, dt, True)
        self.bpar[b] = 1 - par

    # ------------------------------------------------------------------ reset
    @ti.kernel
    def _k_reset(
        self,
        ids: ti.types.ndarray(dtype=ti.i32, ndim=1),
        xp: ti.types.ndarray(dtype=ti.f32, ndim=3),
        jp: ti.types.ndarray(dtype=ti.f32, ndim=2),
        npart: ti.types.ndarray(dtype=ti.i32, ndim=1),
        scal: ti.types.ndarray(dtype=ti.f32, ndim=2),
        balls: ti.types.ndarray(dtype=ti.f32, ndim=3),
        bvel: ti.types.ndarray(dtype=ti.f32, ndim=3),
        spouts: ti.types.ndarray(dtype=ti.f32, ndim=3),
        full_grid: ti.i32,
    ):
        for q in range(ids.shape[0]):
            b = ids[q]
            self._reset_water(b, q, xp, jp, npart, full_grid)
            self.gravity[b] = scal[q, 0]
            self.stiffness[b] = scal[q, 1]
            self.time[b] = 0.0
            self.active[b] = 1
            self.diverged[b] = 0
            self._reset_balls(b, q, balls, bvel, scal)
            self._reset_spouts(b, q, spouts, scal)

    def _default_params(self, n: int) -> SceneParams3D:
        """:meth:`SceneParams3D.default` with every ball slot filled (radius at least 1.5 cells)."""
        radius = max(DEFAULT_BALL_RADIUS_3D, self.min_radius)  # coarse grids need bigger balls
        return SceneParams3D.default(n, max_balls=self.N, num_balls=self.N, ball_radius=radius)

    def _validated(self, params: SceneParams3D) -> SceneParams3D:
        return params.validate(self.N, self.S, min_radius=self.min_radius, max_stiffness=self.cfg.max_stiffness,
                               max_gravity=self.cfg.max_gravity, max_jet_speed=self.cfg.max_jet_speed)

    def _initial_layout(self, params: SceneParams3D, generator: torch.Generator | None):
        return _layout.initial_layout_3d(self.cfg, params, self.P, generator=generator)

    def _reset_scenes(self, ids: torch.Tensor, params: SceneParams3D, init) -> None:
        """Write the scenes ``ids``; spouts start at rest with zero flux."""
        n = params.n
        cub = params.cuboid if params.cuboid is not None else torch.zeros(n, 6)
        on = params.cuboid_enabled.float() if params.cuboid_enabled is not None else torch.zeros(n)
        scal = torch.cat([torch.stack([params.gravity, params.stiffness, params.jet_speed], -1), cub, on[:, None]], -1)
        self._k_reset(ids, init.particles, init.J, init.num_particles.int().contiguous(), scal.float().contiguous(),
                      init.balls.contiguous(), init.ball_velocity.contiguous(), init.spouts.contiguous(),
                      1 if self.layout == "atomic" else 0)

    def _realised_params(self, params: SceneParams3D, init) -> SceneParams3D:
        n = params.n
        cub = params.cuboid if params.cuboid is not None else torch.zeros(n, 6)
        on = params.cuboid_enabled.float() if params.cuboid_enabled is not None else torch.zeros(n)
        return params.replace(ball_position=init.balls[:, : self.N, :3].clone(),
                              ball_velocity=init.ball_velocity[:, : self.N].clone(),
                              spout_pose=init.spouts[:, : self.S].clone(),
                              cuboid=cub.clone(), cuboid_enabled=on.bool())

    # ------------------------------------------------------------------- state
    def _solver_parameters(self, b: int) -> dict:
        p = self._params
        return {
            "resolution": self.grid_shape,
            "gravity": float(p.gravity[b]),
            "stiffness": float(p.stiffness[b]),
            "jet_speed": float(p.jet_speed[b]),
        }

    @ti.kernel
    def _k_export_grid(self, out: ti.types.ndarray(dtype=ti.f32, ndim=5)):
        for b, i, j, k in self.grid_m:
            gb = self.gbox[b]
            v = ti.Vector.zero(ti.f32, 3)
            live = True
            if ti.static(self.layout == "owned"):
                live = self._node_live(b, i, j, k, 1 - self.bpar[b])
            if (live and i >= gb[0] and i <= gb[1] and j >= gb[2] and j <= gb[3] and k >= gb[4] and k <= gb[5]
                    and self.grid_m[b, i, j, k] > 0):
                v = self.grid_v[b, i, j, k]
            for c in ti.static(range(3)):
                out[b, c, i, j, k] = v[c]

    def _scene_state(self, mask: torch.Tensor) -> dict:
        """The :class:`SimState3D` entries of the balls' poses, the spouts, the cuboid, the keys, the water."""
        N, K = self.N, self.K
        bx = self.bx.to_torch()[:, :N]
        balls = torch.cat([bx, self.bq.to_torch()[:, :N], self.bv.to_torch()[:, :N], self.bomega.to_torch()[:, :N]], -1)
        cub = self.cuboid.to_torch()
        on = self.cuboid_on.to_torch() == 1
        return dict(
            balls=balls * mask[..., None],
            in_cuboid=((bx > cub[:, None, :3]) & (bx < cub[:, None, 3:])).all(-1) & on[:, None] & mask,
            key_hits=self.key_hits.to_torch()[:, :K, :N].long(),
            key_hit_time=self.key_time.to_torch()[:, :K, :N],
            fluid_mass=self.fluid_mass.to_torch(),
            **self._spout_state(),
        )

    def particles(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Particle positions (B, P, 3), velocities (B, P, 3) and a (B, P) mask of the live ones."""
        n = self.n_part.to_torch().long()
        mask = (torch.arange(self.P)[None, :] < n[:, None]) & (self.alive.to_torch() == 1)
        return self.x.to_torch(), self.v.to_torch(), mask

    def render(self, scene: int = 0, size: int = 480, view: str = "front"):
        """An (H, W, 3) uint8 frame of one scene (see :mod:`torchrl_fluid.sim.mpm3d.render`)."""
        from .render import render_scene_3d

        return render_scene_3d(self, scene, size=size, view=view)
