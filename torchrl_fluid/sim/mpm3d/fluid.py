"""The water of the 3D scenes: MLS-MPM particle-to-grid, grid update and grid-to-particle (Taichi funcs).

:class:`Water3D` is a mixin of :class:`~torchrl_fluid.sim.mpm3d.simulator.MPMSimulator3D`
beside the dimension-free MPM phases of :class:`~torchrl_fluid.sim.core.mpm.MPMBase`
(the ball coupling among them). Here are the 3D loops: P2G and G2P over a
particle's 3x3x3 stencil, the grid node update with the walls (the floor open
to water when it drains), and the owned layout's sparse grid: blocks of
``BLOCK``^3 cells that some particle's stencil touches, double-buffered (set
``bpar[b]`` serves this substep's grid loops while G2P marks the other one),
so a scene's thread visits only the nodes that hold water. Particles that
drain flag their slot for the spouts (see :mod:`.spouts`).
"""
import taichi as ti

BLOCK = 4  # cells per side of a grid block: owned-layout grid loops visit only blocks holding water


@ti.func
def bspline(d):
    """Quadratic B-spline weight of a node at offset d (cells) from the particle."""
    a = ti.abs(d)
    return ti.select(a < 0.5, 0.75 - a * a, 0.5 * (1.5 - a) * (1.5 - a))


@ti.data_oriented
class Water3D:
    """The 3D water's fields and MPM funcs (one scene ``b`` per call); see the module docstring."""

    def _alloc_fluid(self) -> None:
        """The water's fields (core.mpm.MPMBase), which particle slots hold water, the owned layout's blocks."""
        self._alloc_water()
        self.alive = ti.field(ti.i32, shape=(self.B, self.P))
        self.nblk = tuple((n + BLOCK - 1) // BLOCK for n in self.grid_shape)
        self.blk = ti.field(ti.i32, shape=(self.B, 2) + self.nblk)
        self.bpar = ti.field(ti.i32, shape=self.B)

    # ------------------------------------------------------- owned layout's blocks
    @ti.func
    def _mark_blocks(self, b, pos, par):
        """Flag the blocks that the 3x3x3 stencil of a particle at ``pos`` touches."""
        base = ti.cast(pos * self.inv_dx - 0.5, ti.i32)
        lo = base // BLOCK
        hi = (base + 2) // BLOCK
        for i in range(lo[0], hi[0] + 1):
            for j in range(lo[1], hi[1] + 1):
                for k in range(lo[2], hi[2] + 1):
                    self.blk[b, par, i, j, k] = 1

    @ti.func
    def _node_live(self, b, i, j, k, par):
        """Node written by this substep's P2G (owned layout: in a flagged block)."""
        return self.blk[b, par, i // BLOCK, j // BLOCK, k // BLOCK] == 1

    @ti.func
    def _each_live_node(self, b, dt, update: ti.template()):
        """Every node of scene ``b``'s flagged blocks inside its grid box: cleared, or updated when ``update``."""
        par = self.bpar[b]
        gb = self.gbox[b]
        for bi in range(gb[0] // BLOCK, gb[1] // BLOCK + 1):
            for bj in range(gb[2] // BLOCK, gb[3] // BLOCK + 1):
                for bk in range(gb[4] // BLOCK, gb[5] // BLOCK + 1):
                    if self.blk[b, par, bi, bj, bk] == 1:
                        for i in range(bi * BLOCK, ti.min(bi * BLOCK + BLOCK, self.nx)):
                            for j in range(bj * BLOCK, ti.min(bj * BLOCK + BLOCK, self.ny)):
                                for k in range(bk * BLOCK, ti.min(bk * BLOCK + BLOCK, self.nz)):
                                    if ti.static(update):
                                        self._grid_node(b, ti.Vector([i, j, k]), dt, True)
                                    else:
                                        self._clear_node(b, ti.Vector([i, j, k]))

    @ti.func
    def _clear_marks(self, b, par):
        """Unflag every block of set ``par``."""
        for bi, bj, bk in ti.ndrange(self.nblk[0], self.nblk[1], self.nblk[2]):
            self.blk[b, par, bi, bj, bk] = 0

    # --------------------------------------------------------------- MPM phases
    @ti.func
    def _clear_node(self, b, node):
        self.grid_v[b, node] = ti.Vector([0.0, 0.0, 0.0])
        self.grid_m[b, node] = 0.0
        self.grid_flag[b, node] = 0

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
                wi = bspline(di)
                for j in range(3):
                    dj = ti.cast(j, ti.f32) - fx[1]
                    wij = wi * bspline(dj)
                    for k in range(3):
                        dk = ti.cast(k, ti.f32) - fx[2]
                        weight = wij * bspline(dk)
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
    def _wall_bc(self, node, v):
        for d in ti.static(range(3)):
            # with a drain the floor is open to the water (balls still land on it): water that
            # reaches it leaves instead of piling up in the wall cells
            if ti.static(d != 1 or not self.cfg.drain):
                if node[d] < self.bound and v[d] < 0:
                    v[d] = 0.0
            if node[d] > self.grid_shape[d] - 1 - self.bound and v[d] > 0:
                v[d] = 0.0
        return v

    @ti.func
    def _coupling_mass(self, b, node, owned: ti.template()):
        """Water mass of a node for the ball coupling; 0 for a stale node outside this substep's blocks."""
        m = self.grid_m[b, node]
        if ti.static(owned):
            if not self._node_live(b, node[0], node[1], node[2], self.bpar[b]):
                m = 0.0
        return m

    @ti.func
    def _push_out_of_balls(self, b, x, v, owned: ti.template()):
        """(x, v) of a particle moved out of any ball it ended inside; the ball takes the momentum it lost.

        So the exchange conserves momentum (a thin jet mostly acts through this
        path); serial per scene in the owned layout: a Gauss-Seidel inelastic collision.
        """
        xo = x
        vo = v
        for q in range(self.N):
            if self.bactive[b, q] == 1:
                xo, vo, vn, nrm = self._out_of_ball(b, q, xo, vo)
                if vn < 0.0:
                    imp = self.p_mass * vn * nrm
                    if ti.static(owned):
                        self.bv[b, q] = self.bv[b, q] + imp / self.bmass[b, q]
                        self.bimpulse[b, q] = self.bimpulse[b, q] + imp
                    else:
                        ti.atomic_add(self.bv[b, q], imp / self.bmass[b, q])
                        ti.atomic_add(self.bimpulse[b, q], imp)
        return xo, vo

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
                wi = bspline(di)
                for j in range(3):
                    dj = ti.cast(j, ti.f32) - fx[1]
                    wij = wi * bspline(dj)
                    for k in range(3):
                        dk = ti.cast(k, ti.f32) - fx[2]
                        weight = wij * bspline(dk)
                        g_v = self.grid_v[b, base[0] + i, base[1] + j, base[2] + k]
                        new_v += weight * g_v
                        new_C += 4.0 * self.inv_dx * weight * g_v.outer_product(ti.Vector([di, dj, dk]))
            xn = xp + dt * new_v
            if self.grid_flag[b, base[0] + 1, base[1] + 1, base[2] + 1] == 1:
                xn, new_v = self._push_out_of_balls(b, xn, new_v, owned)
            xn, new_v, new_C = self._checked_motion(b, xp, xn, new_v, new_C)
            xn = self._store_particle(b, p, xn, new_v, new_C, dt, 1.0)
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

    # ------------------------------------------------------------------ reset
    @ti.func
    def _reset_water(self, b, q, xp: ti.template(), jp: ti.template(), npart: ti.template(), full_grid):
        """Scene ``b``'s particles from row ``q`` of a reset's arrays, a clear grid, the blocks they touch."""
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
            self._clear_node(b, ti.Vector([i, j, k]))
        self.bpar[b] = 0
        self._clear_marks(b, 0)
        self._clear_marks(b, 1)
        for p in range(self.P):
            if p < npart[q]:
                self._mark_blocks(b, self.x[b, p], 0)
        self.gbox[b] = ti.Vector([0, self.nx - 1, 0, self.ny - 1, 0, self.nz - 1])
        if full_grid == 0:
            self._grid_box_from_particles(b)
        self.fluid_mass[b] = npart[q] * self.p_mass
