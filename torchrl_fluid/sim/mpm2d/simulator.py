"""Batched 2D MLS-MPM water with two-way coupled rigid balls and an actuated spoon.

One :class:`MPMSimulator2D` holds ``batch_size`` independent scenes in one set
of Taichi fields and steps them together. Each scene is a unit-square tank of
weakly compressible water (MLS-MPM, Hu et al. 2018, with the pressure model of
Taichi's mpm88: ``p = stiffness * (1 - J)``), up to ``max_balls`` rigid discs and
one spoon driven by acceleration commands (the paper's section 3.2).

Coupling (grid boundary condition with momentum exchange):

* after the grid update, every grid node inside a body whose fluid moves into
  it gets the body's normal velocity (nodes inside a ball also the upward part
  of its tangential velocity, so the water's vertical push beside the centre
  lifts it); the spoon is kinematic and reports the reaction, the balls take
  the momentum. Because a disc's normal passes through its centre, the
  ball/water exchange is linear only, and it is solved implicitly (an
  inelastic collision between the ball and the nodes it touches), which stays
  stable for light balls among heavy water;
* in G2P, particles that ended inside a body are projected to its surface and
  lose their inward relative velocity, so no water leaks through the spoon;
* ball/ball, ball/wall and ball/spoon contacts are impulses with Coulomb
  friction and positional projection.

Crowded particles (more water mass on a particle's stencil than its J says)
relax J towards the volume that mass implies, so the water keeps its volume
(``MPM2DConfig.crowd_relax``, ``MPMBase._next_J``).

Two memory layouts run the same physics:

* ``"owned"`` (CPU default): each scene is owned by one thread, which runs the
  whole control step for it in one kernel launch with plain (non-atomic) grid
  writes. Float atomics are compare-and-swap loops on CPU, so this is several
  times faster there, and bit-reproducible at any thread count. It needs
  ``batch_size >= cores`` to use every core.
* ``"atomic"`` (GPU default): kernels parallel over (scene, particle) and
  (scene, node), with atomic scatter; one launch per phase per substep.

Per-scene parameters live in fields, so new gravity, stiffness, density
ratios, spoon shapes and layouts take effect at reset without recompiling.
Resolution, batch size and ``max_balls`` fix field sizes and so are fixed per
simulator; Taichi's offline cache keeps the compiled kernels across runs.
"""


import taichi as ti
import torch

from ..core.divergence import DIVERGENCE_REASONS
from ..core.mpm import MPMBase, resolve_layout
from ..core.ti_math import cross2
from ..scene2d.params import SceneParams2D
from ..scene2d.scenes import Scenes2D
from .config import MPM2DConfig


@ti.data_oriented
class MPMSimulator2D(MPMBase, Scenes2D):
    """B scenes of 2D water, balls and a spoon, stepped together.

    Typical use::

        sim = MPMSimulator2D(MPM2DConfig(resolution=128, batch_size=8))
        sim.reset(SceneParams2D.sample(8, generator=torch.Generator().manual_seed(0)))
        for _ in range(150):
            sim.step(torch.zeros(8, 3))          # spoon accelerations (x, y, angle)
        state = sim.state()                       # torch tensors, see SimState2D

    Args:
        config: an :class:`MPM2DConfig` (or keyword overrides of it).
    """

    divergence_reasons = DIVERGENCE_REASONS

    def __init__(self, config: MPM2DConfig | None = None, **overrides):
        self._init_scenes(MPM2DConfig, config, overrides)
        cfg = self.cfg
        self.layout = resolve_layout(cfg.layout, self.runtime)
        self.grid_shape = (self.n, self.n)
        self.inv_dx = float(self.n)
        # Nodes 0..bound-1 and n-bound..n-1 are wall nodes; water reaches 1.5 cells past the
        # last free node's neighbour, which is where the tank's faces are (see scene2d.layout.tank_walls).
        self.bound = cfg.boundary_cells
        spacing = self.dx / cfg.particles_per_cell
        self.p_vol = spacing * spacing
        self.p_mass = self.p_vol * 1.0  # water density 1
        self.node_rest_mass = self.dx * self.dx * 1.0  # a node's water mass at rest density
        self.inner_lift = True  # nodes inside a ball exchange their upward push too (MPMBase._exchange)
        self.crowd_relax = cfg.crowd_relax
        self.crowd_tolerance = cfg.crowd_tolerance
        # Beyond this a particle crosses a cell per substep: MPM is no longer valid there.
        self.speed_limit = self.dx / self.dt
        self.min_thickness = 1.5 * self.dx
        self.min_radius = 1.5 * self.dx
        self.coupling_band = cfg.coupling_band * self.dx
        # particles stay a cell inside the grid, so their 3x3 stencils stay on it
        self._particle_lo = [1.0 * self.dx] * 2
        self._particle_hi = [1.0 - 2.0 * self.dx] * 2
        self._alloc()

    # ------------------------------------------------------------------ fields
    def _alloc(self):
        self._alloc_water()  # particles, grid, bounding boxes (core.mpm.MPMBase)
        self._alloc_bodies()  # balls, spoon, per-scene bookkeeping (scene2d.scenes.Scenes2D)

    # (spoon geometry, kinematics and ball contacts: scene2d.rigid.RigidBodies2D)
    # --------------------------------------------------------------- substeps
    @ti.func
    def _clear_node(self, b, node):
        self.grid_v[b, node] = ti.Vector([0.0, 0.0])
        self.grid_m[b, node] = 0.0
        self.grid_flag[b, node] = 0

    @ti.func
    def _p2g(self, b, p, dt, owned: ti.template()):
        xp = self.x[b, p]
        base = ti.cast(xp * self.inv_dx - 0.5, ti.i32)
        fx = xp * self.inv_dx - ti.cast(base, ti.f32)
        w = [0.5 * (1.5 - fx) ** 2, 0.75 - (fx - 1.0) ** 2, 0.5 * (fx - 0.5) ** 2]
        # J <= 1 always (see _g2p): pressure stiffness * (1 - J) is never a tension
        stress = -dt * 4.0 * self.stiffness[b] * self.p_vol * (self.J[b, p] - 1.0) * self.inv_dx * self.inv_dx
        affine = ti.Matrix([[stress, 0.0], [0.0, stress]]) + self.p_mass * self.C[b, p]
        mv = self.p_mass * self.v[b, p]
        for i, j in ti.static(ti.ndrange(3, 3)):
            offset = ti.Vector([i, j])
            dpos = (ti.cast(offset, ti.f32) - fx) * self.dx
            weight = w[i][0] * w[j][1]
            I = base + offset
            dm = weight * (mv + affine @ dpos)
            if ti.static(owned):
                self.grid_v[b, I[0], I[1]] = self.grid_v[b, I[0], I[1]] + dm
                self.grid_m[b, I[0], I[1]] = self.grid_m[b, I[0], I[1]] + weight * self.p_mass
            else:
                ti.atomic_add(self.grid_v[b, I[0], I[1]], dm)
                ti.atomic_add(self.grid_m[b, I[0], I[1]], weight * self.p_mass)

    @ti.func
    def _wall_bc(self, node, v):
        if node[0] < self.bound and v[0] < 0:
            v[0] = 0.0
        if node[0] > self.n - 1 - self.bound and v[0] > 0:
            v[0] = 0.0
        if node[1] < self.bound and v[1] < 0:
            v[1] = 0.0
        if node[1] > self.n - 1 - self.bound and v[1] > 0:
            v[1] = 0.0
        return v

    @ti.func
    def _node_bodies(self, b, node, m, v, owned: ti.template()):
        """The spoon's boundary condition on a node of mass ``m``: water moving into it loses that velocity.

        The spoon receives the opposite impulse (reported as ``spoon_force`` /
        ``spoon_torque``); nodes near it are flagged for G2P's projection.
        """
        vo = v
        xi = node * self.dx
        if self._in_spoon_aabb(b, xi):
            phi, nrm = self._spoon_sdf(b, xi)
            if phi < 2.0 * self.dx:
                self.grid_flag[b, node] = 1
            if phi < 0.0:
                vs = self._spoon_point_velocity(b, xi)
                vn = (vo - vs).dot(nrm)
                if vn < 0.0:
                    dv = -vn * nrm
                    vo += dv
                    # the spoon receives the opposite impulse
                    pose = self.s_pose[b]
                    arm = xi - ti.Vector([pose[0], pose[1]])
                    dimp = -m * dv
                    imp = ti.Vector([dimp[0], dimp[1], cross2(arm, dimp)])
                    if ti.static(owned):
                        self.s_impulse[b] = self.s_impulse[b] + imp
                    else:
                        ti.atomic_add(self.s_impulse[b], imp)
        return vo

    @ti.func
    def _coupling_mass(self, b, node, owned: ti.template()):
        """Water mass of a node for the ball coupling: every node of the grid box was written this substep."""
        return self.grid_m[b, node]

    @ti.func
    def _move_bodies(self, b, dt, owned: ti.template()):
        """The balls take the water's impulse and collide, the spoon follows its command."""
        self._couple_balls(b, dt, owned)
        # bodies move before G2P, so particles are projected out of where they now are
        self._rigid_step(b, dt)
        self._spoon_kinematics(b, dt)

    @ti.func
    def _g2p(self, b, p, dt, owned: ti.template()):
        xp = self.x[b, p]
        base = ti.cast(xp * self.inv_dx - 0.5, ti.i32)
        fx = xp * self.inv_dx - ti.cast(base, ti.f32)
        w = [0.5 * (1.5 - fx) ** 2, 0.75 - (fx - 1.0) ** 2, 0.5 * (fx - 0.5) ** 2]
        new_v = ti.Vector([0.0, 0.0])
        new_C = ti.Matrix([[0.0, 0.0], [0.0, 0.0]])
        mass = 0.0  # water mass on the stencil, for the crowding check of _next_J
        for i, j in ti.static(ti.ndrange(3, 3)):
            dpos = ti.Vector([float(i), float(j)]) - fx
            g_v = self.grid_v[b, base[0] + i, base[1] + j]
            weight = w[i][0] * w[j][1]
            if ti.static(self.crowd_relax > 0.0):
                mass += weight * self.grid_m[b, base[0] + i, base[1] + j]
            new_v += weight * g_v
            new_C += 4.0 * self.inv_dx * weight * g_v.outer_product(dpos)
        xn = xp + dt * new_v
        if self.grid_flag[b, base[0] + 1, base[1] + 1] == 1:  # only near a body
            xn, new_v = self._push_out_of_bodies(b, xn, new_v)
        xn, new_v, new_C = self._checked_motion(b, xp, xn, new_v, new_C)
        crowd_J = 1.0
        if ti.static(self.crowd_relax > 0.0):
            crowd_J = self.node_rest_mass / ti.max(mass, 1e-12)
        xn = self._store_particle(b, p, xn, new_v, new_C, dt, crowd_J)
        if ti.static(owned):
            self._grow_pbox(b, xn)

    # ------------------------------------------------- owned layout (CPU): one launch per call
    @ti.func
    def _owned_substep(self, b, dt):
        """One substep of scene ``b`` by its own thread, over the grid box its water covers."""
        self._grid_box_from_particles(b)
        gb = self.gbox[b]
        for i in range(gb[0], gb[1] + 1):
            for j in range(gb[2], gb[3] + 1):
                self._clear_node(b, ti.Vector([i, j]))
        for p in range(self.n_part[b]):
            self._p2g(b, p, dt, True)
        self.fluid_mass[b] = 0.0
        for i in range(gb[0], gb[1] + 1):
            for j in range(gb[2], gb[3] + 1):
                self._grid_node(b, ti.Vector([i, j]), dt, True)
        self._move_bodies(b, dt, True)
        self.pbox[b] = ti.Vector(self._no_particles_box)
        for p in range(self.n_part[b]):
            self._g2p(b, p, dt, True)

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
        spoon: ti.types.ndarray(dtype=ti.f32, ndim=2),
        full_grid: ti.i32,
    ):
        for q in range(ids.shape[0]):
            b = ids[q]
            lo = ti.Vector([1e9, 1e9])
            hi = ti.Vector([-1e9, -1e9])
            for p in range(self.P):
                if p < npart[q]:
                    pos = ti.Vector([xp[q, p, 0], xp[q, p, 1]])
                    self.x[b, p] = pos
                    lo = ti.min(lo, pos)
                    hi = ti.max(hi, pos)
                    self.J[b, p] = jp[q, p]
                else:
                    self.x[b, p] = ti.Vector([0.5, 0.5])
                    self.J[b, p] = 1.0
                self.v[b, p] = ti.Vector([0.0, 0.0])
                self.C[b, p] = ti.Matrix([[0.0, 0.0], [0.0, 0.0]])
            if npart[q] == 0:
                lo = ti.Vector([0.5, 0.5])
                hi = ti.Vector([0.5, 0.5])
            self.pbox[b] = ti.Vector([lo[0], hi[0], lo[1], hi[1]])
            for i, j in ti.ndrange(self.n, self.n):
                self._clear_node(b, ti.Vector([i, j]))
            self.gbox[b] = ti.Vector([0, self.n - 1, 0, self.n - 1])
            if full_grid == 0:
                self._grid_box_from_particles(b)
            self.stiffness[b] = scal[q, 1]
            self.fluid_mass[b] = npart[q] * self.p_mass
            self._reset_bodies(b, q, npart, scal[q, 0], balls, spoon)

    def _reset_scenes(self, ids: torch.Tensor, params: SceneParams2D, init) -> None:
        scal = torch.stack([params.gravity, params.stiffness], -1).float().contiguous()
        self._k_reset(
            ids, init.particles.contiguous(), init.J.contiguous(), init.num_particles.int().contiguous(),
            scal, init.balls.contiguous(), init.spoon.contiguous(), 1 if self.layout == "atomic" else 0,
        )

    # ------------------------------------------------------------------- state
    @ti.kernel
    def _k_export_grid(self, out: ti.types.ndarray(dtype=ti.f32, ndim=4)):
        for b, i, j in self.grid_m:
            gb = self.gbox[b]
            vx, vy = 0.0, 0.0
            if i >= gb[0] and i <= gb[1] and j >= gb[2] and j <= gb[3] and self.grid_m[b, i, j] > 0:
                v = self.grid_v[b, i, j]
                vx, vy = v[0], v[1]
            out[b, 0, j, i] = vx
            out[b, 1, j, i] = vy

    def _fluid_mass(self) -> torch.Tensor:
        return self.fluid_mass.to_torch()

    def particles(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Particle positions (B, P, 2), velocities (B, P, 2) and a (B, P) mask of the live ones."""
        n = self.n_part.to_torch().long()
        mask = torch.arange(self.P)[None, :] < n[:, None]
        return self.x.to_torch(), self.v.to_torch(), mask
