"""Batched 2D MLS-MPM water with two-way coupled rigid balls and an actuated spoon.

One :class:`MPMSimulator2D` holds ``batch_size`` independent scenes in one set
of Taichi fields and steps them together. Each scene is a unit-square tank of
weakly compressible water (MLS-MPM, Hu et al. 2018, with the pressure model of
Taichi's mpm88: ``p = stiffness * (1 - J)``), up to ``max_balls`` rigid discs and
one spoon driven by acceleration commands (the paper's section 3.2).

Coupling (grid boundary condition with momentum exchange):

* after the grid update, every grid node inside a body whose fluid moves into
  it gets the body's normal velocity; the spoon is kinematic and reports the
  reaction, the balls take the momentum. Because a disc's normal passes
  through its centre, the ball/water exchange is linear only, and it is
  solved implicitly (an inelastic collision between the ball and the nodes it
  touches), which stays stable for light balls among heavy water;
* in G2P, particles that ended inside a body are projected to its surface and
  lose their inward relative velocity, so no water leaks through the spoon;
* ball/ball, ball/wall and ball/spoon contacts are impulses with Coulomb
  friction and positional projection.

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


import math
from dataclasses import dataclass

import taichi as ti
import torch

from ..scene2d.params import SceneParams2D
from ..scene2d.state import DIVERGENCE_REASONS
from ..scene2d.rigid import _cross, _is_finite
from ..core.mpm import SCENE_STRIDE, MPMLayouts, resolve_layout
from ..scene2d.scenes import Scene2DConfig, Scenes2D, need



@dataclass
class MPM2DConfig(Scene2DConfig):
    """What fixes a 2D MPM simulator's fields and kernels (all else is per-scene, see SceneParams2D).

    Attributes (beside :class:`~torchrl_fluid.sim.scene2d.Scene2DConfig`'s):
        particles_per_cell: 1-4 (2 gives 4 per cell, the MLS-MPM default).
        cfl: Courant number for the time step: ``dt = cfl * dx / (c + v_ref)``
            with sound speed ``c = sqrt(max_stiffness)``.
        layout: ``"owned"``, ``"atomic"`` or ``"auto"`` (owned on CPU).
        coupling_band: how far past a ball's surface, in cells, grid nodes exchange
            normal momentum with it.
    """

    layout: str = "auto"
    coupling_band: float = 0.5

    def validate(self) -> "MPM2DConfig":
        super().validate()
        need(isinstance(self.particles_per_cell, int) and 1 <= self.particles_per_cell <= 4,
             f"particles_per_cell must be an int in [1, 4]; got {self.particles_per_cell!r}")
        need(0.05 <= self.cfl <= 1.0, f"cfl must lie in [0.05, 1.0]; got {self.cfl}")
        need(self.layout in ("auto", "owned", "atomic"), f"layout must be 'auto', 'owned' or 'atomic'; got {self.layout!r}")
        need(0.0 <= self.coupling_band <= 3.0, f"coupling_band must lie in [0, 3] cells; got {self.coupling_band}")
        return self

    @property
    def num_substeps(self) -> int:
        """Substeps per control step from the CFL condition for the stiffest, heaviest allowed scene."""
        c = math.sqrt(self.max_stiffness)  # sound speed of p = E (1 - J) at unit density
        dt_sound = self.cfl * self.dx / (c + self.reference_speed)
        dt_gravity = self.cfl * math.sqrt(self.dx / self.max_gravity)
        return max(1, math.ceil(self.control_dt / min(dt_sound, dt_gravity) - 1e-9))



@ti.data_oriented
class MPMSimulator2D(MPMLayouts, Scenes2D):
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
        self.inv_dx = float(self.n)
        # Nodes 0..bound-1 and n-bound..n-1 are wall nodes; water reaches 1.5 cells past the
        # last free node's neighbour, which is where the tank's faces are (see layout.tank_walls).
        self.bound = cfg.boundary_cells
        spacing = self.dx / cfg.particles_per_cell
        self.p_vol = spacing * spacing
        self.p_mass = self.p_vol * 1.0  # water density 1
        # Beyond this a particle crosses a cell per substep: MPM is no longer valid there.
        self.speed_limit = self.dx / self.dt
        self.min_thickness = 1.5 * self.dx
        self.min_radius = 1.5 * self.dx
        self.coupling_band = cfg.coupling_band * self.dx
        self._alloc()

    # ------------------------------------------------------------------ fields
    def _alloc(self):
        B, P, Nb, n = self.B, self.P, self._nb, self.n
        f32 = ti.f32
        self.x = ti.Vector.field(2, f32, shape=(B, P))
        self.v = ti.Vector.field(2, f32, shape=(B, P))
        self.C = ti.Matrix.field(2, 2, f32, shape=(B, P))
        self.J = ti.field(f32, shape=(B, P))
        self.grid_v = ti.Vector.field(2, f32, shape=(B, n, n))
        self.grid_m = ti.field(f32, shape=(B, n, n))
        self.grid_flag = ti.field(ti.i32, shape=(B, n, n))  # node near a rigid surface
        self.pbox = ti.Vector.field(4, f32, shape=B)  # particle bounds xmin, xmax, ymin, ymax
        self.gbox = ti.Vector.field(4, ti.i32, shape=B)  # grid nodes in use i0, i1, j0, j1 (inclusive)
        self.fluid_mass = ti.field(f32, shape=B)
        self.stiffness = ti.field(f32, shape=B)
        self._alloc_bodies()  # balls, spoon, per-scene bookkeeping (scene2d.Scenes2D)

    # (spoon geometry, kinematics and ball contacts: rigid2d.RigidBodies2D)
    # --------------------------------------------------------------- substeps
    @ti.func
    def _grid_box_from_particles(self, b):
        pb = self.pbox[b]
        i0 = ti.max(ti.cast(pb[0] * self.inv_dx - 0.5, ti.i32), 0)
        i1 = ti.min(ti.cast(pb[1] * self.inv_dx - 0.5, ti.i32) + 2, self.n - 1)
        j0 = ti.max(ti.cast(pb[2] * self.inv_dx - 0.5, ti.i32), 0)
        j1 = ti.min(ti.cast(pb[3] * self.inv_dx - 0.5, ti.i32) + 2, self.n - 1)
        self.gbox[b] = ti.Vector([i0, i1, j0, j1])

    @ti.func
    def _clear_node(self, b, i, j):
        self.grid_v[b, i, j] = ti.Vector([0.0, 0.0])
        self.grid_m[b, i, j] = 0.0
        self.grid_flag[b, i, j] = 0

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
    def _wall_bc(self, i, j, v):
        if i < self.bound and v[0] < 0:
            v[0] = 0.0
        if i > self.n - 1 - self.bound and v[0] > 0:
            v[0] = 0.0
        if j < self.bound and v[1] < 0:
            v[1] = 0.0
        if j > self.n - 1 - self.bound and v[1] > 0:
            v[1] = 0.0
        return v

    @ti.func
    def _grid_node(self, b, i, j, dt, owned: ti.template()):
        m = self.grid_m[b, i, j]
        if m > 0:
            if ti.static(owned):
                self.fluid_mass[b] = self.fluid_mass[b] + m
            else:
                ti.atomic_add(self.fluid_mass[b], m)
            v = self.grid_v[b, i, j] / m
            v[1] -= dt * self.gravity[b]
            xi = ti.Vector([i * self.dx, j * self.dx])
            if self._in_spoon_aabb(b, xi):
                phi, nrm = self._spoon_sdf(b, xi)
                if phi < 2.0 * self.dx:
                    self.grid_flag[b, i, j] = 1
                if phi < 0.0:
                    vs = self._spoon_point_velocity(b, xi)
                    vn = (v - vs).dot(nrm)
                    if vn < 0.0:
                        dv = -vn * nrm
                        v += dv
                        # the spoon receives the opposite impulse
                        pose = self.s_pose[b]
                        arm = xi - ti.Vector([pose[0], pose[1]])
                        dimp = -m * dv
                        imp = ti.Vector([dimp[0], dimp[1], _cross(arm, dimp)])
                        if ti.static(owned):
                            self.s_impulse[b] = self.s_impulse[b] + imp
                        else:
                            ti.atomic_add(self.s_impulse[b], imp)
            self.grid_v[b, i, j] = self._wall_bc(i, j, v)

    @ti.func
    def _couple_balls(self, b, dt):
        """Gravity and the implicit ball/water exchange, one scene, all balls (serial)."""
        gb = self.gbox[b]
        for k in range(self.N):
            if self.bactive[b, k] == 1:
                c = self.bx[b, k]
                r = self.br[b, k]
                mb = self.bmass[b, k]
                V = self.bv[b, k] + ti.Vector([0.0, -dt * self.gravity[b]])
                band = self.coupling_band
                reach = r + band + 1.5 * self.dx
                i0 = ti.max(ti.cast((c[0] - reach) * self.inv_dx, ti.i32), gb[0])
                i1 = ti.min(ti.cast((c[0] + reach) * self.inv_dx, ti.i32) + 1, gb[1])
                j0 = ti.max(ti.cast((c[1] - reach) * self.inv_dx, ti.i32), gb[2])
                j1 = ti.min(ti.cast((c[1] + reach) * self.inv_dx, ti.i32) + 1, gb[3])
                A = ti.Matrix([[mb, 0.0], [0.0, mb]])
                rhs = mb * V
                any_contact = 0
                for i in range(i0, i1 + 1):
                    for j in range(j0, j1 + 1):
                        m = self.grid_m[b, i, j]
                        if m > 0:
                            d = ti.Vector([i * self.dx, j * self.dx]) - c
                            dist = d.norm()
                            if dist < reach:
                                self.grid_flag[b, i, j] = 1
                            if dist < r + band and dist > 1e-9:
                                nrm = d / dist
                                vg = self.grid_v[b, i, j]
                                if (vg - V).dot(nrm) < 0.0:
                                    A += m * nrm.outer_product(nrm)
                                    rhs += m * vg.dot(nrm) * nrm
                                    any_contact = 1
                if any_contact == 1:
                    Vn = A.inverse() @ rhs
                    for i in range(i0, i1 + 1):
                        for j in range(j0, j1 + 1):
                            m = self.grid_m[b, i, j]
                            if m > 0:
                                d = ti.Vector([i * self.dx, j * self.dx]) - c
                                dist = d.norm()
                                if dist < r + band and dist > 1e-9:
                                    nrm = d / dist
                                    vg = self.grid_v[b, i, j]
                                    if (vg - V).dot(nrm) < 0.0:
                                        vg += (Vn - vg).dot(nrm) * nrm
                                        self.grid_v[b, i, j] = self._wall_bc(i, j, vg)
                    self.bimpulse[b, k] = self.bimpulse[b, k] + mb * (Vn - V)
                    V = Vn
                self.bv[b, k] = V

    @ti.func
    def _g2p(self, b, p, dt, owned: ti.template()):
        xp = self.x[b, p]
        base = ti.cast(xp * self.inv_dx - 0.5, ti.i32)
        fx = xp * self.inv_dx - ti.cast(base, ti.f32)
        w = [0.5 * (1.5 - fx) ** 2, 0.75 - (fx - 1.0) ** 2, 0.5 * (fx - 0.5) ** 2]
        new_v = ti.Vector([0.0, 0.0])
        new_C = ti.Matrix([[0.0, 0.0], [0.0, 0.0]])
        for i, j in ti.static(ti.ndrange(3, 3)):
            dpos = ti.Vector([float(i), float(j)]) - fx
            g_v = self.grid_v[b, base[0] + i, base[1] + j]
            weight = w[i][0] * w[j][1]
            new_v += weight * g_v
            new_C += 4.0 * self.inv_dx * weight * g_v.outer_product(dpos)
        xn = xp + dt * new_v
        if self.grid_flag[b, base[0] + 1, base[1] + 1] == 1:  # only near a body
            xn, new_v = self._push_out_of_bodies(b, xn, new_v)
        ok = _is_finite(xn[0]) and _is_finite(xn[1]) and _is_finite(new_v[0]) and _is_finite(new_v[1])
        if not ok:
            self.diverged[b] = 1
            xn = xp
            new_v = ti.Vector([0.0, 0.0])
            new_C = ti.Matrix([[0.0, 0.0], [0.0, 0.0]])
        elif new_v.norm_sqr() > self.speed_limit * self.speed_limit:
            self.diverged[b] = 2
        lo, hi = 1.0 * self.dx, 1.0 - 2.0 * self.dx
        xn = ti.min(ti.max(xn, lo), hi)
        Jn = self._next_J(b, p, dt, new_C)
        self.x[b, p] = xn
        self.v[b, p] = new_v
        self.C[b, p] = new_C
        self.J[b, p] = Jn
        if ti.static(owned):
            pb = self.pbox[b]
            self.pbox[b] = ti.Vector([ti.min(pb[0], xn[0]), ti.max(pb[1], xn[0]), ti.min(pb[2], xn[1]), ti.max(pb[3], xn[1])])

    # ------------------------------------------------- owned layout (CPU): one launch
    @ti.kernel
    def _step_owned(self, n_ctrl: ti.i32, n_sub: ti.i32, dt: ti.f32):
        # Taichi's CPU backend hands loop iterations to threads in blocks of up to 512
        # (loop_config(block_dim=...) does not change that), so a plain ``for b in range(B)``
        # runs every scene on one thread. Spacing scenes 512 iterations apart puts each in
        # its own block.
        for t in range(self.B * SCENE_STRIDE):
            if t % SCENE_STRIDE != 0:
                continue
            b = t // SCENE_STRIDE
            for _ in range(n_ctrl):
                if self.active[b] == 1:
                    self._begin_control_step(b)
                for s in range(n_sub):
                    if self.active[b] == 1:
                        self._grid_box_from_particles(b)
                        gb = self.gbox[b]
                        for i in range(gb[0], gb[1] + 1):
                            for j in range(gb[2], gb[3] + 1):
                                self._clear_node(b, i, j)
                        for p in range(self.n_part[b]):
                            self._p2g(b, p, dt, True)
                        self.fluid_mass[b] = 0.0
                        for i in range(gb[0], gb[1] + 1):
                            for j in range(gb[2], gb[3] + 1):
                                self._grid_node(b, i, j, dt, True)
                        self._couple_balls(b, dt)
                        # bodies move before G2P, so particles are projected out of where they now are
                        self._rigid_step(b, dt)
                        self._spoon_kinematics(b, dt)
                        self.pbox[b] = ti.Vector([1e9, -1e9, 1e9, -1e9])
                        for p in range(self.n_part[b]):
                            self._g2p(b, p, dt, True)
                        self.time[b] += dt
                        if self.diverged[b] != 0:
                            self.active[b] = 0

    # -------------------------------------------- atomic layout (GPU): per-phase launches
    @ti.kernel
    def _k_clear(self):
        for b in range(self.B):
            self.fluid_mass[b] = 0.0
        for b, i, j in self.grid_m:
            self._clear_node(b, i, j)

    @ti.kernel
    def _k_grid(self, dt: ti.f32):
        for b, i, j in self.grid_m:
            if self.active[b] == 1:
                self._grid_node(b, i, j, dt, False)

    @ti.kernel
    def _k_bodies(self, dt: ti.f32):
        for b in range(self.B):
            if self.active[b] == 1:
                self._couple_balls(b, dt)
                self._rigid_step(b, dt)
                self._spoon_kinematics(b, dt)

    def _step_atomic(self, n_ctrl: int, n_sub: int, dt: float):
        for _ in range(n_ctrl):
            self._k_begin()
            for _ in range(n_sub):
                self._k_clear()
                self._k_p2g(dt)
                self._k_grid(dt)
                self._k_bodies(dt)
                self._k_g2p(dt)
                self._k_end(dt)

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
                self._clear_node(b, i, j)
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

    # ------------------------------------------------------------------- step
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

    def grid_velocity(self) -> torch.Tensor:
        """(B, 2, H, W) grid velocity (vx, vy) after the last substep; row 0 is the tank's floor.

        Nodes without water read 0. A frozen (diverged) scene reads 0 everywhere.
        """
        out = torch.zeros((self.B, 2, self.n, self.n), dtype=torch.float32)
        self._k_export_grid(out)
        dead = self.diverged.to_torch() != 0
        if dead.any():
            out[dead] = 0.0
        return out

    def _fluid_mass(self) -> torch.Tensor:
        return self.fluid_mass.to_torch()

    def particles(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Particle positions (B, P, 2), velocities (B, P, 2) and a (B, P) mask of the live ones."""
        n = self.n_part.to_torch().long()
        mask = torch.arange(self.P)[None, :] < n[:, None]
        return self.x.to_torch(), self.v.to_torch(), mask

    def particle_J(self) -> torch.Tensor:
        """(B, P) volume ratio J of every particle slot (1 is uncompressed)."""
        return self.J.to_torch()
