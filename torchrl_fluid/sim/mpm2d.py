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
from dataclasses import dataclass, asdict

import taichi as ti
import torch

from .params import SceneParams2D, VALID_RANGES
from .runtime import ensure_taichi
from .spoon import balls_in_spoon
from .state import SimState2D, SimulationDiverged, DIVERGENCE_REASONS
from . import layout as _layout
from .batching import raise_if_diverged, BatchedScenes, check_command
from .rigid2d import RigidBodies2D, _cross, _is_finite

# Table 9 of the paper: bounds on the spoon's pose, velocity and acceleration (x, y, angle).
TABLE9_POSITION_BOUNDS = ((0.0, 0.0, -3.0), (1.0, 1.0, 3.0))
TABLE9_VELOCITY_BOUNDS = ((-4.0, -4.0, -12.0), (4.0, 4.0, 12.0))
TABLE9_ACCELERATION_BOUNDS = ((-50.0, -50.0, -150.0), (50.0, 50.0, 150.0))

RESOLUTION_RANGE = (32, 1024)
_SCENE_STRIDE = 512  # loop iterations per scene in the owned kernel (see _step_owned)


@dataclass
class MPM2DConfig:
    """What fixes a 2D simulator's fields and kernels (all else is per-scene, see SceneParams2D).

    Attributes:
        resolution: grid cells per side of the unit tank (paper: 128-192 for
            training, 512 for test; valid 32-1024).
        batch_size: number of independent scenes.
        max_balls: ball slots per scene (a scene uses ``num_balls`` of them).
        water_depth: height of the initial pool, as a fraction of the tank.
        particles_per_cell: particles per cell along each axis (2 gives 4 per
            cell, the MLS-MPM default); the particle count follows resolution.
        control_dt: seconds per control step (paper: 0.012).
        cfl: Courant number for the time step: ``dt = cfl * dx / (c + v_ref)``
            with sound speed ``c = sqrt(max_stiffness)``.
        max_stiffness, max_gravity: the largest values a scene may use; the
            substep count is sized for them, so every scene's trajectory is
            independent of its batch mates.
        spoon_*_bounds: (low, high) for (x, y, angle) of the spoon's pose,
            velocity and acceleration (Table 9 of the paper).
        restitution, friction: of rigid contacts.
        arch: Taichi arch when this simulator starts the runtime.
        layout: ``"owned"``, ``"atomic"`` or ``"auto"`` (owned on CPU).
        on_divergence: ``"raise"`` a SimulationDiverged error, or ``"flag"``
            the scene (it freezes; ``state().diverged`` says so; reset revives it).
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
    layout: str = "auto"
    on_divergence: str = "raise"
    boundary_cells: int = 3
    coupling_band: float = 0.5

    def validate(self) -> "MPM2DConfig":
        def need(cond, msg):
            if not cond:
                raise ValueError(msg)

        lo, hi = RESOLUTION_RANGE
        need(isinstance(self.resolution, int) and lo <= self.resolution <= hi,
             f"resolution must be an int in [{lo}, {hi}] (paper: 128-192 train, 512 test); got {self.resolution!r}")
        need(isinstance(self.batch_size, int) and self.batch_size >= 1, f"batch_size must be an int >= 1; got {self.batch_size!r}")
        need(isinstance(self.max_balls, int) and 0 <= self.max_balls <= 32, f"max_balls must be an int in [0, 32]; got {self.max_balls!r}")
        need(0.0 <= self.water_depth <= 0.8, f"water_depth must lie in [0, 0.8] (0 is an empty tank); got {self.water_depth}")
        need(isinstance(self.particles_per_cell, int) and 1 <= self.particles_per_cell <= 4,
             f"particles_per_cell must be an int in [1, 4]; got {self.particles_per_cell!r}")
        need(0.0 < self.control_dt <= 0.1, f"control_dt must lie in (0, 0.1] seconds; got {self.control_dt}")
        need(0.05 <= self.cfl <= 1.0, f"cfl must lie in [0.05, 1.0]; got {self.cfl}")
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
        need(self.layout in ("auto", "owned", "atomic"), f"layout must be 'auto', 'owned' or 'atomic'; got {self.layout!r}")
        need(self.on_divergence in ("raise", "flag"), f"on_divergence must be 'raise' or 'flag'; got {self.on_divergence!r}")
        need(0.0 <= self.coupling_band <= 3.0, f"coupling_band must lie in [0, 3] cells; got {self.coupling_band}")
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
        """Substeps per control step from the CFL condition for the stiffest, heaviest allowed scene."""
        c = math.sqrt(self.max_stiffness)  # sound speed of p = E (1 - J) at unit density
        dt_sound = self.cfl * self.dx / (c + self.reference_speed)
        dt_gravity = self.cfl * math.sqrt(self.dx / self.max_gravity)
        return max(1, math.ceil(self.control_dt / min(dt_sound, dt_gravity) - 1e-9))

    @property
    def substep_dt(self) -> float:
        return self.control_dt / self.num_substeps


@ti.data_oriented
class MPMSimulator2D(RigidBodies2D, BatchedScenes):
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

    def __init__(self, config: MPM2DConfig | None = None, **overrides):
        cfg = config if config is not None else MPM2DConfig()
        if overrides:
            cfg = MPM2DConfig(**{**asdict(cfg), **overrides})
        self.cfg = cfg.validate()
        self.runtime = ensure_taichi(cfg.arch)
        layout = cfg.layout
        if layout == "auto":
            layout = "owned" if self.runtime.is_cpu else "atomic"
        self.layout = layout

        n = cfg.resolution
        self.B, self.N, self.n = cfg.batch_size, cfg.max_balls, n
        self.dx = 1.0 / n
        self.inv_dx = float(n)
        self.bound = cfg.boundary_cells
        # Nodes 0..bound-1 and n-bound..n-1 are wall nodes; water reaches 1.5 cells past the
        # last free node's neighbour, which is where the tank's faces are (see layout.tank_walls).
        self.wall_lo, self.wall_hi = _layout.tank_walls(cfg)
        spacing = self.dx / cfg.particles_per_cell
        self.p_vol = spacing * spacing
        self.p_mass = self.p_vol * 1.0  # water density 1
        self.P = _layout.max_particles(cfg)
        self.n_substeps = cfg.num_substeps
        self.dt = cfg.substep_dt
        # Beyond this a particle crosses a cell per substep: MPM is no longer valid there.
        self.speed_limit = self.dx / self.dt
        self.min_thickness = 1.5 * self.dx
        self.min_radius = 1.5 * self.dx
        self._nb = max(self.N, 1)
        self.coupling_band = cfg.coupling_band * self.dx
        self._vel_lo = [float(v) for v in cfg.spoon_velocity_bounds[0]]
        self._vel_hi = [float(v) for v in cfg.spoon_velocity_bounds[1]]
        self._pos_lo = [float(v) for v in cfg.spoon_position_bounds[0]]
        self._pos_hi = [float(v) for v in cfg.spoon_position_bounds[1]]
        self._alloc()
        self._params: SceneParams2D | None = None
        self._has_reset = False

    # ------------------------------------------------------------------ fields
    def _alloc(self):
        B, P, Nb, n = self.B, self.P, self._nb, self.n
        f32 = ti.f32
        self.x = ti.Vector.field(2, f32, shape=(B, P))
        self.v = ti.Vector.field(2, f32, shape=(B, P))
        self.C = ti.Matrix.field(2, 2, f32, shape=(B, P))
        self.J = ti.field(f32, shape=(B, P))
        self.n_part = ti.field(ti.i32, shape=B)
        self.grid_v = ti.Vector.field(2, f32, shape=(B, n, n))
        self.grid_m = ti.field(f32, shape=(B, n, n))
        self.grid_flag = ti.field(ti.i32, shape=(B, n, n))  # node near a rigid surface
        self.pbox = ti.Vector.field(4, f32, shape=B)  # particle bounds xmin, xmax, ymin, ymax
        self.gbox = ti.Vector.field(4, ti.i32, shape=B)  # grid nodes in use i0, i1, j0, j1 (inclusive)
        self.active = ti.field(ti.i32, shape=B)
        self.diverged = ti.field(ti.i32, shape=B)
        self.time = ti.field(ti.f64, shape=B)
        self.fluid_mass = ti.field(f32, shape=B)
        self.gravity = ti.field(f32, shape=B)
        self.stiffness = ti.field(f32, shape=B)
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

    # (spoon geometry, kinematics and ball contacts: rigid2d.RigidBodies2D)
    # --------------------------------------------------------------- substeps
    @ti.func
    def _begin_control_step(self, b):
        self.s_impulse[b] = ti.Vector([0.0, 0.0, 0.0])
        for k in range(self._nb):
            self.bimpulse[b, k] = ti.Vector([0.0, 0.0])
            for c in ti.static(range(3)):
                self.bcontact[b, k, c] = 0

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
        if self.grid_flag[b, base[0] + 1, base[1] + 1] == 1:
            for k in range(self.N):
                if self.bactive[b, k] == 1:
                    d = xn - self.bx[b, k]
                    r = self.br[b, k]
                    d2 = d.norm_sqr()
                    if d2 < r * r:
                        dist = ti.sqrt(d2)
                        nrm = ti.Vector([0.0, 1.0])
                        if dist > 1e-9:
                            nrm = d / dist
                        xn = self.bx[b, k] + nrm * r
                        vn = (new_v - self.bv[b, k]).dot(nrm)
                        if vn < 0.0:
                            new_v -= vn * nrm
            if self._in_spoon_aabb(b, xn):
                phi, nrm = self._spoon_sdf(b, xn)
                if phi < 0.0:
                    xn -= phi * nrm
                    vn = (new_v - self._spoon_point_velocity(b, xn)).dot(nrm)
                    if vn < 0.0:
                        new_v -= vn * nrm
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
        # Water holds no tension, so J > 1 would only store a stretch that never acts:
        # capping it at 1 lets separated water rejoin at zero pressure (free-surface behaviour).
        Jn = ti.min(self.J[b, p] * (1.0 + dt * new_C.trace()), 1.0)
        if not (Jn > 0.05):
            self.diverged[b] = 3
            Jn = ti.max(Jn, 0.05)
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
        for t in range(self.B * _SCENE_STRIDE):
            if t % _SCENE_STRIDE != 0:
                continue
            b = t // _SCENE_STRIDE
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
    def _k_begin(self):
        for b in range(self.B):
            if self.active[b] == 1:
                self._begin_control_step(b)

    @ti.kernel
    def _k_clear(self):
        for b in range(self.B):
            self.fluid_mass[b] = 0.0
        for b, i, j in self.grid_m:
            self._clear_node(b, i, j)

    @ti.kernel
    def _k_p2g(self, dt: ti.f32):
        for b, p in ti.ndrange(self.B, self.P):
            if self.active[b] == 1 and p < self.n_part[b]:
                self._p2g(b, p, dt, False)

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

    @ti.kernel
    def _k_g2p(self, dt: ti.f32):
        for b, p in ti.ndrange(self.B, self.P):
            if self.active[b] == 1 and p < self.n_part[b]:
                self._g2p(b, p, dt, False)

    @ti.kernel
    def _k_end(self, dt: ti.f32):
        for b in range(self.B):
            if self.active[b] == 1:
                self.time[b] += dt
                if self.diverged[b] != 0:
                    self.active[b] = 0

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
            self.n_part[b] = npart[q]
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
            self.gravity[b] = scal[q, 0]
            self.stiffness[b] = scal[q, 1]
            self.fluid_mass[b] = npart[q] * self.p_mass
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
                self.bimpulse[b, k] = ti.Vector([0.0, 0.0])
                for c in ti.static(range(3)):
                    self.bcontact[b, k, c] = 0
            self.s_pose[b] = ti.Vector([spoon[q, 0], spoon[q, 1], spoon[q, 2]])
            self.s_vel[b] = ti.Vector([0.0, 0.0, 0.0])
            self.s_cmd[b] = ti.Vector([0.0, 0.0, 0.0])
            self.s_shape[b] = ti.Vector([spoon[q, 3], spoon[q, 4], spoon[q, 5], spoon[q, 6], spoon[q, 7]])
            self.s_impulse[b] = ti.Vector([0.0, 0.0, 0.0])
            self._update_spoon_aabb(b)

    def reset(self, params: SceneParams2D | None = None, env_ids=None, generator: torch.Generator | None = None) -> None:
        """Re-initialise some scenes (all by default) with new parameters and layouts.

        Args:
            params: parameters for the scenes being reset (first dim = their
                number); ``None`` uses :meth:`SceneParams2D.default`.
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
        scal = torch.stack([params.gravity, params.stiffness], -1).float().contiguous()
        self._k_reset(
            ids_t, init.particles.contiguous(), init.J.contiguous(), init.num_particles.int().contiguous(),
            scal, init.balls.contiguous(), init.spoon.contiguous(), 1 if self.layout == "atomic" else 0,
        )
        # keep the parameters (with the realised layout) for state() and error messages
        realised = params.replace(ball_position=init.balls[:, : self.N, :2].clone(), spoon_pose=init.spoon[:, :3].clone())
        self._store_params(realised, ids_t)

    # ------------------------------------------------------------------- step
    def pool_box(self) -> tuple[float, float, float, float]:
        """(x0, x1, y0, y1) of the initial water block: y1 is the still-water level."""
        return _layout.pool_box(self.cfg)

    def _check_command(self, command) -> torch.Tensor:
        return check_command(command, self.B, self.cfg.spoon_acceleration_bounds)

    def step(self, command: torch.Tensor, n_steps: int = 1) -> None:
        """Advance every live scene by ``n_steps`` control steps of ``control_dt`` seconds.

        Args:
            command: (B, 3) spoon acceleration (x, y, angle) in world units,
                clipped to ``spoon_acceleration_bounds``; held for the steps.
            n_steps: control steps to take with this command.

        Raises:
            ValueError: wrong shape, dtype, or non-finite command.
            SimulationDiverged: a scene went non-finite or ran away, when
                ``on_divergence="raise"``.
        """
        if not self._has_reset:
            raise RuntimeError("call reset() before step()")
        if not isinstance(n_steps, int) or n_steps < 1:
            raise ValueError(f"n_steps must be an int >= 1; got {n_steps!r}")
        cmd = self._check_command(command)
        self.s_cmd.from_torch(cmd)
        if self.layout == "owned":
            self._step_owned(n_steps, self.n_substeps, self.dt)
        else:
            self._step_atomic(n_steps, self.n_substeps, self.dt)
        self._check_divergence()

    def _check_divergence(self):
        raise_if_diverged(self, DIVERGENCE_REASONS)

    def scene_parameters(self, b: int) -> dict:
        """The physical parameters of scene ``b`` as plain numbers (for logs and errors)."""
        p = self._params
        nb = int(p.num_balls[b])
        return {
            "resolution": self.n,
            "gravity": float(p.gravity[b]),
            "stiffness": float(p.stiffness[b]),
            "num_balls": nb,
            "density_ratio": [round(float(x), 4) for x in p.density_ratio[b, :nb]],
            "ball_radius": [round(float(x), 4) for x in p.ball_radius[b, :nb]],
            "spoon_shape": [round(float(x), 4) for x in p.spoon_shape[b]],
        }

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
            fluid_mass=self.fluid_mass.to_torch(),
            particle_count=self.n_part.to_torch().long(),
            time=self.time.to_torch().float(),
            diverged=diverged,
            grid_velocity=self.grid_velocity() if grid else None,
        )
        if diverged.any():
            state = state.sanitized(diverged)
        return state

    def particles(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Particle positions (B, P, 2), velocities (B, P, 2) and a (B, P) mask of the live ones."""
        n = self.n_part.to_torch().long()
        mask = torch.arange(self.P)[None, :] < n[:, None]
        return self.x.to_torch(), self.v.to_torch(), mask

    def particle_J(self) -> torch.Tensor:
        """(B, P) volume ratio J of every particle slot (1 is uncompressed)."""
        return self.J.to_torch()

    @property
    def params(self) -> SceneParams2D:
        """The parameters in force per scene, with realised initial layouts."""
        if self._params is None:
            raise RuntimeError("call reset() first")
        return self._params

    def render(self, scene: int = 0, size: int = 384):
        """An (H, W, 3) uint8 frame of one scene: water, balls (a colour each) and spoon."""
        from .render2d import render_scene

        return render_scene(self, scene, size=size)
