"""Batched 2D weakly compressible SPH water (Becker & Teschner 2007) with coupled balls and the spoon.

A drop-in for :class:`~torchrl_fluid.sim.mpm2d.simulator.MPMSimulator2D`: the same scenes
(unit-square tank, up to ``max_balls`` rigid discs, the kinematic spoon driven
by acceleration commands), the same :class:`SceneParams2D`, the same
:class:`SimState2D` out and the same batched interface, so every 2D benchmark
can run on either solver. The paper uses it for zero-shot transfer to a
simulator never seen in training.

Method, per substep (``dt`` from the CFL condition, fixed per simulator):

1. boundary particles follow their bodies; every particle (water and boundary)
   is counting-sorted into a uniform grid of cells one smoothing length wide,
   serially per scene (integer work only, reproducible);
2. density by summation over the 5 rows of 5 neighbouring cells (each row one
   contiguous run of the sorted particles), which also records each particle's
   neighbour list for the force pass, with the boundary
   particles' volumes ``psi`` (Akinci et al. 2012, :mod:`.boundary`); Tait
   pressure ``p = K/7 ((rho/rho0)^7 - 1)``, clamped at 0 (no tension at the
   free surface), where ``K`` is the scene's ``stiffness``: the same bulk
   modulus, so the same sound speed ``c = sqrt(K / rho0)`` and compressibility,
   as MPM's ``p = K (1 - J)``;
3. forces: symmetric pressure gradient, laminar viscosity (Monaghan 2005,
   kinematic viscosity ``nu`` plus an artificial floor ``alpha h c / 8``),
   vorticity confinement (``f = eps N x omega``), gravity; a boundary
   particle gets the exact opposite of the pressure and viscous force it
   exerts (the boundary particle's pressure is the water particle's,
   extrapolated hydrostatically to where the boundary particle sits, as in
   Adami et al. 2012, so a body feels the pressure at its surface rather than
   half a spacing out), so the water's force and torque on each body is a sum
   over its boundary particles;
4. balls integrate the water's force and torque, then rigid contacts (walls,
   balls, spoon) as impulses with Coulomb friction; the spoon follows its
   command within Table 9's bounds and stops 3 cells short of every face;
5. water moves (symplectic Euler); a particle that ended inside a body is
   projected to its surface (a safeguard for fast impacts), and kept in the tank;
   the water is renumbered in cell order, so the next gathers walk memory in order
   (particle indices carry no identity across steps).

Every heavy loop is a gather (each particle writes only itself), so kernels run
parallel over (scene, particle) without float atomics on any backend; the cell
sort and the bodies run one thread per scene.
"""


import taichi as ti
import torch

from ..core.batching import SCENE_STRIDE
from ..core.ti_math import all_finite, cross2, perp, rotate2
from ..scene2d import layout as _layout
from ..scene2d.params import SceneParams2D
from ..scene2d.scenes import Scenes2D
from . import boundary as _bnd
from .config import SPH2DConfig
from .kernels import cubic_dw, cubic_w

MAX_NEIGHBOURS = 48  # per water particle; ~13 at rest, ~26 at twice the rest density (divergence)
EOS_EXPONENT = 7.0

SPH_DIVERGENCE_REASONS = {
    1: "non-finite particle state",
    2: "particle speed above h/dt (a particle moved more than a smoothing length in one substep)",
    3: "density above twice the rest density (extreme compression)",
    4: "non-finite or runaway ball velocity",
}


@ti.data_oriented
class SPHSimulator2D(Scenes2D):
    """B scenes of 2D WCSPH water, balls and a spoon, stepped together.

    Typical use::

        sim = SPHSimulator2D(SPH2DConfig(resolution=96, batch_size=8))
        sim.reset(SceneParams2D.sample(8, ranges=PAPER_SPH_RANGES))
        for _ in range(150):
            sim.step(torch.zeros(8, 3))          # spoon accelerations (x, y, angle)
        state = sim.state()                       # torch tensors, see SimState2D

    Args:
        config: an :class:`SPH2DConfig` (or keyword overrides of it).
    """

    divergence_reasons = SPH_DIVERGENCE_REASONS

    def __init__(self, config: SPH2DConfig | None = None, **overrides):
        self._init_scenes(SPH2DConfig, config, overrides)
        cfg = self.cfg
        self.h = cfg.spacing
        self.support = 2.0 * self.h
        self.rho0 = 1.0
        self.p_mass = _bnd.particle_mass(self.h, self.rho0)
        self.speed_limit = self.h / self.dt
        # resolution limits: a ball keeps a ring and a centre, a spoon a layer each side of its centre line
        self.min_thickness = 1.5 * self.h
        self.min_radius = 1.5 * self.h
        L = cfg.boundary_layers
        self.gamma = _bnd.wall_calibration(self.h, L, self.rho0)
        walls = _bnd.wall_points(self.wall_lo, self.wall_hi, self.h, L)
        self.NW = int(walls.shape[0])
        self.NBL = _bnd.ball_capacity(self.h, L)
        self.NS = _bnd.spoon_capacity(self.h, L)
        self.BALL0 = self.P + self.NW
        self.SP0 = self.BALL0 + self._nb * self.NBL
        self.T = self.SP0 + self.NS
        self.nc = 2 * self.n  # neighbour cells per side, one smoothing length h wide
        self._alloc()
        self._k_init_walls(walls.contiguous(), _bnd.psi_of(walls, self.h, self.rho0, self.gamma).contiguous())
        self._ball_cache: dict[float, tuple[torch.Tensor, torch.Tensor]] = {}

    # ------------------------------------------------------------------ fields
    def _alloc(self):
        B, P, T, Nb, nc = self.B, self.P, self.T, self._nb, self.nc
        f32 = ti.f32
        self.pos = ti.Vector.field(2, f32, shape=(B, T))  # water [0, P), walls, balls, spoon
        self.vel = ti.Vector.field(2, f32, shape=(B, T))
        self.local = ti.Vector.field(2, f32, shape=(B, T))  # body-frame offset of a boundary particle
        self.live = ti.field(ti.i32, shape=(B, T))
        self.psi = ti.field(f32, shape=(B, T))
        self.force = ti.Vector.field(2, f32, shape=(B, T))  # water's force on a boundary particle
        self.rho = ti.field(f32, shape=(B, P))
        self.prs = ti.field(f32, shape=(B, P))
        self.vort = ti.field(f32, shape=(B, P))
        self.acc = ti.Vector.field(2, f32, shape=(B, P))
        self.tmp_pos = ti.Vector.field(2, f32, shape=(B, P))  # scratch of the cell-order renumbering
        self.tmp_vel = ti.Vector.field(2, f32, shape=(B, P))
        self.tmp_rho = ti.field(f32, shape=(B, P))
        self.nbr = ti.field(ti.i32, shape=(B, P, MAX_NEIGHBOURS))  # neighbour lists of the density pass
        self.n_nbr = ti.field(ti.i32, shape=(B, P))
        self.cell_of = ti.field(ti.i32, shape=(B, T))
        self.entries = ti.field(ti.i32, shape=(B, T))
        self.cell_start = ti.field(ti.i32, shape=(B, nc * nc + 1))
        self.cell_fill = ti.field(ti.i32, shape=(B, nc * nc))
        self.eos_b = ti.field(f32, shape=B)  # Tait constant stiffness / 7
        self.nu = ti.field(f32, shape=B)  # effective kinematic viscosity
        self.vort_eps = ti.field(f32, shape=B)
        self.bcount = ti.field(ti.i32, shape=(B, Nb))  # boundary particles per ball
        self.s_count = ti.field(ti.i32, shape=B)  # boundary particles of the spoon
        self._alloc_bodies()  # balls, spoon, per-scene bookkeeping (scene2d.scenes.Scenes2D)

    @ti.kernel
    def _k_init_walls(self, pts: ti.types.ndarray(dtype=ti.f32, ndim=2), psi: ti.types.ndarray(dtype=ti.f32, ndim=1)):
        for b, j in ti.ndrange(self.B, self.T):
            self.live[b, j] = 0
            self.pos[b, j] = ti.Vector([0.5, 0.5])
            self.vel[b, j] = ti.Vector([0.0, 0.0])
            self.force[b, j] = ti.Vector([0.0, 0.0])
            if j >= self.P and j < self.BALL0:
                w = j - self.P
                self.pos[b, j] = ti.Vector([pts[w, 0], pts[w, 1]])
                self.psi[b, j] = psi[w]
                self.live[b, j] = 1

    # ----------------------------------------------------------- neighbour grid
    @ti.func
    def _cell(self, x):
        ci = ti.cast(ti.floor(x * self.nc), ti.i32)  # cell side 1 / nc = h
        return ti.max(ti.min(ci, self.nc - 1), 0)

    @ti.func
    def _prepare(self):
        """Boundary particles follow their bodies; counting sort of every live particle into cells."""
        for b, j in ti.ndrange(self.B, self.T - self.BALL0):
            if self.active[b] == 1:
                slot = self.BALL0 + j
                if slot < self.SP0:
                    k = j // self.NBL
                    if self.live[b, slot] == 1:
                        c, s = ti.cos(self.btheta[b, k]), ti.sin(self.btheta[b, k])
                        r = rotate2(self.local[b, slot], c, s)
                        self.pos[b, slot] = self.bx[b, k] + r
                        self.vel[b, slot] = self.bv[b, k] + self.bomega[b, k] * perp(r)
                elif self.live[b, slot] == 1:
                    pose = self.s_pose[b]
                    c, s = ti.cos(pose[2]), ti.sin(pose[2])
                    pw = ti.Vector([pose[0], pose[1]]) + rotate2(self.local[b, slot], c, s)
                    self.pos[b, slot] = pw
                    self.vel[b, slot] = self._spoon_point_velocity(b, pw)
        self._each_scene(self._sort_scene, True)

    @ti.kernel
    def _k_sort(self):
        self._each_scene(self._sort_scene, False)

    @ti.func
    def _each_scene(self, phase: ti.template(), live_only: ti.template()):
        """``phase(b)`` for every scene (only the live ones when ``live_only``), one thread per scene."""
        for t in range(self.B * SCENE_STRIDE):
            if t % SCENE_STRIDE != 0:
                continue
            b = t // SCENE_STRIDE
            if ti.static(live_only):
                if self.active[b] == 1:
                    phase(b)
            else:
                phase(b)

    @ti.func
    def _row_entries(self, b, cy, x0, x1):
        """[first, last) of the sorted entries in cells x0..x1 of cell row ``cy`` (empty off the grid)."""
        first, last = 0, 0
        if cy >= 0 and cy < self.nc:
            row = cy * self.nc
            first, last = self.cell_start[b, row + x0], self.cell_start[b, row + x1 + 1]
        return first, last

    @ti.func
    def _sort_scene(self, b):
        ncell = self.nc * self.nc
        for c in range(ncell):
            self.cell_fill[b, c] = 0
        for k in range(self.T):
            self.cell_of[b, k] = -1
            if (k < self.P and k < self.n_part[b]) or (k >= self.P and self.live[b, k] == 1):
                ci = self._cell(self.pos[b, k])
                c = ci[1] * self.nc + ci[0]
                self.cell_of[b, k] = c
                self.cell_fill[b, c] += 1
        run = 0
        for c in range(ncell):
            self.cell_start[b, c] = run
            run += self.cell_fill[b, c]
            self.cell_fill[b, c] = self.cell_start[b, c]
        self.cell_start[b, ncell] = run
        for k in range(self.T):
            c = self.cell_of[b, k]
            if c >= 0:
                self.entries[b, self.cell_fill[b, c]] = k
                self.cell_fill[b, c] += 1

    # ----------------------------------------------------------------- physics
    @ti.func
    def _density(self):
        h = self.h
        supp2 = self.support * self.support
        for b, i in ti.ndrange(self.B, self.P):
            if self.active[b] == 1 and i < self.n_part[b]:
                xi = self.pos[b, i]
                vi = self.vel[b, i]
                ci = self._cell(xi)
                rho = 0.0
                om = 0.0
                cnt = 0
                want_vort = self.vort_eps[b] > 0.0
                x0 = ti.max(ci[0] - 2, 0)
                x1 = ti.min(ci[0] + 2, self.nc - 1)
                for dj in ti.static(range(-2, 3)):  # 5 rows of 5 cells of side h cover the support 2h
                    first, last = self._row_entries(b, ci[1] + dj, x0, x1)
                    for e in range(first, last):
                        k = self.entries[b, e]
                        d = xi - self.pos[b, k]
                        r2 = d.norm_sqr()
                        if r2 < supp2:
                            r = ti.sqrt(r2)
                            w = cubic_w(r, h)
                            if k != i and cnt < MAX_NEIGHBOURS:
                                self.nbr[b, i, cnt] = k
                                cnt += 1
                            if k < self.P:
                                rho += self.p_mass * w
                                if want_vort and r > 1e-9 * h:
                                    grad = cubic_dw(r, h) / r * d
                                    om += (self.p_mass / self.rho0) * cross2(grad, self.vel[b, k] - vi)
                            else:
                                rho += self.psi[b, k] * w
                self.rho[b, i] = rho
                self.n_nbr[b, i] = cnt
                ratio = ti.max(rho / self.rho0, 1.0)
                self.prs[b, i] = self.eos_b[b] * (ratio ** EOS_EXPONENT - 1.0)
                self.vort[b, i] = om
                if not (rho < 2.0 * self.rho0):
                    self.diverged[b] = 3

    @ti.func
    def _forces(self, dt):
        h = self.h
        supp2 = self.support * self.support
        eps2 = 0.01 * h * h
        m = self.p_mass
        # water: pressure, viscosity, vorticity confinement (gathers)
        for b, i in ti.ndrange(self.B, self.P):
            if self.active[b] == 1 and i < self.n_part[b]:
                xi = self.pos[b, i]
                vi = self.vel[b, i]
                rhoi = self.rho[b, i]
                pi = self.prs[b, i] / (rhoi * rhoi)
                nu8 = 8.0 * self.nu[b]
                oi = ti.abs(self.vort[b, i])
                want_vort = self.vort_eps[b] > 0.0
                acc = ti.Vector([0.0, -self.gravity[b]])
                eta = ti.Vector([0.0, 0.0])
                for q in range(self.n_nbr[b, i]):
                    k = self.nbr[b, i, q]
                    d = xi - self.pos[b, k]
                    r2 = d.norm_sqr()
                    if r2 > 1e-12 * h * h:
                        r = ti.sqrt(r2)
                        grad = cubic_dw(r, h) / r * d
                        vij = vi - self.vel[b, k]
                        visc = vij.dot(d) / (r2 + eps2)
                        if k < self.P:
                            rhok = self.rho[b, k]
                            acc -= m * (pi + self.prs[b, k] / (rhok * rhok)) * grad
                            acc += nu8 * (m / rhok) * visc * grad
                            if want_vort:
                                eta += (m / rhok) * (ti.abs(self.vort[b, k]) - oi) * grad
                        else:
                            psi = self.psi[b, k]
                            # the boundary particle's pressure: the water's, extrapolated hydrostatically
                            pb = ti.max(self.prs[b, i] + rhoi * self.gravity[b] * d[1], 0.0)
                            acc -= psi * (pi + pb / (rhoi * rhoi)) * grad
                            acc += nu8 * (psi / self.rho0) * visc * grad
                if want_vort:
                    en = eta.norm()
                    if en > 1e-9:
                        nrm = eta / en
                        om = self.vort[b, i]
                        acc += self.vort_eps[b] * ti.Vector([nrm[1] * om, -nrm[0] * om])
                self.acc[b, i] = acc
        # boundary particles of balls and spoon: the opposite of what they do to the water
        for b, j in ti.ndrange(self.B, self.T - self.BALL0):
            slot = self.BALL0 + j
            if self.active[b] == 1 and self.live[b, slot] == 1:
                xb = self.pos[b, slot]
                vb = self.vel[b, slot]
                psi = self.psi[b, slot]
                nu8 = 8.0 * self.nu[b]
                f = ti.Vector([0.0, 0.0])
                ci = self._cell(xb)
                x0 = ti.max(ci[0] - 2, 0)
                x1 = ti.min(ci[0] + 2, self.nc - 1)
                for dj in ti.static(range(-2, 3)):  # 5 rows of 5 cells of side h cover the support 2h
                    first, last = self._row_entries(b, ci[1] + dj, x0, x1)
                    for e in range(first, last):
                        i = self.entries[b, e]
                        if i < self.P:
                            d = self.pos[b, i] - xb
                            r2 = d.norm_sqr()
                            if r2 < supp2 and r2 > 1e-12 * h * h:
                                r = ti.sqrt(r2)
                                grad = cubic_dw(r, h) / r * d
                                rhoi = self.rho[b, i]
                                visc = (self.vel[b, i] - vb).dot(d) / (r2 + eps2)
                                pb = ti.max(self.prs[b, i] + rhoi * self.gravity[b] * d[1], 0.0)
                                f += m * psi * (self.prs[b, i] + pb) / (rhoi * rhoi) * grad
                                f -= m * nu8 * (psi / self.rho0) * visc * grad
                self.force[b, slot] = f
        # bodies: one thread per scene
        for t in range(self.B * SCENE_STRIDE):
            if t % SCENE_STRIDE != 0:
                continue
            b = t // SCENE_STRIDE
            if self.active[b] == 1:
                self._bodies(b, dt)

    @ti.func
    def _bodies(self, b, dt):
        g = ti.Vector([0.0, -self.gravity[b]])
        for k in range(self.N):
            if self.bactive[b, k] == 1:
                c = self.bx[b, k]
                f = ti.Vector([0.0, 0.0])
                tau = 0.0
                base = self.BALL0 + k * self.NBL
                for j in range(self.bcount[b, k]):
                    fj = self.force[b, base + j]
                    f += fj
                    tau += cross2(self.pos[b, base + j] - c, fj)
                m = self.bmass[b, k]
                r = self.br[b, k]
                self.bimpulse[b, k] = self.bimpulse[b, k] + dt * f
                self.bv[b, k] = self.bv[b, k] + dt * (f / m + g)
                self.bomega[b, k] = self.bomega[b, k] + dt * tau / (0.5 * m * r * r)
        self._rigid_step(b, dt)
        pose = self.s_pose[b]
        o = ti.Vector([pose[0], pose[1]])
        fs = ti.Vector([0.0, 0.0])
        ts = 0.0
        for j in range(self.s_count[b]):
            fj = self.force[b, self.SP0 + j]
            fs += fj
            ts += cross2(self.pos[b, self.SP0 + j] - o, fj)
        self.s_impulse[b] = self.s_impulse[b] + dt * ti.Vector([fs[0], fs[1], ts])
        self._spoon_kinematics(b, dt)

    @ti.func
    def _integrate(self, dt):
        for b, i in ti.ndrange(self.B, self.P):
            if self.active[b] == 1 and i < self.n_part[b]:
                xp = self.pos[b, i]
                v = self.vel[b, i] + dt * self.acc[b, i]
                if v.norm_sqr() > self.speed_limit * self.speed_limit:
                    self.diverged[b] = 2  # checked before the safeguards below could hide it
                xn = xp + dt * v
                # safeguard: nothing ends inside a body (the boundary particles keep water out
                # at rest; this catches fast impacts), and nothing leaves the tank
                xn, v = self._push_out_of_bodies(b, xn, v)
                for a in ti.static(range(2)):
                    if xn[a] < self.wall_lo:
                        xn[a] = self.wall_lo
                        v[a] = ti.max(v[a], 0.0)
                    if xn[a] > self.wall_hi:
                        xn[a] = self.wall_hi
                        v[a] = ti.min(v[a], 0.0)
                ok = all_finite(xn) and all_finite(v)
                if not ok:
                    self.diverged[b] = 1
                    xn = xp
                    v = ti.Vector([0.0, 0.0])
                self.pos[b, i] = xn
                self.vel[b, i] = v
        for b in range(self.B):
            if self.active[b] == 1:
                self.time[b] += dt
                if self.diverged[b] != 0:
                    self.active[b] = 0
        self._each_scene(self._renumber, True)

    @ti.func
    def _renumber(self, b):
        """Renumber the water in the cell order of this substep's sort, so neighbours sit close in memory.

        Particle indices carry no identity (nothing outside reads them across steps), and the
        gathers of the next substep then walk memory almost in order.
        """
        j = 0
        for e in range(self.cell_start[b, self.nc * self.nc]):
            k = self.entries[b, e]
            if k < self.P:
                self.tmp_pos[b, j] = self.pos[b, k]
                self.tmp_vel[b, j] = self.vel[b, k]
                self.tmp_rho[b, j] = self.rho[b, k]
                j += 1
        for i in range(j):
            self.pos[b, i] = self.tmp_pos[b, i]
            self.vel[b, i] = self.tmp_vel[b, i]
            self.rho[b, i] = self.tmp_rho[b, i]

    @ti.kernel
    def _k_substep(self, dt: ti.f32):
        # one launch per substep: each phase below is a parallel loop, run in order
        self._prepare()
        self._density()
        self._forces(dt)
        self._integrate(dt)

    # ------------------------------------------------------------------ reset
    @ti.kernel
    def _k_reset(
        self,
        ids: ti.types.ndarray(dtype=ti.i32, ndim=1),
        xp: ti.types.ndarray(dtype=ti.f32, ndim=3),
        npart: ti.types.ndarray(dtype=ti.i32, ndim=1),
        scal: ti.types.ndarray(dtype=ti.f32, ndim=2),
        balls: ti.types.ndarray(dtype=ti.f32, ndim=3),
        spoon: ti.types.ndarray(dtype=ti.f32, ndim=2),
        bl: ti.types.ndarray(dtype=ti.f32, ndim=4),
        bpsi: ti.types.ndarray(dtype=ti.f32, ndim=3),
        bcnt: ti.types.ndarray(dtype=ti.i32, ndim=2),
        sl: ti.types.ndarray(dtype=ti.f32, ndim=3),
        spsi: ti.types.ndarray(dtype=ti.f32, ndim=2),
        scnt: ti.types.ndarray(dtype=ti.i32, ndim=1),
    ):
        for q, p in ti.ndrange(ids.shape[0], self.P):
            b = ids[q]
            self.pos[b, p] = ti.Vector([0.5, 0.5])
            if p < npart[q]:
                self.pos[b, p] = ti.Vector([xp[q, p, 0], xp[q, p, 1]])
            self.vel[b, p] = ti.Vector([0.0, 0.0])
            self.acc[b, p] = ti.Vector([0.0, 0.0])
            self.rho[b, p] = self.rho0
            self.prs[b, p] = 0.0
            self.vort[b, p] = 0.0
        for q, j in ti.ndrange(ids.shape[0], self.T - self.BALL0):
            b = ids[q]
            slot = self.BALL0 + j
            self.live[b, slot] = 0
            self.force[b, slot] = ti.Vector([0.0, 0.0])
            self.vel[b, slot] = ti.Vector([0.0, 0.0])
            if slot < self.SP0:
                k = j // self.NBL
                jj = j - k * self.NBL
                if jj < bcnt[q, k]:
                    self.live[b, slot] = 1
                    self.local[b, slot] = ti.Vector([bl[q, k, jj, 0], bl[q, k, jj, 1]])
                    self.psi[b, slot] = bpsi[q, k, jj]
                    self.pos[b, slot] = ti.Vector([balls[q, k, 0], balls[q, k, 1]]) + self.local[b, slot]
            else:
                jj = slot - self.SP0
                if jj < scnt[q]:
                    self.live[b, slot] = 1
                    self.local[b, slot] = ti.Vector([sl[q, jj, 0], sl[q, jj, 1]])
                    self.psi[b, slot] = spsi[q, jj]
        for q in range(ids.shape[0]):
            b = ids[q]
            self.eos_b[b] = scal[q, 1]
            self.nu[b] = scal[q, 2]
            self.vort_eps[b] = scal[q, 3]
            for k in range(self._nb):
                self.bcount[b, k] = bcnt[q, k]
            self.s_count[b] = scnt[q]
            self._reset_bodies(b, q, npart, scal[q, 0], balls, spoon)

    def _ball_samples(self, radius: float):
        key = round(float(radius), 7)
        if key not in self._ball_cache:
            pts = _bnd.ball_points(key, self.h, self.cfg.boundary_layers)
            self._ball_cache[key] = (pts, _bnd.psi_of(pts, self.h, self.rho0, self.gamma))
        return self._ball_cache[key]

    def _boundary_samples(self, params: SceneParams2D, init) -> tuple:
        n, Nb = params.n, self._nb
        bl = torch.zeros(n, Nb, self.NBL, 2)
        bpsi = torch.zeros(n, Nb, self.NBL)
        bcnt = torch.zeros(n, Nb, dtype=torch.int32)
        for q in range(n):
            for k in range(int(params.num_balls[q])):
                pts, psi = self._ball_samples(float(init.balls[q, k, 2]))
                bl[q, k, : len(pts)] = pts
                bpsi[q, k, : len(pts)] = psi
                bcnt[q, k] = len(pts)
        sl = torch.zeros(n, self.NS, 2)
        spsi = torch.zeros(n, self.NS)
        scnt = torch.zeros(n, dtype=torch.int32)
        for q in range(n):
            pts = _bnd.spoon_points(params.spoon_shape[q], self.h, self.cfg.boundary_layers)
            if len(pts) > self.NS:
                raise RuntimeError(f"spoon needs {len(pts)} boundary particles, capacity {self.NS}")
            sl[q, : len(pts)] = pts
            spsi[q, : len(pts)] = _bnd.psi_of(pts, self.h, self.rho0, self.gamma)
            scnt[q] = len(pts)
        return bl, bpsi, bcnt, sl, spsi, scnt

    def _hydrostatic(self, x: torch.Tensor, counts: torch.Tensor, params: SceneParams2D) -> torch.Tensor:
        """Compress the water lattice row by row so each particle starts at its hydrostatic density."""
        _, _, y0, y1 = _layout.pool_box(self.cfg)
        x = x.clone()
        valid = torch.arange(x.shape[1])[None, :] < counts[:, None]
        level = torch.where(valid, x[..., 1], torch.full_like(x[..., 1], -1.0)).amax(1) + 0.5 * self.h
        ratio = (params.gravity / params.stiffness)[:, None]  # g rho0 / K: compression per unit depth
        z = (x[..., 1] - y0).clamp_min(0.0)
        depth0 = (level[:, None] - y0)
        shrink = ratio * (depth0 * z - 0.5 * z * z)  # integral of the compression g (level - y) / K from the floor
        x[..., 1] = torch.where(valid, x[..., 1] - shrink, x[..., 1])
        return x

    def _checked_params(self, params, n: int) -> SceneParams2D:
        """As for MPM, with ``viscosity`` / ``vorticity`` filled from the config where None."""
        params = super()._checked_params(params, n)
        if params.viscosity is None:
            params.viscosity = torch.full((params.n,), float(self.cfg.viscosity))
        if params.vorticity is None:
            params.vorticity = torch.full((params.n,), float(self.cfg.vorticity))
        if (params.viscosity > self.cfg.max_viscosity).any():
            raise ValueError(
                f"viscosity must be <= the simulator's max_viscosity={self.cfg.max_viscosity} (its time step is sized "
                f"for it); got {params.viscosity.max().item():.4g}. Build the simulator with a larger max_viscosity."
            )
        return params

    def _reset_scenes(self, ids: torch.Tensor, params: SceneParams2D, init) -> None:
        xp = self._hydrostatic(init.particles, init.num_particles, params)
        nu = params.viscosity + self.cfg.artificial_viscosity * self.h * params.stiffness.sqrt() / 8.0
        scal = torch.stack([params.gravity, params.stiffness / EOS_EXPONENT, nu, params.vorticity], -1).float().contiguous()
        bl, bpsi, bcnt, sl, spsi, scnt = self._boundary_samples(params, init)
        self._k_reset(
            ids, xp.contiguous(), init.num_particles.int().contiguous(), scal, init.balls.contiguous(),
            init.spoon.contiguous(), bl.contiguous(), bpsi.contiguous(), bcnt.contiguous(), sl.contiguous(),
            spsi.contiguous(), scnt.contiguous(),
        )

    # ------------------------------------------------------------------- step
    def _advance(self, n_steps: int) -> None:
        for _ in range(n_steps):
            self._k_begin()
            for _ in range(self.n_substeps):
                self._k_substep(self.dt)

    def _solver_parameters(self, b: int) -> dict:
        p = self._params
        return {"solver": "sph", **super()._solver_parameters(b),
                "viscosity": float(p.viscosity[b]), "vorticity": float(p.vorticity[b])}

    # ------------------------------------------------------------------- state
    @ti.kernel
    def _k_export_grid(self, out: ti.types.ndarray(dtype=ti.f32, ndim=4)):
        h = self.h
        supp2 = self.support * self.support
        for b, j, i in ti.ndrange(self.B, self.n, self.n):
            node = ti.Vector([i * self.dx, j * self.dx])  # = (2i, 2j) h: cells 2i-2 .. 2i+1 hold its support
            num = ti.Vector([0.0, 0.0])
            den = 0.0
            if self.diverged[b] == 0:
                x0 = ti.max(2 * i - 2, 0)
                x1 = ti.min(2 * i + 1, self.nc - 1)
                for dj in ti.static(range(-2, 2)):
                    first, last = self._row_entries(b, 2 * j + dj, x0, x1)
                    for e in range(first, last):
                        k = self.entries[b, e]
                        if k < self.P:
                            r2 = (node - self.pos[b, k]).norm_sqr()
                            if r2 < supp2:
                                w = cubic_w(ti.sqrt(r2), h) / self.rho[b, k]
                                num += w * self.vel[b, k]
                                den += w
            v = ti.Vector([0.0, 0.0])
            if den > 0.0:
                v = num / den
            out[b, 0, j, i] = v[0]
            out[b, 1, j, i] = v[1]

    def grid_velocity(self) -> torch.Tensor:
        """(B, 2, H, W) water velocity on the ``resolution``^2 grid spanning the tank; row 0 is the floor.

        Node (i, j) sits at (i, j) / resolution, as MPM's grid nodes do; its value
        is the Shepard (kernel-weighted) average of the water within one kernel
        support, 0 where there is none. A frozen (diverged) scene reads 0.
        """
        out = torch.zeros((self.B, 2, self.n, self.n), dtype=torch.float32)
        self._k_sort()
        self._k_export_grid(out)
        return out

    def _fluid_mass(self) -> torch.Tensor:
        """Mass of the water inside the tank's walls (SPH particles carry a fixed mass each)."""
        x, _, live = self.particles()
        inside = ((x >= self.wall_lo - 1e-5) & (x <= self.wall_hi + 1e-5)).all(-1) & live
        return inside.sum(-1).float() * self.p_mass

    def particles(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Water particle positions (B, P, 2), velocities (B, P, 2) and a (B, P) mask of the live ones."""
        n = self.n_part.to_torch().long()
        mask = torch.arange(self.P)[None, :] < n[:, None]
        return self.pos.to_torch()[:, : self.P], self.vel.to_torch()[:, : self.P], mask

    def particle_density(self) -> torch.Tensor:
        """(B, P) SPH density of every water slot at the last substep (rest density 1)."""
        return self.rho.to_torch()

    def boundary_particles(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Positions (B, K, 2) of the boundary particles (walls, balls, spoon) and a (B, K) mask of the live ones."""
        return self.pos.to_torch()[:, self.P :], self.live.to_torch()[:, self.P :] == 1
