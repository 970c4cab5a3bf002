"""The rigid side of the 2D scenes: spoon geometry and kinematics, ball contacts (Taichi funcs).

A mixin of both 2D solvers (:class:`~torchrl_fluid.sim.mpm2d.MPMSimulator2D`
and :class:`~torchrl_fluid.sim.sph2d.SPHSimulator2D`), so each solver module
holds only its fluid, and a spoon command and a ball contact mean the same on
both. Its fields (``s_pose, s_vel, s_cmd, s_shape, s_aabb`` for the spoon,
``bx, bv, btheta, bomega, br, bmass, bactive, bcontact`` for the balls,
``diverged``) and ``N, dx, wall_lo, wall_hi, cfg, _vel_lo, _vel_hi, _pos_lo,
_pos_hi`` come from :class:`~torchrl_fluid.sim.scene2d.Scenes2D`; the solver
sets ``speed_limit``.
"""
import taichi as ti


@ti.func
def _cross(a, b):
    return a[0] * b[1] - a[1] * b[0]


@ti.func
def _perp(a):
    return ti.Vector([-a[1], a[0]])


@ti.func
def _segment_closest(p, a, b):
    ab = b - a
    t = ti.math.clamp((p - a).dot(ab) / ti.max(ab.dot(ab), 1e-12), 0.0, 1.0)
    return a + t * ab


@ti.func
def _is_finite(x):
    return (x == x) and (ti.abs(x) < 1e30)


@ti.func
def _rotate(v, c, s):
    return ti.Vector([c * v[0] - s * v[1], s * v[0] + c * v[1]])


@ti.data_oriented
class RigidBodies2D:
    """Spoon and ball funcs shared by both 2D solvers' kernels (one scene ``b`` per call)."""

    # ------------------------------------------------------------ spoon geometry
    @ti.func
    def _spoon_points(self, b):
        sh = self.s_shape[b]
        w, h, s, f = sh[0], sh[1], sh[2], sh[3]
        p0 = ti.Vector([-0.5 * w, 0.0])
        p1 = ti.Vector([0.5 * w, 0.0])
        pl = ti.Vector([-0.5 * w + (s - f) * h, h])
        pr = ti.Vector([0.5 * w + (s + f) * h, h])
        return p0, p1, pl, pr

    @ti.func
    def _spoon_sdf(self, b, pw):
        """Signed distance and outward world normal of the spoon at world point ``pw``."""
        pose = self.s_pose[b]
        c, s = ti.cos(pose[2]), ti.sin(pose[2])
        d = pw - ti.Vector([pose[0], pose[1]])
        pl_ = ti.Vector([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
        p0, p1, pl, pr = self._spoon_points(b)
        q = _segment_closest(pl_, p0, p1)
        best = (pl_ - q).norm_sqr()
        q2 = _segment_closest(pl_, p0, pl)
        d2 = (pl_ - q2).norm_sqr()
        if d2 < best:
            best, q = d2, q2
        q3 = _segment_closest(pl_, p1, pr)
        d3 = (pl_ - q3).norm_sqr()
        if d3 < best:
            best, q = d3, q3
        dist = ti.sqrt(best)
        nl = ti.Vector([0.0, 1.0])
        if dist > 1e-9:
            nl = (pl_ - q) / dist
        return dist - 0.5 * self.s_shape[b][4], _rotate(nl, c, s)

    @ti.func
    def _spoon_point_velocity(self, b, pw):
        pose, vel = self.s_pose[b], self.s_vel[b]
        r = pw - ti.Vector([pose[0], pose[1]])
        return ti.Vector([vel[0] - vel[2] * r[1], vel[1] + vel[2] * r[0]])

    @ti.func
    def _in_spoon_aabb(self, b, p):
        a = self.s_aabb[b]
        return p[0] >= a[0] and p[0] <= a[1] and p[1] >= a[2] and p[1] <= a[3]

    @ti.func
    def _spoon_extent(self, b, angle):
        """Bounds (lo, hi) of the spoon's centre-line points, rotated by ``angle``, relative to its origin."""
        c, s = ti.cos(angle), ti.sin(angle)
        p0, p1, pl, pr = self._spoon_points(b)
        lo = ti.Vector([1e9, 1e9])
        hi = ti.Vector([-1e9, -1e9])
        for q in ti.static([p0, p1, pl, pr]):
            w = _rotate(q, c, s)
            lo = ti.min(lo, w)
            hi = ti.max(hi, w)
        return lo, hi

    @ti.func
    def _update_spoon_aabb(self, b):
        pose = self.s_pose[b]
        lo, hi = self._spoon_extent(b, pose[2])
        margin = 0.5 * self.s_shape[b][4] + 2.5 * self.dx
        self.s_aabb[b] = ti.Vector([pose[0] + lo[0] - margin, pose[0] + hi[0] + margin,
                                    pose[1] + lo[1] - margin, pose[1] + hi[1] + margin])

    @ti.func
    def _spoon_kinematics(self, b, dt):
        vlo = ti.Vector(self._vel_lo)
        vhi = ti.Vector(self._vel_hi)
        plo = ti.Vector(self._pos_lo)
        phi = ti.Vector(self._pos_hi)
        vel = ti.min(ti.max(self.s_vel[b] + dt * self.s_cmd[b], vlo), vhi)
        pose = self.s_pose[b] + dt * vel
        for d in ti.static(range(3)):
            if pose[d] < plo[d]:
                pose[d] = plo[d]
                vel[d] = ti.max(vel[d], 0.0)
            if pose[d] > phi[d]:
                pose[d] = phi[d]
                vel[d] = ti.min(vel[d], 0.0)
        # Stop short of the tank's faces by three cells, as MPM does: room for water to
        # flow out rather than be squeezed between a kinematic spoon and a wall.
        lo, hi = self._spoon_extent(b, pose[2])
        gap = 0.5 * self.s_shape[b][4] + 3.0 * self.dx
        for d in ti.static(range(2)):
            if pose[d] + lo[d] < self.wall_lo + gap:
                pose[d] = self.wall_lo + gap - lo[d]
                vel[d] = ti.max(vel[d], 0.0)
            if pose[d] + hi[d] > self.wall_hi - gap:
                pose[d] = self.wall_hi - gap - hi[d]
                vel[d] = ti.min(vel[d], 0.0)
        self.s_pose[b] = pose
        self.s_vel[b] = vel
        self._update_spoon_aabb(b)

    @ti.func
    def _push_out_of_bodies(self, b, x, v):
        """(x, v) of a fluid point moved out of any ball or the spoon it ended inside.

        The point goes to the body's surface and loses its velocity into the
        body (relative to the body's surface velocity; a disc's spin moves its
        surface tangentially, so only the ball's linear velocity counts), so
        no fluid leaks through a body whatever the solver.
        """
        xo = x
        vo = v
        for k in range(self.N):
            if self.bactive[b, k] == 1:
                d = xo - self.bx[b, k]
                r = self.br[b, k]
                d2 = d.norm_sqr()
                if d2 < r * r:
                    dist = ti.sqrt(d2)
                    nrm = ti.Vector([0.0, 1.0])
                    if dist > 1e-9:
                        nrm = d / dist
                    xo = self.bx[b, k] + nrm * r
                    vn = (vo - self.bv[b, k]).dot(nrm)
                    if vn < 0.0:
                        vo -= vn * nrm
        if self._in_spoon_aabb(b, xo):
            phi, nrm = self._spoon_sdf(b, xo)
            if phi < 0.0:
                xo -= phi * nrm
                vn = (vo - self._spoon_point_velocity(b, xo)).dot(nrm)
                if vn < 0.0:
                    vo -= vn * nrm
        return xo, vo

    @ti.func
    def _resolve_static_contact(self, b, k, nrm, pen, vs, kind: ti.template()):
        """Impulse and projection of ball k against a kinematic body (wall, spoon) moving at vs."""
        r = self.br[b, k]
        m = self.bmass[b, k]
        inertia = 0.5 * m * r * r
        rc = -r * nrm
        V = self.bv[b, k]
        om = self.bomega[b, k]
        vrel = V + om * _perp(rc) - vs
        vn = vrel.dot(nrm)
        if vn < 0.0:
            jn = -(1.0 + self.cfg.restitution) * vn * m
            t = _perp(nrm)
            vt = vrel.dot(t)
            kt = 1.0 / m + r * r / inertia
            jt = ti.math.clamp(-vt / kt, -self.cfg.friction * jn, self.cfg.friction * jn)
            V += (jn * nrm + jt * t) / m
            om += _cross(rc, jt * t) / inertia
        self.bv[b, k] = V
        self.bomega[b, k] = om
        self.bx[b, k] = self.bx[b, k] + pen * nrm
        self.bcontact[b, k, kind] = 1

    @ti.func
    def _rigid_step(self, b, dt):
        for k in range(self.N):
            if self.bactive[b, k] == 1:
                c = self.bx[b, k]
                r = self.br[b, k]
                zero = ti.Vector([0.0, 0.0])
                if c[0] - r < self.wall_lo:
                    self._resolve_static_contact(b, k, ti.Vector([1.0, 0.0]), self.wall_lo - (c[0] - r), zero, 0)
                if c[0] + r > self.wall_hi:
                    self._resolve_static_contact(b, k, ti.Vector([-1.0, 0.0]), c[0] + r - self.wall_hi, zero, 0)
                c = self.bx[b, k]
                if c[1] - r < self.wall_lo:
                    self._resolve_static_contact(b, k, ti.Vector([0.0, 1.0]), self.wall_lo - (c[1] - r), zero, 0)
                if c[1] + r > self.wall_hi:
                    self._resolve_static_contact(b, k, ti.Vector([0.0, -1.0]), c[1] + r - self.wall_hi, zero, 0)
                c = self.bx[b, k]
                if self._in_spoon_aabb(b, c):
                    phi, nrm = self._spoon_sdf(b, c)
                    if phi < r:
                        vs = self._spoon_point_velocity(b, c - phi * nrm)
                        self._resolve_static_contact(b, k, nrm, r - phi, vs, 2)
        for k in range(self.N):
            for l in range(k + 1, self.N):
                if self.bactive[b, k] == 1 and self.bactive[b, l] == 1:
                    d = self.bx[b, l] - self.bx[b, k]
                    rk, rl = self.br[b, k], self.br[b, l]
                    dist = d.norm()
                    if dist < rk + rl and dist > 1e-9:
                        nrm = d / dist
                        mk, ml = self.bmass[b, k], self.bmass[b, l]
                        ik, il = 0.5 * mk * rk * rk, 0.5 * ml * rl * rl
                        ck, cl = rk * nrm, -rl * nrm
                        vrel = (self.bv[b, l] + self.bomega[b, l] * _perp(cl)) - (self.bv[b, k] + self.bomega[b, k] * _perp(ck))
                        vn = vrel.dot(nrm)
                        if vn < 0.0:
                            jn = -(1.0 + self.cfg.restitution) * vn / (1.0 / mk + 1.0 / ml)
                            t = _perp(nrm)
                            vt = vrel.dot(t)
                            kt = 1.0 / mk + 1.0 / ml + rk * rk / ik + rl * rl / il
                            jt = ti.math.clamp(-vt / kt, -self.cfg.friction * jn, self.cfg.friction * jn)
                            imp = jn * nrm + jt * t
                            self.bv[b, l] = self.bv[b, l] + imp / ml
                            self.bv[b, k] = self.bv[b, k] - imp / mk
                            self.bomega[b, l] = self.bomega[b, l] + _cross(cl, jt * t) / il
                            self.bomega[b, k] = self.bomega[b, k] - _cross(ck, jt * t) / ik
                        pen = rk + rl - dist
                        wk = (1.0 / mk) / (1.0 / mk + 1.0 / ml)
                        self.bx[b, k] = self.bx[b, k] - wk * pen * nrm
                        self.bx[b, l] = self.bx[b, l] + (1.0 - wk) * pen * nrm
                        self.bcontact[b, k, 1] = 1
                        self.bcontact[b, l, 1] = 1
        for k in range(self.N):
            if self.bactive[b, k] == 1:
                V = self.bv[b, k]
                if not (_is_finite(V[0]) and _is_finite(V[1]) and _is_finite(self.bomega[b, k])):
                    self.diverged[b] = 4
                    self.bv[b, k] = ti.Vector([0.0, 0.0])
                    self.bomega[b, k] = 0.0
                elif V.norm_sqr() > self.speed_limit * self.speed_limit:
                    self.diverged[b] = 4
                self.bx[b, k] = ti.min(ti.max(self.bx[b, k] + dt * self.bv[b, k], 0.0), 1.0)
                self.btheta[b, k] = self.btheta[b, k] + dt * self.bomega[b, k]
