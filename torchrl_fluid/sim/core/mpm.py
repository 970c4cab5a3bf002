"""What the 2D and 3D MLS-MPM solvers share: both layouts' drivers, the dimension-free phases, the coupling.

:class:`MPMBase` is a mixin of :class:`~torchrl_fluid.sim.mpm2d.simulator.MPMSimulator2D`
and :class:`~torchrl_fluid.sim.mpm3d.simulator.MPMSimulator3D`. Both run one
control step as the same phases (begin, [emit,] clear, P2G, grid, bodies, G2P,
end) in one of two memory layouts:

* ``"owned"`` (CPU): one kernel launch per call (:meth:`MPMBase._step_owned`),
  each scene owned by one thread, which runs the solver's
  ``_owned_substep(b, dt)`` (its grid loops differ per dimension) with plain
  grid writes;
* ``"atomic"`` (GPU): one launch per phase (:meth:`MPMBase._step_atomic`),
  parallel over (scene, particle) and (scene, node) with atomic scatter.

The phases, the water/ball coupling, the particle checks and the J update are
written here once over ``DIM`` dimensions: Taichi unrolls the dimension at
compile time. The host sets ``DIM``, ``grid_shape``, ``B``, ``P``, ``N``,
``dx``, ``inv_dx``, ``p_vol``, ``p_mass``, ``coupling_band``, ``inner_lift``,
``crowd_relax``, ``crowd_tolerance``, ``speed_limit``,
``layout``, ``n_substeps``, ``dt`` and ``_particle_lo``/``_particle_hi`` (the
box particles are kept in), calls :meth:`_alloc_water`, and provides the
funcs ``_p2g(b, p, dt, owned)``, ``_g2p(b, p, dt, owned)``,
``_clear_node(b, node)``, ``_wall_bc(node, v)``,
``_coupling_mass(b, node, owned)``, ``_move_bodies(b, dt, owned)`` and
``_owned_substep(b, dt)`` (optionally ``_node_bodies``), and the kernel
``_k_export_grid(out)``.
"""
import taichi as ti
import torch

from .batching import SCENE_STRIDE
from .checks import need
from .ti_math import all_finite


def resolve_layout(layout: str, runtime) -> str:
    """``"owned"`` or ``"atomic"``: ``"auto"`` is owned on CPU (float atomics are slow there), atomic elsewhere."""
    if layout == "auto":
        return "owned" if runtime.is_cpu else "atomic"
    return layout


def check_mpm_settings(cfg) -> None:
    """The settings of an MLS-MPM solver's config beside the scene's: time step, layout, coupling band."""
    need(0.05 <= cfg.cfl <= 1.0, f"cfl must lie in [0.05, 1.0]; got {cfg.cfl}")
    need(cfg.layout in ("auto", "owned", "atomic"), f"layout must be 'auto', 'owned' or 'atomic'; got {cfg.layout!r}")
    need(0.0 <= cfg.coupling_band <= 3.0, f"coupling_band must lie in [0, 3] cells; got {cfg.coupling_band}")


@ti.data_oriented
class MPMBase:
    """The water's fields, both layouts' drivers, the dimension-free phases, the ball coupling and the J update."""

    def _alloc_water(self) -> None:
        """Particle and grid fields, the particles' and the grid's bounding boxes, per-scene water values."""
        B, P, D, f32 = self.B, self.P, self.DIM, ti.f32
        grid = (B,) + tuple(self.grid_shape)
        self.x = ti.Vector.field(D, f32, shape=(B, P))
        self.v = ti.Vector.field(D, f32, shape=(B, P))
        self.C = ti.Matrix.field(D, D, f32, shape=(B, P))
        self.J = ti.field(f32, shape=(B, P))
        self.grid_v = ti.Vector.field(D, f32, shape=grid)
        self.grid_m = ti.field(f32, shape=grid)
        self.grid_flag = ti.field(ti.i32, shape=grid)  # node near a rigid surface
        self.pbox = ti.Vector.field(2 * D, f32, shape=B)  # particle bounds (min, max) per axis
        self.gbox = ti.Vector.field(2 * D, ti.i32, shape=B)  # grid nodes in use (first, last) per axis, inclusive
        self.fluid_mass = ti.field(f32, shape=B)
        self.stiffness = ti.field(f32, shape=B)
        self._no_particles_box = [1e9, -1e9] * D  # what G2P's running bounds start from

    def _advance(self, n_steps: int) -> None:
        if self.layout == "owned":
            self._step_owned(n_steps, self.n_substeps, self.dt)
        else:
            self._step_atomic(n_steps, self.n_substeps, self.dt)

    # ------------------------------------------------- owned layout (CPU): one launch
    @ti.kernel
    def _step_owned(self, n_ctrl: ti.i32, n_sub: ti.i32, dt: ti.f32):
        # one thread per scene (see SCENE_STRIDE), each running all its control steps
        for t in range(self.B * SCENE_STRIDE):
            if t % SCENE_STRIDE != 0:
                continue
            b = t // SCENE_STRIDE
            for _ in range(n_ctrl):
                if self.active[b] == 1:
                    self._begin_control_step(b)
                for s in range(n_sub):
                    if self.active[b] == 1:
                        self._owned_substep(b, dt)
                        self.time[b] += dt
                        if self.diverged[b] != 0:
                            self.active[b] = 0
                self._end_control_step(b)

    @ti.func
    def _end_control_step(self, b):
        """What scene ``b`` does after a control step's substeps (nothing; the 3D spouts' recycling here)."""
        pass

    # -------------------------------------------- atomic layout (GPU): per-phase launches
    def _step_atomic(self, n_ctrl: int, n_sub: int, dt: float):
        for _ in range(n_ctrl):
            self._k_begin()
            for _ in range(n_sub):
                self._atomic_sources(dt)
                self._k_clear()
                self._k_p2g(dt)
                self._k_grid(dt)
                self._k_bodies(dt)
                self._k_g2p(dt)
                self._k_end(dt)
            self._atomic_control_step_end()

    def _atomic_sources(self, dt: float) -> None:
        """Launches that add water before a substep's P2G (none; the 3D spouts emit here)."""

    def _atomic_control_step_end(self) -> None:
        """Launches after a control step's substeps (none; the 3D spouts' recycling here)."""

    @ti.func
    def _node_of(self, I):
        """The grid node of a struct-for index I = (scene, node...)."""
        return ti.Vector([I[d + 1] for d in ti.static(range(self.DIM))])

    @ti.kernel
    def _k_clear(self):
        for b in range(self.B):
            self.fluid_mass[b] = 0.0
        for I in ti.grouped(self.grid_m):
            self._clear_node(I[0], self._node_of(I))

    @ti.kernel
    def _k_p2g(self, dt: ti.f32):
        for b, p in ti.ndrange(self.B, self.P):
            if self.active[b] == 1 and p < self.n_part[b]:
                self._p2g(b, p, dt, False)

    @ti.kernel
    def _k_grid(self, dt: ti.f32):
        for I in ti.grouped(self.grid_m):
            if self.active[I[0]] == 1:
                self._grid_node(I[0], self._node_of(I), dt, False)

    @ti.kernel
    def _k_bodies(self, dt: ti.f32):
        for b in range(self.B):
            if self.active[b] == 1:
                self._move_bodies(b, dt, False)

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

    # ----------------------------------------------------------- phase funcs
    @ti.func
    def _grid_box_from_particles(self, b):
        """The nodes (first, last per axis) that scene ``b``'s particles' stencils reach; empty without particles."""
        pb = self.pbox[b]
        box = ti.Vector.zero(ti.i32, 2 * self.DIM)
        if pb[0] > pb[1]:  # no particles: an empty box
            for d in ti.static(range(self.DIM)):
                box[2 * d] = 1
        else:
            for d in ti.static(range(self.DIM)):
                box[2 * d] = ti.max(ti.cast(pb[2 * d] * self.inv_dx - 0.5, ti.i32), 0)
                box[2 * d + 1] = ti.min(ti.cast(pb[2 * d + 1] * self.inv_dx - 0.5, ti.i32) + 2, self.grid_shape[d] - 1)
        self.gbox[b] = box

    @ti.func
    def _grow_pbox(self, b, x):
        """Widen scene ``b``'s particle bounds to hold ``x``."""
        pb = self.pbox[b]
        for d in ti.static(range(self.DIM)):
            pb[2 * d] = ti.min(pb[2 * d], x[d])
            pb[2 * d + 1] = ti.max(pb[2 * d + 1], x[d])
        self.pbox[b] = pb

    @ti.func
    def _grid_node(self, b, node, dt, owned: ti.template()):
        """Grid update of one node holding water: momentum to velocity, gravity, bodies, walls.

        The node's mass adds to the scene's ``fluid_mass``; the solver's
        ``_node_bodies`` applies its kinematic bodies (the 2D spoon).
        """
        m = self.grid_m[b, node]
        if m > 0:
            if ti.static(owned):
                self.fluid_mass[b] = self.fluid_mass[b] + m
            else:
                ti.atomic_add(self.fluid_mass[b], m)
            v = self.grid_v[b, node] / m
            v[1] -= dt * self.gravity[b]
            v = self._node_bodies(b, node, m, v, owned)
            self.grid_v[b, node] = self._wall_bc(node, v)

    @ti.func
    def _node_bodies(self, b, node, m, v, owned: ti.template()):
        """A node's velocity after the kinematic bodies' boundary condition (none by default)."""
        return v

    @ti.func
    def _exchange(self, nrm, inside):
        """Which part of a node's velocity relative to a ball the collision exchanges: a symmetric matrix.

        Along the normal ``nrm`` always; a node inside the ball also exchanges
        the up component of its tangential velocity, ``t t^T`` with ``t = e_y -
        (e_y . n) n``: in full on the ball's sides, not at all at its top and
        bottom, so the water's vertical push on the nodes beside the centre
        lifts the ball while water under it still slips out sideways. A solver
        without ``inner_lift`` exchanges along the normal only (the 3D one,
        whose spheres of one or two cells' radius this was not measured on).
        """
        P = nrm.outer_product(nrm)
        if ti.static(self.inner_lift) and inside:
            t = -nrm[1] * nrm
            t[1] += 1.0
            P += t.outer_product(t)
        return P

    @ti.func
    def _couple_balls(self, b, dt, owned: ti.template()):
        """Gravity and the implicit ball/water exchange, one scene, all balls (serial).

        Each ball and the grid nodes within ``coupling_band`` of its surface
        whose water moves into it meet in an inelastic collision along the
        nodes' normals, solved implicitly, which stays stable for light balls
        among heavy water. A disc's or sphere's normal passes through its
        centre, so the exchange is linear only (free slip, no torque). Nodes
        within 1.5 cells of the band are flagged so that G2P projects their
        particles out of the ball.
        """
        gb = self.gbox[b]
        for k in range(self.N):
            if self.bactive[b, k] == 1:
                c = self.bx[b, k]
                r = self.br[b, k]
                mb = self.bmass[b, k]
                fall = ti.Vector.zero(ti.f32, self.DIM)
                fall[1] = -dt * self.gravity[b]
                V = self.bv[b, k] + fall
                band = self.coupling_band
                reach = r + band + 1.5 * self.dx
                lo = ti.cast((c - reach) * self.inv_dx, ti.i32)
                hi = ti.cast((c + reach) * self.inv_dx, ti.i32) + 1
                for d in ti.static(range(self.DIM)):
                    lo[d] = ti.max(lo[d], gb[2 * d])
                    hi[d] = ti.min(hi[d], gb[2 * d + 1])
                A = ti.Matrix.identity(ti.f32, self.DIM) * mb
                rhs = mb * V
                Vn = V
                any_contact = 0
                # pass 0 gathers the system over the band's nodes, pass 1 (after a contact) applies its solution;
                # one loop for both, so the node test is compiled once
                for solve in range(2):
                    if solve == 1 and any_contact == 1:
                        Vn = A.inverse() @ rhs
                    if solve == 0 or any_contact == 1:
                        for node in ti.grouped(ti.ndrange(*[(lo[d], hi[d] + 1) for d in ti.static(range(self.DIM))])):
                            m = self._coupling_mass(b, node, owned)
                            if m > 0:
                                rel = node * self.dx - c
                                dist = rel.norm()
                                if solve == 0 and dist < reach:
                                    self.grid_flag[b, node] = 1
                                if dist < r + band and dist > 1e-9:
                                    nrm = rel / dist
                                    vg = self.grid_v[b, node]
                                    if (vg - V).dot(nrm) < 0.0:
                                        P = self._exchange(nrm, dist < r)
                                        if solve == 0:
                                            A += m * P
                                            rhs += m * (P @ vg)
                                            any_contact = 1
                                        else:
                                            vg += P @ (Vn - vg)
                                            self.grid_v[b, node] = self._wall_bc(node, vg)
                if any_contact == 1:
                    self.bimpulse[b, k] = self.bimpulse[b, k] + mb * (Vn - V)
                    V = Vn
                self.bv[b, k] = V

    @ti.func
    def _checked_motion(self, b, xp, x, v, C):
        """A particle's G2P result (x, v, C), checked: non-finite values flag the scene (reason 1)
        and leave the particle at ``xp`` at rest; a speed above a cell per substep flags reason 2."""
        xn, vn, Cn = x, v, C
        if not (all_finite(x) and all_finite(v)):
            self.diverged[b] = 1
            xn = xp
            vn = ti.Vector.zero(ti.f32, self.DIM)
            Cn = ti.Matrix.zero(ti.f32, self.DIM, self.DIM)
        elif v.norm_sqr() > self.speed_limit * self.speed_limit:
            self.diverged[b] = 2
        return xn, vn, Cn

    @ti.func
    def _store_particle(self, b, p, x, v, C, dt, crowd_J):
        """Write particle ``p``'s new state, kept inside the grid's inner box, with its new J; returns x.

        ``crowd_J`` is the volume ratio the water mass around the particle implies (see :meth:`_next_J`).
        """
        xn = ti.min(ti.max(x, ti.Vector(self._particle_lo)), ti.Vector(self._particle_hi))
        Jn = self._next_J(b, p, dt, C, crowd_J)
        self.x[b, p] = xn
        self.v[b, p] = v
        self.C[b, p] = C
        self.J[b, p] = Jn
        return xn

    @ti.func
    def _next_J(self, b, p, dt, new_C, crowd_J):
        """Particle ``p``'s volume ratio after a substep of velocity gradient ``new_C``.

        Water holds no tension, so J > 1 would only store a stretch that never
        acts: capping it at 1 lets separated water rejoin at zero pressure (free-
        surface behaviour). A J at or below 0.05 (20x compression) flags the
        scene as diverged (reason 3) and is held there.

        J follows the velocity's divergence, not the particles' positions, so
        particles that crowd together (merged by a body's projection, or
        squeezed where the grid velocity's divergence misses it) would lose
        volume unnoticed. ``crowd_J`` is the ratio the water mass on the
        particle's stencil implies (rest mass of a node over the mass there);
        where it is below J by more than ``crowd_tolerance``, J relaxes towards
        it (plus that tolerance) by ``crowd_relax`` per substep, so crowded
        water gets the pressure that spreads it again. It only ever compresses:
        at a free surface, a wall or a body the stencil is part empty and the
        mass reads low, which says nothing; the tolerance keeps the stencil's
        sampling noise from compressing (and so expanding) settled water.
        ``crowd_relax`` 0 compiles the check out.
        """
        Jn = ti.min(self.J[b, p] * (1.0 + dt * new_C.trace()), 1.0)
        if ti.static(self.crowd_relax > 0.0):
            excess = crowd_J + self.crowd_tolerance - Jn
            if excess < 0.0:
                Jn += self.crowd_relax * excess
        if not (Jn > 0.05):
            self.diverged[b] = 3
            Jn = ti.max(Jn, 0.05)
        return Jn

    # ------------------------------------------------------------------ state
    def grid_velocity(self) -> torch.Tensor:
        """(B, DIM, *grid) grid velocity after the last substep; nodes without water read 0.

        2D: (B, 2, H, W) (vx, vy), row 0 at the tank's floor; 3D: (B, 3, X, Y,
        Z), index [.., i, j, k] at node (i, j, k) * dx. A frozen (diverged)
        scene reads 0 everywhere.
        """
        out = torch.zeros((self.B, self.DIM) + tuple(self.grid_shape), dtype=torch.float32)
        self._k_export_grid(out)
        dead = self.diverged.to_torch() != 0
        if dead.any():
            out[dead] = 0.0
        return out

    def particle_J(self) -> torch.Tensor:
        """(B, P) volume ratio J of every particle slot (1 is uncompressed)."""
        return self.J.to_torch()
