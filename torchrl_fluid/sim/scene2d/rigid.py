"""The rigid side of the 2D scenes: spoon geometry and kinematics, the discs' contacts (Taichi funcs).

A mixin of both 2D solvers (:class:`~torchrl_fluid.sim.mpm2d.simulator.MPMSimulator2D`
and :class:`~torchrl_fluid.sim.sph.simulator.SPHSimulator2D`), so each solver
module holds only its fluid, and a spoon command and a ball contact mean the
same on both. The contact law and the integration of the balls are those of
:class:`~torchrl_fluid.sim.core.rigid.RigidBalls` (shared with 3D); here are
the 2D surfaces (tank walls, spoon), the planar friction and the spoon. Its
fields (``s_pose, s_vel, s_cmd, s_shape, s_aabb`` for the spoon, the balls'
``btheta`` beside the shared ball fields, ``diverged``) and ``N, dx, wall_lo,
wall_hi, cfg, _vel_lo, _vel_hi, _pos_lo, _pos_hi`` come from
:class:`~torchrl_fluid.sim.scene2d.scenes.Scenes2D`; the solver sets
``speed_limit``.
"""
import taichi as ti

from ..core.rigid import RigidBalls
from ..core.ti_math import bounded_motion, perp, rotate2, segment_closest


@ti.data_oriented
class RigidBodies2D(RigidBalls):
    """Spoon and ball funcs shared by both 2D solvers' kernels (one scene ``b`` per call)."""

    DIM = 2
    INERTIA = 0.5  # a uniform disc: I = m r^2 / 2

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
        q = segment_closest(pl_, p0, p1)
        best = (pl_ - q).norm_sqr()
        q2 = segment_closest(pl_, p0, pl)
        d2 = (pl_ - q2).norm_sqr()
        if d2 < best:
            best, q = d2, q2
        q3 = segment_closest(pl_, p1, pr)
        d3 = (pl_ - q3).norm_sqr()
        if d3 < best:
            best, q = d3, q3
        dist = ti.sqrt(best)
        nl = ti.Vector([0.0, 1.0])
        if dist > 1e-9:
            nl = (pl_ - q) / dist
        return dist - 0.5 * self.s_shape[b][4], rotate2(nl, c, s)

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
            w = rotate2(q, c, s)
            lo = ti.min(lo, w)
            hi = ti.max(hi, w)
        return lo, hi

    @ti.func
    def _update_spoon_aabb(self, b):
        pose = self.s_pose[b]
        lo, hi = self._spoon_extent(b, pose[2])
        self._set_spoon_aabb(b, pose, lo, hi)

    @ti.func
    def _set_spoon_aabb(self, b, pose, lo, hi):
        """The spoon's box for the cheap inside test: its extent ``lo, hi`` at ``pose``, widened by the
        half thickness and 2.5 cells."""
        margin = 0.5 * self.s_shape[b][4] + 2.5 * self.dx
        self.s_aabb[b] = ti.Vector([pose[0] + lo[0] - margin, pose[0] + hi[0] + margin,
                                    pose[1] + lo[1] - margin, pose[1] + hi[1] + margin])

    @ti.func
    def _spoon_kinematics(self, b, dt):
        pose, vel = bounded_motion(self.s_pose[b], self.s_vel[b], self.s_cmd[b], dt, ti.Vector(self._vel_lo),
                                   ti.Vector(self._vel_hi), ti.Vector(self._pos_lo), ti.Vector(self._pos_hi))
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
        self._set_spoon_aabb(b, pose, lo, hi)  # the angle is bounded_motion's: lo, hi still hold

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
                xo, vo, _, _ = self._out_of_ball(b, k, xo, vo)
        if self._in_spoon_aabb(b, xo):
            phi, nrm = self._spoon_sdf(b, xo)
            if phi < 0.0:
                xo -= phi * nrm
                vn = (vo - self._spoon_point_velocity(b, xo)).dot(nrm)
                if vn < 0.0:
                    vo -= vn * nrm
        return xo, vo

    @ti.func
    def _friction(self, vrel, vn, nrm, jn, kt):
        """Coulomb friction along the contact's one tangent: (impulse, True), |impulse| <= friction * jn."""
        t = perp(nrm)
        vt = vrel.dot(t)
        jt = ti.math.clamp(-vt / kt, -self.cfg.friction * jn, self.cfg.friction * jn)
        return jt * t, True

    @ti.func
    def _surface_contacts(self, b, k, dt):
        """Ball k against the tank's four faces (contact kind 0), then the kinematic spoon (kind 2).

        One surface per pass of a loop, so the contact law is compiled once, not
        once per surface (the kernel's compile time grows faster than its size).
        Each pass reads the ball where the pass before left it.
        """
        r = self.br[b, k]
        for surface in range(5):
            c = self.bx[b, k]
            nrm = ti.Vector([0.0, 0.0])
            vs = ti.Vector([0.0, 0.0])
            pen = 0.0
            kind = 0
            if surface < 4:  # faces: low x, high x, low y, high y
                d = surface // 2
                if surface % 2 == 0:
                    nrm[d] = 1.0
                    pen = self.wall_lo - (c[d] - r)
                else:
                    nrm[d] = -1.0
                    pen = c[d] + r - self.wall_hi
            elif self._in_spoon_aabb(b, c):
                phi, spoon_nrm = self._spoon_sdf(b, c)
                nrm = spoon_nrm
                pen = r - phi
                kind = 2
                if pen > 0.0:
                    vs = self._spoon_point_velocity(b, c - phi * spoon_nrm)
            if pen > 0.0:
                self._static_contact(b, k, nrm, pen, vs, kind)

    @ti.func
    def _turn_ball(self, b, k, dt):
        self.btheta[b, k] = self.btheta[b, k] + dt * self.bomega[b, k]
