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


import math
from dataclasses import asdict

import taichi as ti
import torch

from ..core.batching import BatchedScenes
from ..core.mpm import SCENE_STRIDE, MPMLayouts, resolve_layout
from .config import MPM3DConfig
from .params import DEFAULT_BALL_RADIUS_3D, SceneParams3D
from ..core.runtime import ensure_taichi
from .state import SimState3D, DIVERGENCE_REASONS
from . import layout as _layout

_AXES = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
_BLOCK = 4  # cells per side of a grid block: owned-layout grid loops visit only blocks holding water


@ti.func
def _is_finite(x):
    return (x == x) and (ti.abs(x) < 1e30)


@ti.func
def _bspline(d):
    """Quadratic B-spline weight of a node at offset d (cells) from the particle."""
    a = ti.abs(d)
    return ti.select(a < 0.5, 0.75 - a * a, 0.5 * (1.5 - a) * (1.5 - a))


@ti.func
def _finite3(v):
    return _is_finite(v[0]) and _is_finite(v[1]) and _is_finite(v[2])


@ti.data_oriented
class MPMSimulator3D(MPMLayouts, BatchedScenes):
    """B scenes of 3D water, spouts and balls, stepped together.

    Typical use::

        sim = MPMSimulator3D(MPM3DConfig(resolution=80, batch_size=4))
        sim.reset(SceneParams3D.sample(4, generator=torch.Generator().manual_seed(0)))
        cmd = torch.zeros(4, 2, 4); cmd[..., 3] = 0.8   # (a_X, a_Z, a_w, flux) per spout
        for _ in range(250):
            sim.step(cmd)
        state = sim.state()                               # torch tensors, see SimState3D
    """

    divergence_reasons = DIVERGENCE_REASONS

    def __init__(self, config: MPM3DConfig | None = None, **overrides):
        cfg = config if config is not None else MPM3DConfig()
        if overrides:
            cfg = MPM3DConfig(**{**asdict(cfg), **overrides})
        self.cfg = cfg.validate()
        self.runtime = ensure_taichi(cfg.arch)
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
        self.drain_y = cfg.drain_height
        self.has_strainer = cfg.strainer_height is not None
        self.strainer_y = float(cfg.strainer_height) if self.has_strainer else -1.0
        self.spout_y = cfg.nozzle_height
        self.nozzle_area = math.pi * cfg.nozzle_radius**2
        self._vel_lo = [float(v) for v in cfg.spout_velocity_bounds[0]]
        self._vel_hi = [float(v) for v in cfg.spout_velocity_bounds[1]]
        self._pos_lo = [float(v) for v in cfg.position_bounds[0]]
        self._pos_hi = [float(v) for v in cfg.position_bounds[1]]
        self._lattice = self._nozzle_lattice()
        self.L = self._lattice.shape[0]
        self._alloc()
        self._init_static()
        self._params: SceneParams3D | None = None
        self._has_reset = False

    def _nozzle_lattice(self) -> torch.Tensor:
        """(L, 3) lattice offsets (i, j, radius^2) in units of h inside the full nozzle, nearest first."""
        R = self.cfg.nozzle_radius / self.h
        k = int(math.ceil(R)) + 1
        ij = torch.stack(torch.meshgrid(torch.arange(-k, k + 1), torch.arange(-k, k + 1), indexing="ij"), -1).reshape(-1, 2).float()
        r2 = (ij**2).sum(-1)
        keep = r2 <= R * R + 1e-6
        ij, r2 = ij[keep], r2[keep]
        order = torch.argsort(r2 + 1e-3 * torch.arange(r2.numel()), stable=True)
        return torch.cat([ij[order], r2[order, None]], -1)

    # ------------------------------------------------------------------ fields
    def _alloc(self):
        B, P, Nb, Sb, Kb = self.B, self.P, self._nb, self._sb, self._kb
        X, Y, Z = self.grid_shape
        f32 = ti.f32
        self.x = ti.Vector.field(3, f32, shape=(B, P))
        self.v = ti.Vector.field(3, f32, shape=(B, P))
        self.C = ti.Matrix.field(3, 3, f32, shape=(B, P))
        self.J = ti.field(f32, shape=(B, P))
        self.alive = ti.field(ti.i32, shape=(B, P))
        self.n_part = ti.field(ti.i32, shape=B)
        self.grid_v = ti.Vector.field(3, f32, shape=(B, X, Y, Z))
        self.grid_m = ti.field(f32, shape=(B, X, Y, Z))
        self.grid_flag = ti.field(ti.i32, shape=(B, X, Y, Z))
        self.pbox = ti.Vector.field(6, f32, shape=B)  # xmin, xmax, ymin, ymax, zmin, zmax
        self.gbox = ti.Vector.field(6, ti.i32, shape=B)  # i0, i1, j0, j1, k0, k1 (inclusive)
        self.active = ti.field(ti.i32, shape=B)
        self.diverged = ti.field(ti.i32, shape=B)
        self.time = ti.field(ti.f64, shape=B)
        self.fluid_mass = ti.field(f32, shape=B)
        self.gravity = ti.field(f32, shape=B)
        self.stiffness = ti.field(f32, shape=B)
        self.jet_speed = ti.field(f32, shape=B)
        self.emitted = ti.field(ti.i32, shape=B)
        self.recycled = ti.field(ti.i32, shape=B)
        self.cuboid = ti.Vector.field(6, f32, shape=B)
        self.cuboid_on = ti.field(ti.i32, shape=B)
        # balls
        self.bx = ti.Vector.field(3, f32, shape=(B, Nb))
        self.bv = ti.Vector.field(3, f32, shape=(B, Nb))
        self.bq = ti.Vector.field(4, f32, shape=(B, Nb))  # (w, x, y, z)
        self.bw = ti.Vector.field(3, f32, shape=(B, Nb))
        self.br = ti.field(f32, shape=(B, Nb))
        self.bmass = ti.field(f32, shape=(B, Nb))
        self.bactive = ti.field(ti.i32, shape=(B, Nb))
        self.bimpulse = ti.Vector.field(3, f32, shape=(B, Nb))
        self.bcontact = ti.field(ti.i32, shape=(B, Nb, 5))
        self.bkey = ti.field(ti.i32, shape=(B, Nb))  # key touched in the last substep, -1 none
        # keys
        self.key_box = ti.Vector.field(6, f32, shape=Kb)
        self.key_hits = ti.field(ti.i32, shape=(B, Kb, Nb))
        self.key_time = ti.field(f32, shape=(B, Kb, Nb))
        # spouts
        self.sp_q = ti.Vector.field(3, f32, shape=(B, Sb))
        self.sp_v = ti.Vector.field(3, f32, shape=(B, Sb))
        self.sp_cmd = ti.Vector.field(3, f32, shape=(B, Sb))
        self.sp_flux = ti.field(f32, shape=(B, Sb))
        self.sp_acc = ti.field(f32, shape=(B, Sb))
        self.lat = ti.Vector.field(3, f32, shape=self.L)
        # owned layout: blocks of _BLOCK^3 cells that particles' stencils touch, double-buffered:
        # set bpar[b] is used by this substep's grid loops while G2P marks the other one
        self.nblk = tuple((n + _BLOCK - 1) // _BLOCK for n in self.grid_shape)
        self.blk = ti.field(ti.i32, shape=(B, 2) + self.nblk)
        self.bpar = ti.field(ti.i32, shape=B)

    def _init_static(self):
        self.lat.from_torch(self._lattice.contiguous())
        boxes = torch.tensor(self.cfg.key_boxes, dtype=torch.float32) if self.K else torch.full((1, 6), -10.0)
        self.key_box.from_torch(boxes.contiguous())

    # --------------------------------------------------------------- helpers
    @ti.func
    def _grid_box_from_particles(self, b):
        pb = self.pbox[b]
        if pb[0] > pb[1]:  # no particles: an empty box
            self.gbox[b] = ti.Vector([1, 0, 1, 0, 1, 0])
        else:
            i0 = ti.max(ti.cast(pb[0] * self.inv_dx - 0.5, ti.i32), 0)
            i1 = ti.min(ti.cast(pb[1] * self.inv_dx - 0.5, ti.i32) + 2, self.nx - 1)
            j0 = ti.max(ti.cast(pb[2] * self.inv_dx - 0.5, ti.i32), 0)
            j1 = ti.min(ti.cast(pb[3] * self.inv_dx - 0.5, ti.i32) + 2, self.ny - 1)
            k0 = ti.max(ti.cast(pb[4] * self.inv_dx - 0.5, ti.i32), 0)
            k1 = ti.min(ti.cast(pb[5] * self.inv_dx - 0.5, ti.i32) + 2, self.nz - 1)
            self.gbox[b] = ti.Vector([i0, i1, j0, j1, k0, k1])

    @ti.func
    def _grow_pbox(self, b, p):
        pb = self.pbox[b]
        self.pbox[b] = ti.Vector([ti.min(pb[0], p[0]), ti.max(pb[1], p[0]), ti.min(pb[2], p[1]),
                                  ti.max(pb[3], p[1]), ti.min(pb[4], p[2]), ti.max(pb[5], p[2])])

    @ti.func
    def _mark_blocks(self, b, pos, par):
        """Flag the blocks that the 3x3x3 stencil of a particle at ``pos`` touches."""
        base = ti.cast(pos * self.inv_dx - 0.5, ti.i32)
        lo = base // _BLOCK
        hi = (base + 2) // _BLOCK
        for i in range(lo[0], hi[0] + 1):
            for j in range(lo[1], hi[1] + 1):
                for k in range(lo[2], hi[2] + 1):
                    self.blk[b, par, i, j, k] = 1

    @ti.func
    def _node_live(self, b, i, j, k, par):
        """Node written by this substep's P2G (owned layout: in a flagged block)."""
        return self.blk[b, par, i // _BLOCK, j // _BLOCK, k // _BLOCK] == 1

    @ti.func
    def _block_range(self, b):
        gb = self.gbox[b]
        return (gb[0] // _BLOCK, gb[1] // _BLOCK, gb[2] // _BLOCK, gb[3] // _BLOCK, gb[4] // _BLOCK, gb[5] // _BLOCK)

    @ti.func
    def _clear_node(self, b, i, j, k):
        self.grid_v[b, i, j, k] = ti.Vector([0.0, 0.0, 0.0])
        self.grid_m[b, i, j, k] = 0.0
        self.grid_flag[b, i, j, k] = 0

    @ti.func
    def _spout_frame(self, b, s):
        q = self.sp_q[b, s]
        c, sn = ti.cos(q[2]), ti.sin(q[2])
        nozzle = ti.Vector([q[0], self.spout_y, q[1]])
        d = ti.Vector([c, sn, 0.0])
        e1 = ti.Vector([-sn, c, 0.0])
        return nozzle, d, e1

    # --------------------------------------------------------------- phases
    @ti.func
    def _begin_control_step(self, b):
        for k in range(self._nb):
            self.bimpulse[b, k] = ti.Vector([0.0, 0.0, 0.0])
            for c in ti.static(range(5)):
                self.bcontact[b, k, c] = 0
            for kk in range(self._kb):
                self.key_hits[b, kk, k] = 0
                self.key_time[b, kk, k] = 0.0

    @ti.func
    def _emit(self, b, dt, owned: ti.template()):
        """Each spout emits whole lattice layers of its column at its volume flux f * A * jet_speed."""
        jet = self.jet_speed[b]
        e2 = ti.Vector([0.0, 0.0, 1.0])
        R2 = (self.cfg.nozzle_radius / self.h) ** 2
        for s in range(self.S):
            f = ti.min(ti.max(self.sp_flux[b, s], 0.0), 1.0)
            if f > 0.0:
                r2 = f * R2
                npts = 1
                for l in range(self.L):
                    if self.lat[l][2] <= r2 + 1e-6:
                        npts = l + 1
                spacing = npts * self.p_vol / (f * self.nozzle_area)  # layer spacing for the exact flux
                acc = self.sp_acc[b, s] + jet * dt
                nozzle, d, e1 = self._spout_frame(b, s)
                while acc >= spacing and self.n_part[b] + npts <= self.P:
                    acc -= spacing
                    base = nozzle + acc * d
                    n0 = self.n_part[b]
                    for l in range(npts):
                        o = self.lat[l]
                        p = n0 + l
                        pos = base + (o[0] * self.h) * e1 + (o[1] * self.h) * e2
                        self.x[b, p] = pos
                        self.v[b, p] = jet * d
                        self.C[b, p] = ti.Matrix.zero(ti.f32, 3, 3)
                        self.J[b, p] = 1.0
                        self.alive[b, p] = 1
                        if ti.static(owned):
                            self._grow_pbox(b, pos)
                            self._mark_blocks(b, pos, self.bpar[b])
                    self.n_part[b] = n0 + npts
                    self.emitted[b] += npts
                self.sp_acc[b, s] = ti.min(acc, spacing)
            else:
                self.sp_acc[b, s] = 0.0

    @ti.func
    def _p2g(self, b, p, dt, owned: ti.template()):
        if self.alive[b, p] == 1:
            xp = self.x[b, p]
            base = ti.cast(xp * self.inv_dx - 0.5, ti.i32)
            fx = xp * self.inv_dx - ti.cast(base, ti.f32)
            stress = -dt * 4.0 * self.stiffness[b] * self.p_vol * (self.J[b, p] - 1.0) * self.inv_dx * self.inv_dx
            affine = ti.Matrix.identity(ti.f32, 3) * stress + self.p_mass * self.C[b, p]
            mv = self.p_mass * self.v[b, p]
            # Plain loops with the weights computed from the offsets (no ti.static unroll, no local
            # arrays): Taichi compiles 27x less IR and the values stay in registers.
            for i in range(3):
                di = ti.cast(i, ti.f32) - fx[0]
                wi = _bspline(di)
                for j in range(3):
                    dj = ti.cast(j, ti.f32) - fx[1]
                    wij = wi * _bspline(dj)
                    for k in range(3):
                        dk = ti.cast(k, ti.f32) - fx[2]
                        weight = wij * _bspline(dk)
                        dpos = ti.Vector([di, dj, dk]) * self.dx
                        I = base + ti.Vector([i, j, k])
                        dm = weight * (mv + affine @ dpos)
                        if ti.static(owned):
                            self.grid_v[b, I[0], I[1], I[2]] = self.grid_v[b, I[0], I[1], I[2]] + dm
                            self.grid_m[b, I[0], I[1], I[2]] = self.grid_m[b, I[0], I[1], I[2]] + weight * self.p_mass
                        else:
                            ti.atomic_add(self.grid_v[b, I[0], I[1], I[2]], dm)
                            ti.atomic_add(self.grid_m[b, I[0], I[1], I[2]], weight * self.p_mass)

    @ti.func
    def _wall_bc(self, i, j, k, v):
        I = ti.Vector([i, j, k])
        for d in ti.static(range(3)):
            # with a drain the floor is open to the water (balls still land on it): water that
            # reaches it leaves instead of piling up in the wall cells
            if ti.static(d != 1 or not self.cfg.drain):
                if I[d] < self.bound and v[d] < 0:
                    v[d] = 0.0
            if I[d] > self.grid_shape[d] - 1 - self.bound and v[d] > 0:
                v[d] = 0.0
        return v

    @ti.func
    def _grid_node(self, b, i, j, k, dt, owned: ti.template()):
        m = self.grid_m[b, i, j, k]
        if m > 0:
            if ti.static(owned):
                self.fluid_mass[b] = self.fluid_mass[b] + m
            else:
                ti.atomic_add(self.fluid_mass[b], m)
            v = self.grid_v[b, i, j, k] / m
            v[1] -= dt * self.gravity[b]
            self.grid_v[b, i, j, k] = self._wall_bc(i, j, k, v)

    @ti.func
    def _couple_balls(self, b, dt, owned: ti.template()):
        """Gravity and the implicit ball/water exchange (an inelastic collision with the nodes it touches)."""
        gb = self.gbox[b]
        for k in range(self.N):
            if self.bactive[b, k] == 1:
                c = self.bx[b, k]
                r = self.br[b, k]
                mb = self.bmass[b, k]
                V = self.bv[b, k] + ti.Vector([0.0, -dt * self.gravity[b], 0.0])
                band = self.coupling_band
                reach = r + band + 1.5 * self.dx
                lo = ti.cast((c - reach) * self.inv_dx, ti.i32)
                hi = ti.cast((c + reach) * self.inv_dx, ti.i32) + 1
                i0, i1 = ti.max(lo[0], gb[0]), ti.min(hi[0], gb[1])
                j0, j1 = ti.max(lo[1], gb[2]), ti.min(hi[1], gb[3])
                k0, k1 = ti.max(lo[2], gb[4]), ti.min(hi[2], gb[5])
                A = ti.Matrix.identity(ti.f32, 3) * mb
                rhs = mb * V
                any_contact = 0
                for i in range(i0, i1 + 1):
                    for j in range(j0, j1 + 1):
                        for l in range(k0, k1 + 1):
                            m = self.grid_m[b, i, j, l]
                            if ti.static(owned):
                                if not self._node_live(b, i, j, l, self.bpar[b]):
                                    m = 0.0  # a stale node outside this substep's blocks
                            if m > 0:
                                d = ti.Vector([i * self.dx, j * self.dx, l * self.dx]) - c
                                dist = d.norm()
                                if dist < reach:
                                    self.grid_flag[b, i, j, l] = 1
                                if dist < r + band and dist > 1e-9:
                                    nrm = d / dist
                                    vg = self.grid_v[b, i, j, l]
                                    if (vg - V).dot(nrm) < 0.0:
                                        A += m * nrm.outer_product(nrm)
                                        rhs += m * vg.dot(nrm) * nrm
                                        any_contact = 1
                if any_contact == 1:
                    Vn = A.inverse() @ rhs
                    for i in range(i0, i1 + 1):
                        for j in range(j0, j1 + 1):
                            for l in range(k0, k1 + 1):
                                m = self.grid_m[b, i, j, l]
                                if ti.static(owned):
                                    if not self._node_live(b, i, j, l, self.bpar[b]):
                                        m = 0.0
                                if m > 0:
                                    d = ti.Vector([i * self.dx, j * self.dx, l * self.dx]) - c
                                    dist = d.norm()
                                    if dist < r + band and dist > 1e-9:
                                        nrm = d / dist
                                        vg = self.grid_v[b, i, j, l]
                                        if (vg - V).dot(nrm) < 0.0:
                                            vg += (Vn - vg).dot(nrm) * nrm
                                            self.grid_v[b, i, j, l] = self._wall_bc(i, j, l, vg)
                    self.bimpulse[b, k] = self.bimpulse[b, k] + mb * (Vn - V)
                    V = Vn
                self.bv[b, k] = V

    @ti.func
    def _g2p(self, b, p, dt, owned: ti.template()):
        if self.alive[b, p] == 1:
            xp = self.x[b, p]
            base = ti.cast(xp * self.inv_dx - 0.5, ti.i32)
            fx = xp * self.inv_dx - ti.cast(base, ti.f32)
            new_v = ti.Vector.zero(ti.f32, 3)
            new_C = ti.Matrix.zero(ti.f32, 3, 3)
            for i in range(3):
                di = ti.cast(i, ti.f32) - fx[0]
                wi = _bspline(di)
                for j in range(3):
                    dj = ti.cast(j, ti.f32) - fx[1]
                    wij = wi * _bspline(dj)
                    for k in range(3):
                        dk = ti.cast(k, ti.f32) - fx[2]
                        weight = wij * _bspline(dk)
                        g_v = self.grid_v[b, base[0] + i, base[1] + j, base[2] + k]
                        new_v += weight * g_v
                        new_C += 4.0 * self.inv_dx * weight * g_v.outer_product(ti.Vector([di, dj, dk]))
            xn = xp + dt * new_v
            if self.grid_flag[b, base[0] + 1, base[1] + 1, base[2] + 1] == 1:
                for q in range(self.N):
                    if self.bactive[b, q] == 1:
                        d = xn - self.bx[b, q]
                        r = self.br[b, q]
                        d2 = d.norm_sqr()
                        if d2 < r * r:
                            dist = ti.sqrt(d2)
                            nrm = ti.Vector([0.0, 1.0, 0.0])
                            if dist > 1e-9:
                                nrm = d / dist
                            xn = self.bx[b, q] + nrm * r
                            vn = (new_v - self.bv[b, q]).dot(nrm)
                            if vn < 0.0:
                                new_v -= vn * nrm
                                # the ball takes the momentum the particle lost, so the exchange
                                # conserves momentum (a thin jet mostly acts through this path);
                                # serial per scene in the owned layout: a Gauss-Seidel inelastic collision
                                imp = self.p_mass * vn * nrm
                                if ti.static(owned):
                                    self.bv[b, q] = self.bv[b, q] + imp / self.bmass[b, q]
                                    self.bimpulse[b, q] = self.bimpulse[b, q] + imp
                                else:
                                    ti.atomic_add(self.bv[b, q], imp / self.bmass[b, q])
                                    ti.atomic_add(self.bimpulse[b, q], imp)
            ok = _finite3(xn) and _finite3(new_v)
            if not ok:
                self.diverged[b] = 1
                xn = xp
                new_v = ti.Vector.zero(ti.f32, 3)
                new_C = ti.Matrix.zero(ti.f32, 3, 3)
            elif new_v.norm_sqr() > self.speed_limit * self.speed_limit:
                self.diverged[b] = 2
            for d in ti.static(range(3)):
                xn[d] = ti.min(ti.max(xn[d], self.dx), (self.grid_shape[d] - 2) * self.dx)
            Jn = self._next_J(b, p, dt, new_C)
            self.x[b, p] = xn
            self.v[b, p] = new_v
            self.C[b, p] = new_C
            self.J[b, p] = Jn
            if ti.static(self.cfg.drain):
                if xn[1] < self.drain_y:  # drained: the slot goes back to the spouts at compaction
                    self.alive[b, p] = 0
                    if ti.static(owned):
                        self.recycled[b] += 1
                    else:
                        ti.atomic_add(self.recycled[b], 1)
            if ti.static(owned):
                if self.alive[b, p] == 1:
                    self._grow_pbox(b, xn)
                    self._mark_blocks(b, xn, 1 - self.bpar[b])

    @ti.func
    def _compact(self, b):
        """Move live particles to the front; drained slots become free for the spouts."""
        n = self.n_part[b]
        p = 0
        while p < n:
            if self.alive[b, p] == 0:
                n -= 1
                if p < n:
                    self.x[b, p] = self.x[b, n]
                    self.v[b, p] = self.v[b, n]
                    self.C[b, p] = self.C[b, n]
                    self.J[b, p] = self.J[b, n]
                    self.alive[b, p] = self.alive[b, n]
                self.alive[b, n] = 0
            else:
                p += 1
        self.n_part[b] = n

    @ti.func
    def _contact(self, b, k, nrm, pen, kind):
        """Impulse (restitution, Coulomb friction) and projection of ball k against a static surface."""
        r = self.br[b, k]
        m = self.bmass[b, k]
        inertia = 0.4 * m * r * r
        rc = -r * nrm
        V = self.bv[b, k]
        om = self.bw[b, k]
        vrel = V + om.cross(rc)
        vn = vrel.dot(nrm)
        if vn < 0.0:
            jn = -(1.0 + self.cfg.restitution) * vn * m
            vt = vrel - vn * nrm
            vtn = vt.norm()
            imp = jn * nrm
            if vtn > 1e-9:
                t = vt / vtn
                kt = 1.0 / m + r * r / inertia
                jt = ti.min(vtn / kt, self.cfg.friction * jn)
                imp -= jt * t
                om += rc.cross(-jt * t) / inertia
            V += imp / m
        self.bv[b, k] = V
        self.bw[b, k] = om
        self.bx[b, k] = self.bx[b, k] + pen * nrm
        self.bcontact[b, k, kind] = 1

    @ti.func
    def _surface(self, b, k, f):
        """Penetration, normal and contact kind of ball k with static surface f (pen <= 0: none).

        f = 0..5: the box's faces (-x, +x, -y, +y, -z, +z); 6..11: the cuboid's
        faces, for a ball whose centre is inside the enabled cuboid; 12: the strainer.
        One loop over surfaces keeps a single inlined contact solve (Taichi compiles it once).
        """
        c = self.bx[b, k]
        r = self.br[b, k]
        pen = 0.0
        nrm = ti.Vector([0.0, 1.0, 0.0])
        kind = 0
        if f < 12:
            g = f % 6
            d = g // 2
            sign = 1.0 - 2.0 * (g % 2)  # +1 on a low face (normal points +axis), -1 on a high one
            e = ti.Vector([0.0, 0.0, 0.0])
            e[d] = sign
            lo = ti.Vector(self.wall_lo)
            hi = ti.Vector(self.wall_hi)
            ok = True
            if f >= 6:
                kind = 2
                cb = self.cuboid[b]
                lo = ti.Vector([cb[0], cb[1], cb[2]])
                hi = ti.Vector([cb[3], cb[4], cb[5]])
                ok = self.cuboid_on[b] == 1 and (c > lo).all() and (c < hi).all()
            if ok:
                nrm = e
                if g % 2 == 0:
                    pen = lo[d] - (c[d] - r)
                else:
                    pen = c[d] + r - hi[d]
        elif ti.static(self.has_strainer):
            kind = 3
            sy = self.strainer_y
            if c[1] >= sy:
                pen = sy - (c[1] - r)
            else:
                pen = c[1] + r - sy
                nrm = ti.Vector([0.0, -1.0, 0.0])
        return pen, nrm, kind

    @ti.func
    def _rigid_step(self, b, dt):
        for k in range(self.N):
            if self.bactive[b, k] == 1:
                r = self.br[b, k]
                for f in range(13):
                    pen, nrm, kind = self._surface(b, k, f)
                    if pen > 0.0:
                        self._contact(b, k, nrm, pen, kind)
                if ti.static(self.K > 0):
                    touching = -1
                    for kk in range(self.K):
                        bx = self.key_box[kk]
                        c = self.bx[b, k]
                        lo = ti.Vector([bx[0], bx[1], bx[2]])
                        hi = ti.Vector([bx[3], bx[4], bx[5]])
                        q = ti.min(ti.max(c, lo), hi)
                        d = c - q
                        dist = d.norm()
                        # in contact, or still within a quarter cell of the key it touched: one hit per contact
                        if dist < r or (self.bkey[b, k] == kk and dist < r + 0.25 * self.dx):
                            touching = kk
                        if dist < r:
                            nrm = ti.Vector([0.0, -1.0, 0.0])
                            pen = c[1] - lo[1] + r
                            if dist > 1e-9:
                                nrm = d / dist
                                pen = r - dist
                            if self.bkey[b, k] != kk:  # a new hit (not a resting contact)
                                if self.key_hits[b, kk, k] == 0:
                                    self.key_time[b, kk, k] = ti.cast(self.time[b], ti.f32) + dt
                                self.key_hits[b, kk, k] += 1
                                self.bkey[b, k] = kk
                            self._contact(b, k, nrm, pen, 4)
                    self.bkey[b, k] = touching
        for k in range(self.N):
            for l in range(k + 1, self.N):
                if self.bactive[b, k] == 1 and self.bactive[b, l] == 1:
                    d = self.bx[b, l] - self.bx[b, k]
                    rk, rl = self.br[b, k], self.br[b, l]
                    dist = d.norm()
                    if dist < rk + rl and dist > 1e-9:
                        nrm = d / dist
                        mk, ml = self.bmass[b, k], self.bmass[b, l]
                        ik, il = 0.4 * mk * rk * rk, 0.4 * ml * rl * rl
                        ck, cl = rk * nrm, -rl * nrm
                        vrel = (self.bv[b, l] + self.bw[b, l].cross(cl)) - (self.bv[b, k] + self.bw[b, k].cross(ck))
                        vn = vrel.dot(nrm)
                        if vn < 0.0:
                            jn = -(1.0 + self.cfg.restitution) * vn / (1.0 / mk + 1.0 / ml)
                            imp = jn * nrm
                            vt = vrel - vn * nrm
                            vtn = vt.norm()
                            if vtn > 1e-9:
                                t = vt / vtn
                                kt = 1.0 / mk + 1.0 / ml + rk * rk / ik + rl * rl / il
                                jt = ti.min(vtn / kt, self.cfg.friction * jn)
                                imp -= jt * t
                                self.bw[b, l] = self.bw[b, l] + cl.cross(-jt * t) / il
                                self.bw[b, k] = self.bw[b, k] - ck.cross(-jt * t) / ik
                            self.bv[b, l] = self.bv[b, l] + imp / ml
                            self.bv[b, k] = self.bv[b, k] - imp / mk
                        pen = rk + rl - dist
                        wk = (1.0 / mk) / (1.0 / mk + 1.0 / ml)
                        self.bx[b, k] = self.bx[b, k] - wk * pen * nrm
                        self.bx[b, l] = self.bx[b, l] + (1.0 - wk) * pen * nrm
                        self.bcontact[b, k, 1] = 1
                        self.bcontact[b, l, 1] = 1
        for k in range(self.N):
            if self.bactive[b, k] == 1:
                V = self.bv[b, k]
                om = self.bw[b, k]
                if not (_finite3(V) and _finite3(om)):
                    self.diverged[b] = 4
                    self.bv[b, k] = ti.Vector.zero(ti.f32, 3)
                    self.bw[b, k] = ti.Vector.zero(ti.f32, 3)
                elif V.norm_sqr() > self.speed_limit * self.speed_limit:
                    self.diverged[b] = 4
                xn = self.bx[b, k] + dt * self.bv[b, k]
                for d in ti.static(range(3)):
                    xn[d] = ti.min(ti.max(xn[d], 0.0), self.grid_shape[d] * self.dx)
                self.bx[b, k] = xn
                # dq/dt = 0.5 (0, omega) * q
                q = self.bq[b, k]
                om = self.bw[b, k]
                qv = ti.Vector([q[1], q[2], q[3]])
                dw = -om.dot(qv)
                dv = q[0] * om + om.cross(qv)
                qn = q + 0.5 * dt * ti.Vector([dw, dv[0], dv[1], dv[2]])
                self.bq[b, k] = qn / ti.max(qn.norm(), 1e-12)

    @ti.func
    def _spout_kinematics(self, b, dt):
        vlo = ti.Vector(self._vel_lo)
        vhi = ti.Vector(self._vel_hi)
        plo = ti.Vector(self._pos_lo)
        phi = ti.Vector(self._pos_hi)
        for s in range(self.S):
            vel = ti.min(ti.max(self.sp_v[b, s] + dt * self.sp_cmd[b, s], vlo), vhi)
            pose = self.sp_q[b, s] + dt * vel
            for d in ti.static(range(3)):
                if pose[d] < plo[d]:
                    pose[d] = plo[d]
                    vel[d] = ti.max(vel[d], 0.0)
                if pose[d] > phi[d]:
                    pose[d] = phi[d]
                    vel[d] = ti.min(vel[d], 0.0)
            self.sp_q[b, s] = pose
            self.sp_v[b, s] = vel

    # ------------------------------------------------- owned layout (CPU): one launch
    @ti.kernel
    def _step_owned(self, n_ctrl: ti.i32, n_sub: ti.i32, dt: ti.f32):
        # Scenes sit 512 iterations apart so Taichi's CPU blocks give each its own thread.
        for t in range(self.B * SCENE_STRIDE):
            if t % SCENE_STRIDE != 0:
                continue
            b = t // SCENE_STRIDE
            for _ in range(n_ctrl):
                if self.active[b] == 1:
                    self._begin_control_step(b)
                for s in range(n_sub):
                    if self.active[b] == 1:
                        self._emit(b, dt, True)
                        self._grid_box_from_particles(b)
                        par = self.bpar[b]
                        bi0, bi1, bj0, bj1, bk0, bk1 = self._block_range(b)
                        for bi in range(bi0, bi1 + 1):
                            for bj in range(bj0, bj1 + 1):
                                for bk in range(bk0, bk1 + 1):
                                    if self.blk[b, par, bi, bj, bk] == 1:
                                        for i in range(bi * _BLOCK, ti.min(bi * _BLOCK + _BLOCK, self.nx)):
                                            for j in range(bj * _BLOCK, ti.min(bj * _BLOCK + _BLOCK, self.ny)):
                                                for k in range(bk * _BLOCK, ti.min(bk * _BLOCK + _BLOCK, self.nz)):
                                                    self._clear_node(b, i, j, k)
                        for p in range(self.n_part[b]):
                            self._p2g(b, p, dt, True)
                        self.fluid_mass[b] = 0.0
                        for bi in range(bi0, bi1 + 1):
                            for bj in range(bj0, bj1 + 1):
                                for bk in range(bk0, bk1 + 1):
                                    if self.blk[b, par, bi, bj, bk] == 1:
                                        for i in range(bi * _BLOCK, ti.min(bi * _BLOCK + _BLOCK, self.nx)):
                                            for j in range(bj * _BLOCK, ti.min(bj * _BLOCK + _BLOCK, self.ny)):
                                                for k in range(bk * _BLOCK, ti.min(bk * _BLOCK + _BLOCK, self.nz)):
                                                    self._grid_node(b, i, j, k, dt, True)
                        self._couple_balls(b, dt, True)
                        self._rigid_step(b, dt)
                        self._spout_kinematics(b, dt)
                        # G2P marks the blocks of the particles' new stencils in the other set
                        for bi, bj, bk in ti.ndrange(self.nblk[0], self.nblk[1], self.nblk[2]):
                            self.blk[b, 1 - par, bi, bj, bk] = 0
                        self.pbox[b] = ti.Vector([1e9, -1e9, 1e9, -1e9, 1e9, -1e9])
                        for p in range(self.n_part[b]):
                            self._g2p(b, p, dt, True)
                        self.bpar[b] = 1 - par
                        self.time[b] += dt
                        if self.diverged[b] != 0:
                            self.active[b] = 0
                if self.active[b] == 1:
                    self._compact(b)

    # -------------------------------------------- atomic layout (GPU): per-phase launches
    @ti.kernel
    def _k_emit(self, dt: ti.f32):
        for b in range(self.B):
            if self.active[b] == 1:
                self._emit(b, dt, False)

    @ti.kernel
    def _k_clear(self):
        for b in range(self.B):
            self.fluid_mass[b] = 0.0
        for b, i, j, k in self.grid_m:
            self._clear_node(b, i, j, k)

    @ti.kernel
    def _k_grid(self, dt: ti.f32):
        for b, i, j, k in self.grid_m:
            if self.active[b] == 1:
                self._grid_node(b, i, j, k, dt, False)

    @ti.kernel
    def _k_bodies(self, dt: ti.f32):
        for b in range(self.B):
            if self.active[b] == 1:
                self._couple_balls(b, dt, False)
                self._rigid_step(b, dt)
                self._spout_kinematics(b, dt)

    @ti.kernel
    def _k_compact(self):
        for b in range(self.B):
            if self.active[b] == 1:
                self._compact(b)

    def _step_atomic(self, n_ctrl: int, n_sub: int, dt: float):
        for _ in range(n_ctrl):
            self._k_begin()
            for _ in range(n_sub):
                self._k_emit(dt)
                self._k_clear()
                self._k_p2g(dt)
                self._k_grid(dt)
                self._k_bodies(dt)
                self._k_g2p(dt)
                self._k_end(dt)
            self._k_compact()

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
            self.n_part[b] = npart[q]
            lo = ti.Vector([1e9, 1e9, 1e9])
            hi = ti.Vector([-1e9, -1e9, -1e9])
            for p in range(self.P):
                pos = ti.Vector([xp[q, p, 0], xp[q, p, 1], xp[q, p, 2]])
                self.x[b, p] = pos
                self.J[b, p] = jp[q, p]
                self.alive[b, p] = 0
                if p < npart[q]:
                    self.alive[b, p] = 1
                    lo = ti.min(lo, pos)
                    hi = ti.max(hi, pos)
                self.v[b, p] = ti.Vector.zero(ti.f32, 3)
                self.C[b, p] = ti.Matrix.zero(ti.f32, 3, 3)
            self.pbox[b] = ti.Vector([lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]])
            for i, j, k in ti.ndrange(self.nx, self.ny, self.nz):
                self._clear_node(b, i, j, k)
            self.bpar[b] = 0
            for bi, bj, bk in ti.ndrange(self.nblk[0], self.nblk[1], self.nblk[2]):
                self.blk[b, 0, bi, bj, bk] = 0
                self.blk[b, 1, bi, bj, bk] = 0
            for p in range(self.P):
                if p < npart[q]:
                    self._mark_blocks(b, self.x[b, p], 0)
            self.gbox[b] = ti.Vector([0, self.nx - 1, 0, self.ny - 1, 0, self.nz - 1])
            if full_grid == 0:
                self._grid_box_from_particles(b)
            self.gravity[b] = scal[q, 0]
            self.stiffness[b] = scal[q, 1]
            self.jet_speed[b] = scal[q, 2]
            self.cuboid[b] = ti.Vector([scal[q, 3], scal[q, 4], scal[q, 5], scal[q, 6], scal[q, 7], scal[q, 8]])
            self.cuboid_on[b] = ti.cast(scal[q, 9], ti.i32)
            self.fluid_mass[b] = npart[q] * self.p_mass
            self.emitted[b] = 0
            self.recycled[b] = 0
            self.time[b] = 0.0
            self.active[b] = 1
            self.diverged[b] = 0
            for k in range(self._nb):
                self.bx[b, k] = ti.Vector([balls[q, k, 0], balls[q, k, 1], balls[q, k, 2]])
                self.br[b, k] = balls[q, k, 3]
                self.bmass[b, k] = balls[q, k, 4]
                self.bactive[b, k] = ti.cast(balls[q, k, 5], ti.i32)
                self.bv[b, k] = ti.Vector([bvel[q, k, 0], bvel[q, k, 1], bvel[q, k, 2]])
                self.bq[b, k] = ti.Vector([1.0, 0.0, 0.0, 0.0])
                self.bw[b, k] = ti.Vector.zero(ti.f32, 3)
                self.bimpulse[b, k] = ti.Vector.zero(ti.f32, 3)
                self.bkey[b, k] = -1
                for c in ti.static(range(5)):
                    self.bcontact[b, k, c] = 0
                for kk in range(self._kb):
                    self.key_hits[b, kk, k] = 0
                    self.key_time[b, kk, k] = 0.0
            for s in range(self._sb):
                self.sp_q[b, s] = ti.Vector([spouts[q, s, 0], spouts[q, s, 1], spouts[q, s, 2]])
                self.sp_v[b, s] = ti.Vector.zero(ti.f32, 3)
                self.sp_cmd[b, s] = ti.Vector.zero(ti.f32, 3)
                self.sp_flux[b, s] = 0.0
                self.sp_acc[b, s] = 0.0

    def reset(self, params: SceneParams3D | None = None, env_ids=None, generator: torch.Generator | None = None) -> None:
        """Re-initialise some scenes (all by default) with new parameters and layouts.

        Args:
            params: parameters of the scenes being reset (first dim = their
                number); ``None`` uses :meth:`SceneParams3D.default` with every
                ball slot filled (radius at least 1.5 cells).
            env_ids: ``None`` (all), a (B,) bool mask or indices.
            generator: torch Generator for drawn ball layouts.

        The scenes not named keep their whole state. Spouts start at rest with
        zero flux.
        """
        ids = self._reset_ids(env_ids)
        if len(ids) == 0:
            return
        if params is None:
            radius = max(DEFAULT_BALL_RADIUS_3D, self.min_radius)  # coarse grids need bigger balls
            params = SceneParams3D.default(len(ids), max_balls=self.N, num_balls=self.N, ball_radius=radius)
        if not isinstance(params, SceneParams3D):
            raise ValueError(f"params must be a SceneParams3D; got {type(params).__name__}")
        if params.n != len(ids):
            raise ValueError(f"params describe {params.n} scenes but {len(ids)} scenes are being reset")
        params = params.validate(self.N, self.S, min_radius=self.min_radius, max_stiffness=self.cfg.max_stiffness,
                                 max_gravity=self.cfg.max_gravity, max_jet_speed=self.cfg.max_jet_speed)
        init = _layout.initial_layout_3d(self.cfg, params, self.P, generator=generator)
        n = params.n
        cub = params.cuboid if params.cuboid is not None else torch.zeros(n, 6)
        on = params.cuboid_enabled.float() if params.cuboid_enabled is not None else torch.zeros(n)
        scal = torch.cat([torch.stack([params.gravity, params.stiffness, params.jet_speed], -1), cub, on[:, None]], -1)
        ids_t = torch.as_tensor(ids, dtype=torch.int32)
        self._k_reset(ids_t, init.particles, init.J, init.num_particles.int().contiguous(), scal.float().contiguous(),
                      init.balls.contiguous(), init.ball_velocity.contiguous(), init.spouts.contiguous(),
                      1 if self.layout == "atomic" else 0)
        realised = params.replace(ball_position=init.balls[:, : self.N, :3].clone(),
                                  ball_velocity=init.ball_velocity[:, : self.N].clone(),
                                  spout_pose=init.spouts[:, : self.S].clone(),
                                  cuboid=cub.clone(), cuboid_enabled=on.bool())
        self._store_params(realised, ids_t)

    # ------------------------------------------------------------------- step
    def _check_command(self, command) -> tuple[torch.Tensor, torch.Tensor]:
        shape = (self.B, self.S, 4)
        if not isinstance(command, torch.Tensor):
            raise ValueError(f"command must be a torch.Tensor of shape {shape} = (scenes, spouts, [a_X, a_Z, a_w, flux]); "
                             f"got {type(command).__name__}")
        if tuple(command.shape) != shape:
            raise ValueError(f"command must have shape {shape} = (scenes, spouts, [a_X, a_Z, a_w, flux]); got {tuple(command.shape)}")
        if not command.is_floating_point():
            raise ValueError(f"command must be a floating-point tensor; got {command.dtype}")
        command = command.detach().to("cpu", torch.float32)
        if not torch.isfinite(command).all():
            bad = torch.nonzero(~torch.isfinite(command).reshape(self.B, -1).all(-1)).flatten().tolist()
            raise ValueError(f"command must be finite; scenes {bad} hold NaN or inf")
        lo = torch.tensor(self.cfg.spout_acceleration_bounds[0])
        hi = torch.tensor(self.cfg.spout_acceleration_bounds[1])
        acc = torch.maximum(torch.minimum(command[..., :3], hi), lo)
        flux = command[..., 3].clamp(0.0, 1.0)
        return acc, flux

    def _write_command(self, command: tuple[torch.Tensor, torch.Tensor]) -> None:
        acc, flux = command
        if self.S:
            self.sp_cmd.from_torch(acc.contiguous())
            self.sp_flux.from_torch(flux.contiguous())

    def scene_parameters(self, b: int) -> dict:
        """The physical parameters of scene ``b`` as plain numbers (for logs and errors)."""
        p = self._params
        nb = int(p.num_balls[b])
        return {
            "resolution": self.grid_shape,
            "gravity": float(p.gravity[b]),
            "stiffness": float(p.stiffness[b]),
            "jet_speed": float(p.jet_speed[b]),
            "num_balls": nb,
            "density_ratio": [round(float(x), 4) for x in p.density_ratio[b, :nb]],
            "ball_radius": [round(float(x), 4) for x in p.ball_radius[b, :nb]],
        }

    # ------------------------------------------------------------------- state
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

    def grid_velocity(self) -> torch.Tensor:
        """(B, 3, X, Y, Z) grid velocity after the last substep (index [.., i, j, k] is node (i, j, k) * dx).

        Nodes without water read 0; a frozen (diverged) scene reads 0 everywhere.
        """
        out = torch.zeros((self.B, 3) + tuple(self.grid_shape), dtype=torch.float32)
        self._k_export_grid(out)
        dead = self.diverged.to_torch() != 0
        if dead.any():
            out[dead] = 0.0
        return out

    def state(self, grid: bool = True) -> SimState3D:
        """Everything observable, as torch tensors on CPU.

        Args:
            grid: also export the (B, 3, X, Y, Z) grid velocity (the costly part).
        """
        if not self._has_reset:
            raise RuntimeError("call reset() before state()")
        N, S, K = self.N, self.S, self.K
        bx = self.bx.to_torch()[:, :N]
        balls = torch.cat([bx, self.bq.to_torch()[:, :N], self.bv.to_torch()[:, :N], self.bw.to_torch()[:, :N]], -1)
        mask = self.bactive.to_torch()[:, :N] == 1
        q = self.sp_q.to_torch()[:, :S]
        spouts = torch.cat([q, self.sp_v.to_torch()[:, :S], self.sp_flux.to_torch()[:, :S, None]], -1)
        pos = torch.stack([q[..., 0], torch.full_like(q[..., 0], self.spout_y), q[..., 1]], -1)
        direction = torch.stack([torch.cos(q[..., 2]), torch.sin(q[..., 2]), torch.zeros_like(q[..., 2])], -1)
        diverged = self.diverged.to_torch() != 0
        cub = self.cuboid.to_torch()
        on = self.cuboid_on.to_torch() == 1
        in_cub = ((bx > cub[:, None, :3]) & (bx < cub[:, None, 3:])).all(-1) & on[:, None] & mask
        radius = self.br.to_torch()[:, :N]
        state = SimState3D(
            balls=balls * mask[..., None],
            ball_mask=mask,
            ball_radius=radius * mask,
            spouts=spouts,
            spout_position=pos,
            spout_direction=direction,
            ball_fluid_force=self.bimpulse.to_torch()[:, :N] / self.cfg.control_dt * mask[..., None],
            contacts=(self.bcontact.to_torch()[:, :N] == 1) & mask[..., None],
            in_cuboid=in_cub,
            key_hits=self.key_hits.to_torch()[:, :K, :N].long(),
            key_hit_time=self.key_time.to_torch()[:, :K, :N],
            fluid_mass=self.fluid_mass.to_torch(),
            particle_count=self.n_part.to_torch().long(),
            emitted=self.emitted.to_torch().long(),
            recycled=self.recycled.to_torch().long(),
            time=self.time.to_torch().float(),
            diverged=diverged,
            grid_velocity=self.grid_velocity() if grid else None,
        )
        if diverged.any():
            state = state.sanitized(diverged)
        return state

    def particles(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Particle positions (B, P, 3), velocities (B, P, 3) and a (B, P) mask of the live ones."""
        n = self.n_part.to_torch().long()
        mask = (torch.arange(self.P)[None, :] < n[:, None]) & (self.alive.to_torch() == 1)
        return self.x.to_torch(), self.v.to_torch(), mask

    def particle_J(self) -> torch.Tensor:
        """(B, P) volume ratio J of every particle slot."""
        return self.J.to_torch()

    def render(self, scene: int = 0, size: int = 480, view: str = "front"):
        """An (H, W, 3) uint8 frame of one scene (see :mod:`torchrl_fluid.sim.render3d`)."""
        from .render import render_scene_3d

        return render_scene_3d(self, scene, size=size, view=view)
