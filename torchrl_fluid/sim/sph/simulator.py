"""Batched 2D weakly compressible SPH water (Becker & Teschner 2007) with coupled balls and the spoon.

A drop-in for :class:`~torchrl_fluid.sim.mpm2d.simulator.MPMSimulator2D`: the same scenes
(unit-square tank, up to ``max_balls`` rigid discs, the kinematic spoon driven
by acceleration commands), the same :class:`SceneParams2D`, the same
:class:`SimState2D` out and the same batched interface, so every 2D benchmark
can run on either solver. The paper uses it for zero-shot transfer to a
simulator never seen in training.

Method, per substep (each scene's ``dt`` the largest its own sound speed, gravity and
viscosity allow, see :meth:`SPH2DConfig.scene_substeps`):

1. boundary particles follow their bodies; where particles have moved far enough
   for a pair outside the Verlet lists (everything within ``2h + skin`` when they
   were built) to have come within the support ``2h``, the scene's lists are
   rebuilt: every particle (water and boundary) counting-sorted into cells one
   smoothing length wide, serially per scene (integer work only, reproducible),
   the water renumbered in cell order (so the gathers walk memory in order;
   particle indices carry no identity across steps), the lists gathered from the
   7 x 7 cells around each particle;
2. density by summation over the list, with the boundary particles' volumes
   ``psi`` (Akinci et al. 2012, :mod:`.boundary`); Tait pressure
   ``p = K/7 ((rho/rho0)^7 - 1)``, clamped at 0 (no tension at the free surface),
   where ``K`` is the scene's ``stiffness``: the same bulk modulus, so the same
   sound speed ``c = sqrt(K / rho0)`` and compressibility, as MPM's ``p = K (1 - J)``;
3. forces over the same list: symmetric pressure gradient, laminar viscosity (Monaghan 2005,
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
   projected to its surface (a safeguard for fast impacts), and kept in the tank.

Every heavy loop is a gather (each particle writes only itself), so kernels run
parallel over (scene, particle) without float atomics on any backend (the largest
displacement per scene is one integer max per chunk of particles); the cell sort and
the bodies run one thread per scene.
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
from .kernels import SIGMA_2D, cubic_grad_shape, cubic_shape, cubic_w

_CHUNK = 256  # particles per thread in loops that reduce per scene
_REACH = 3  # cells of side h each way that hold everything within 2h + skin (skin <= h)
MAX_CANDIDATES = 56  # per particle within 2h + skin; ~20 at rest, ~39 at twice the rest density
EOS_EXPONENT = 7.0

SPH_DIVERGENCE_REASONS = {
    1: "non-finite particle state",
    2: "particle speed above h/dt (a particle moved more than a smoothing length in one substep)",
    3: "density above twice the rest density (extreme compression)",
    4: "non-finite or runaway ball velocity",
    5: f"more than {MAX_CANDIDATES} particles within a neighbour list's reach (extreme compression)",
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
        self.skin = cfg.neighbour_skin * self.h
        self.rho0 = 1.0
        self.p_mass = _bnd.particle_mass(self.h, self.rho0)
        # the runaway-ball check (core.rigid) at the shortest substep any scene may take; the water's
        # check uses each scene's own substep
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
        self._scene_substeps = torch.full((self.B,), self.n_substeps, dtype=torch.long)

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
        self.pterm = ti.field(f32, shape=(B, P))  # p / rho^2, the pressure gradient's per-particle factor
        self.vol = ti.field(f32, shape=(B, P))  # m / rho
        self.acc = ti.Vector.field(2, f32, shape=(B, P))
        self.tmp_pos = ti.Vector.field(2, f32, shape=(B, P))  # scratch of the cell-order renumbering
        self.tmp_vel = ti.Vector.field(2, f32, shape=(B, P))
        # Verlet lists: every particle within 2h + skin when they were built, kept while nothing has moved far
        # enough for a pair outside them to come within 2h
        self.cand = ti.field(ti.i32, shape=(B, P, MAX_CANDIDATES))  # of each water particle: water and boundary
        self.n_cand = ti.field(ti.i32, shape=(B, P))
        self.bcand = ti.field(ti.i32, shape=(B, T - self.BALL0, MAX_CANDIDATES))  # of each ball / spoon particle: water
        self.n_bcand = ti.field(ti.i32, shape=(B, T - self.BALL0))
        self.pos_ref = ti.Vector.field(2, f32, shape=(B, T))  # positions when the lists were built
        # largest squared displacement since then, of the water and of the ball / spoon particles: the bits of
        # a non-negative f32 as an i32 (ordered alike), so the per-scene maximum is an integer atomic
        self.moved_water = ti.field(ti.i32, shape=B)
        self.moved_body = ti.field(ti.i32, shape=B)
        self.stale = ti.field(ti.i32, shape=B)  # 1: rebuild the lists at the next substep
        self.builds = ti.field(ti.i32, shape=B)  # list builds since the last reset (a diagnostic)
        self.sub_n = ti.field(ti.i32, shape=B)  # substeps per control step, per scene (config.scene_substeps)
        self.sub_dt = ti.field(f32, shape=B)  # control_dt / sub_n
        self.stepping = ti.field(ti.i32, shape=B)  # 1: the scene takes the substep being run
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
            if j < self.P:
                self.psi[b, j] = self.p_mass  # a water slot's psi is its mass: the density sum reads psi alone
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
        """Boundary particles follow their bodies; the neighbour lists are rebuilt where they have gone stale."""
        for b, c in ti.ndrange(self.B, (self.T - self.BALL0 + _CHUNK - 1) // _CHUNK):
            moved = 0.0
            for j in range(c * _CHUNK, ti.min((c + 1) * _CHUNK, self.T - self.BALL0)):
                slot = self.BALL0 + j
                if self.stepping[b] == 1 and self.live[b, slot] == 1:
                    if slot < self.SP0:
                        k = j // self.NBL
                        cs, sn = ti.cos(self.btheta[b, k]), ti.sin(self.btheta[b, k])
                        r = rotate2(self.local[b, slot], cs, sn)
                        self.pos[b, slot] = self.bx[b, k] + r
                        self.vel[b, slot] = self.bv[b, k] + self.bomega[b, k] * perp(r)
                    else:
                        pose = self.s_pose[b]
                        cs, sn = ti.cos(pose[2]), ti.sin(pose[2])
                        pw = ti.Vector([pose[0], pose[1]]) + rotate2(self.local[b, slot], cs, sn)
                        self.pos[b, slot] = pw
                        self.vel[b, slot] = self._spoon_point_velocity(b, pw)
                    moved = ti.max(moved, (self.pos[b, slot] - self.pos_ref[b, slot]).norm_sqr())
            if moved > 0.0:
                ti.atomic_max(self.moved_body[b], ti.bit_cast(moved, ti.i32))
        # a pair outside the lists can have come within 2h only if the two moved skin between them
        for b in range(self.B):
            if self.stepping[b] == 1:
                mw = ti.sqrt(ti.bit_cast(self.moved_water[b], ti.f32))
                mb = ti.sqrt(ti.bit_cast(self.moved_body[b], ti.f32))
                if ti.max(2.0 * mw, mw + mb) >= self.skin:
                    self.stale[b] = 1
        self._rebuild_lists()

    @ti.func
    def _rebuild_lists(self):
        """For the scenes whose lists are stale: sort into cells, renumber the water in cell order, build the lists.

        The water is renumbered in the cell order of the sort, so the gathers walk memory almost in order
        (particle indices carry no identity across steps); the sort's entries are rewritten to the new indices.
        """
        self._each_scene(self._sort_if_stale, True)
        reach2 = (self.support + self.skin) ** 2
        for b, i in ti.ndrange(self.B, self.P):
            if self.stepping[b] == 1 and self.stale[b] == 1 and i < self.n_part[b]:
                self.n_cand[b, i] = self._gather_candidates(b, i, self.pos[b, i], reach2, False)
        for b, j in ti.ndrange(self.B, self.T - self.BALL0):
            slot = self.BALL0 + j
            if self.stepping[b] == 1 and self.stale[b] == 1 and self.live[b, slot] == 1:
                self.n_bcand[b, j] = self._gather_candidates(b, j, self.pos[b, slot], reach2, True)
        for b, k in ti.ndrange(self.B, self.T):
            if self.stepping[b] == 1 and self.stale[b] == 1:
                self.pos_ref[b, k] = self.pos[b, k]
        for b in range(self.B):
            if self.stepping[b] == 1 and self.stale[b] == 1:
                self.stale[b] = 0
                self.moved_water[b] = 0
                self.moved_body[b] = 0
                self.builds[b] += 1

    @ti.func
    def _sort_if_stale(self, b):
        if self.stale[b] == 1:
            self._sort_scene(b)
            self._renumber(b)

    @ti.func
    def _gather_candidates(self, b, i, x, reach2, water_only: ti.template()):
        """Write the particles within sqrt(reach2) of ``x`` (all but ``i`` itself; water only for a body's
        particle ``i``) into ``i``'s list; returns their count (capped at MAX_CANDIDATES)."""
        ci = self._cell(x)
        x0 = ti.max(ci[0] - _REACH, 0)
        x1 = ti.min(ci[0] + _REACH, self.nc - 1)
        cnt = 0
        for dj in ti.static(range(-_REACH, _REACH + 1)):
            first, last = self._row_entries(b, ci[1] + dj, x0, x1)
            for e in range(first, last):
                k = self.entries[b, e]
                keep = (x - self.pos[b, k]).norm_sqr() < reach2
                if ti.static(water_only):
                    keep = keep and k < self.P
                else:
                    keep = keep and k != i
                if keep and cnt == MAX_CANDIDATES:
                    self.diverged[b] = 5  # a list would drop a neighbour
                    keep = False
                if keep:
                    if ti.static(water_only):
                        self.bcand[b, i, cnt] = k
                    else:
                        self.cand[b, i, cnt] = k
                    cnt += 1
        return cnt

    @ti.kernel
    def _k_sort(self):
        self._each_scene(self._sort_scene, False)

    @ti.func
    def _each_scene(self, phase: ti.template(), live_only: ti.template()):
        """``phase(b)`` for every scene (only those taking this substep when ``live_only``), one thread per scene."""
        for t in range(self.B * SCENE_STRIDE):
            if t % SCENE_STRIDE != 0:
                continue
            b = t // SCENE_STRIDE
            if ti.static(live_only):
                if self.stepping[b] == 1:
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
        inv_h = 1.0 / self.h
        supp2 = self.support * self.support
        w_norm = SIGMA_2D * inv_h * inv_h
        g_norm = w_norm * inv_h * inv_h
        vol0 = self.p_mass / self.rho0
        for b, i in ti.ndrange(self.B, self.P):
            if self.stepping[b] == 1 and i < self.n_part[b]:
                xi = self.pos[b, i]
                vi = self.vel[b, i]
                wsum = self.p_mass  # the particle itself: W(0) = w_norm
                om = 0.0
                want_vort = self.vort_eps[b] > 0.0
                for c in range(self.n_cand[b, i]):
                    k = self.cand[b, i, c]
                    d = xi - self.pos[b, k]
                    r2 = d.norm_sqr()
                    if r2 < supp2:
                        q = ti.sqrt(r2) * inv_h
                        wsum += self.psi[b, k] * cubic_shape(q)  # psi of a water slot is its mass
                        if want_vort and k < self.P:
                            om += cubic_grad_shape(q) * cross2(d, self.vel[b, k] - vi)
                rho = w_norm * wsum
                self.rho[b, i] = rho
                ratio = ti.max(rho / self.rho0, 1.0)
                r3 = ratio * ratio * ratio
                prs = self.eos_b[b] * (r3 * r3 * ratio - 1.0)  # Tait, exponent 7
                self.prs[b, i] = prs
                self.pterm[b, i] = prs / (rho * rho)
                self.vol[b, i] = self.p_mass / rho
                self.vort[b, i] = vol0 * g_norm * om
                if not (rho < 2.0 * self.rho0):
                    self.diverged[b] = 3

    @ti.func
    def _forces(self):
        h = self.h
        inv_h = 1.0 / h
        supp2 = self.support * self.support
        eps2 = 0.01 * h * h
        tiny2 = 1e-12 * h * h
        g_norm = SIGMA_2D * inv_h * inv_h * inv_h * inv_h  # grad W = g_norm * cubic_grad_shape(q) * x_ij
        m = self.p_mass
        inv_rho0 = 1.0 / self.rho0
        # water: pressure, viscosity, vorticity confinement (gathers); each term is a scalar times x_ij
        for b, i in ti.ndrange(self.B, self.P):
            if self.stepping[b] == 1 and i < self.n_part[b]:
                xi = self.pos[b, i]
                vi = self.vel[b, i]
                rhoi = self.rho[b, i]
                prs_i = self.prs[b, i]
                a_i = self.pterm[b, i]
                inv_rhoi2 = 1.0 / (rhoi * rhoi)
                gy = rhoi * self.gravity[b]
                nu8 = 8.0 * self.nu[b]
                oi = ti.abs(self.vort[b, i])
                want_vort = self.vort_eps[b] > 0.0
                sum_f = ti.Vector([0.0, 0.0])  # sum of (scalar x grad shape) x_ij, times g_norm below
                eta = ti.Vector([0.0, 0.0])
                for c in range(self.n_cand[b, i]):
                    k = self.cand[b, i, c]
                    d = xi - self.pos[b, k]
                    r2 = d.norm_sqr()
                    if r2 > tiny2 and r2 < supp2:
                        fq = cubic_grad_shape(ti.sqrt(r2) * inv_h)
                        visc = (vi - self.vel[b, k]).dot(d) / (r2 + eps2)
                        s = 0.0
                        if k < self.P:
                            s = nu8 * self.vol[b, k] * visc - m * (a_i + self.pterm[b, k])
                            if want_vort:
                                eta += (self.vol[b, k] * (ti.abs(self.vort[b, k]) - oi) * fq) * d
                        else:
                            psi = self.psi[b, k]
                            # the boundary particle's pressure: the water's, extrapolated hydrostatically
                            pb = ti.max(prs_i + gy * d[1], 0.0)
                            s = psi * (nu8 * inv_rho0 * visc - (a_i + pb * inv_rhoi2))
                        sum_f += (s * fq) * d
                acc = ti.Vector([0.0, -self.gravity[b]]) + g_norm * sum_f
                if want_vort:
                    eta = g_norm * eta
                    en = eta.norm()
                    if en > 1e-9:
                        nrm = eta / en
                        om = self.vort[b, i]
                        acc += self.vort_eps[b] * ti.Vector([nrm[1] * om, -nrm[0] * om])
                self.acc[b, i] = acc
        # boundary particles of balls and spoon: the opposite of what they do to the water
        for b, j in ti.ndrange(self.B, self.T - self.BALL0):
            slot = self.BALL0 + j
            if self.stepping[b] == 1 and self.live[b, slot] == 1:
                xb = self.pos[b, slot]
                vb = self.vel[b, slot]
                psi = self.psi[b, slot]
                nu8 = 8.0 * self.nu[b]
                sum_f = ti.Vector([0.0, 0.0])
                for c in range(self.n_bcand[b, j]):
                    i = self.bcand[b, j, c]
                    d = self.pos[b, i] - xb
                    r2 = d.norm_sqr()
                    if r2 < supp2 and r2 > tiny2:
                        fq = cubic_grad_shape(ti.sqrt(r2) * inv_h)
                        rhoi = self.rho[b, i]
                        visc = (self.vel[b, i] - vb).dot(d) / (r2 + eps2)
                        pb = ti.max(self.prs[b, i] + rhoi * self.gravity[b] * d[1], 0.0)
                        s = m * (self.pterm[b, i] + pb / (rhoi * rhoi)) - m * nu8 * inv_rho0 * visc
                        sum_f += (s * fq) * d
                self.force[b, slot] = (psi * g_norm) * sum_f
        self._each_scene(self._bodies, True)  # bodies: one thread per scene

    @ti.func
    def _bodies(self, b):
        """Balls and spoon of scene ``b`` take the water's force, then their own substep."""
        dt = self.sub_dt[b]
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
    def _integrate(self):
        # chunks of particles per thread, so the largest displacement takes one atomic per chunk, not per particle
        for b, c in ti.ndrange(self.B, (self.P + _CHUNK - 1) // _CHUNK):
            moved = 0.0
            for i in range(c * _CHUNK, ti.min((c + 1) * _CHUNK, self.P)):
                if self.stepping[b] == 1 and i < self.n_part[b]:
                    dt = self.sub_dt[b]
                    xp = self.pos[b, i]
                    v = self.vel[b, i] + dt * self.acc[b, i]
                    if v.norm_sqr() * dt * dt > self.h * self.h:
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
                    moved = ti.max(moved, (xn - self.pos_ref[b, i]).norm_sqr())
            if moved > 0.0:
                ti.atomic_max(self.moved_water[b], ti.bit_cast(moved, ti.i32))
        for b in range(self.B):
            if self.stepping[b] == 1:
                self.time[b] += self.sub_dt[b]
                if self.diverged[b] != 0:
                    self.active[b] = 0

    @ti.func
    def _renumber(self, b):
        """Renumber the water in the cell order of the sort just made, and the sort's entries with it."""
        j = 0
        for e in range(self.cell_start[b, self.nc * self.nc]):
            k = self.entries[b, e]
            if k < self.P:
                self.tmp_pos[b, j] = self.pos[b, k]
                self.tmp_vel[b, j] = self.vel[b, k]
                self.entries[b, e] = j
                j += 1
        for i in range(j):
            self.pos[b, i] = self.tmp_pos[b, i]
            self.vel[b, i] = self.tmp_vel[b, i]

    @ti.kernel
    def _k_substep(self, s: ti.i32):
        """Substep ``s`` of the control step, for the scenes that take that many (each its own dt).

        One launch per substep: each phase below is a parallel loop, run in order.
        """
        for b in range(self.B):
            self.stepping[b] = 0
            if self.active[b] == 1 and s < self.sub_n[b]:
                self.stepping[b] = 1
        self._prepare()
        self._density()
        self._forces()
        self._integrate()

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
            self.stale[b] = 1
            self.builds[b] = 0
            self.moved_water[b] = 0
            self.moved_body[b] = 0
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
        idx = ids.long()
        self._scene_substeps[idx] = self.cfg.scene_substeps(params.stiffness, params.gravity, params.viscosity)
        self.sub_n.from_torch(self._scene_substeps.int())
        self.sub_dt.from_torch((self.cfg.control_dt / self._scene_substeps.double()).float())
        xp = self._hydrostatic(init.particles, init.num_particles, params)
        nu = self.cfg.effective_viscosity(params.viscosity, params.stiffness)
        scal = torch.stack([params.gravity, params.stiffness / EOS_EXPONENT, nu, params.vorticity], -1).float().contiguous()
        bl, bpsi, bcnt, sl, spsi, scnt = self._boundary_samples(params, init)
        self._k_reset(
            ids, xp.contiguous(), init.num_particles.int().contiguous(), scal, init.balls.contiguous(),
            init.spoon.contiguous(), bl.contiguous(), bpsi.contiguous(), bcnt.contiguous(), sl.contiguous(),
            spsi.contiguous(), scnt.contiguous(),
        )

    # ------------------------------------------------------------------- step
    def _advance(self, n_steps: int) -> None:
        live = self.active.to_torch() == 1
        if not live.any():
            return
        n = int(self._scene_substeps[live].max())
        for _ in range(n_steps):
            self._k_begin()
            for s in range(n):
                self._k_substep(s)

    def scene_substeps(self) -> torch.Tensor:
        """(B,) substeps each scene takes per control step (its own stability limits, see SPH2DConfig)."""
        return self._scene_substeps.clone()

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
