"""Rigid balls, in 2D (discs) and 3D (spheres): fields, impulse contacts, integration (Taichi funcs).

:class:`RigidBalls` is a mixin of every simulator. A control substep moves the
balls in :meth:`RigidBalls._rigid_step`: each ball against the scene's static
or kinematic surfaces (the dimension's ``_surface_contacts`` hook, which calls
:meth:`RigidBalls._static_contact`), then ball against ball, then integration
with the divergence checks. The contact law is the same in both dimensions
(normal impulse with restitution, Coulomb friction that spins the ball,
positional projection); only the friction's tangent, which is a signed scalar
along the one planar tangent in 2D and a vector in 3D, is the dimension's own
(``_friction``).

The host sets ``DIM`` (2 or 3), ``INERTIA`` (moment of inertia over m r^2:
1/2 for a disc, 2/5 for a sphere), ``B``, ``N``, ``_nb`` (ball slots, at
least 1), ``cfg.restitution``, ``cfg.friction``, ``speed_limit``,
``_ball_hi`` (the upper corner ball centres are kept below), a per-scene
``diverged`` field, and provides the funcs ``_surface_contacts(b, k, dt)``,
``_friction(vrel, vn, nrm, jn, kt)`` and ``_turn_ball(b, k, dt)``.
"""
import taichi as ti

from .ti_math import all_finite, moment, spin_velocity


@ti.data_oriented
class RigidBalls:
    """Ball fields and the contact and integration funcs of both dimensions (one scene ``b`` per call)."""

    def _alloc_balls(self, contact_kinds: int) -> None:
        """Per-ball fields; ``bomega`` is a scalar rate in 2D and a vector in 3D, ``bcontact`` one flag per kind."""
        B, Nb, D, f32 = self.B, self._nb, self.DIM, ti.f32
        self.bx = ti.Vector.field(D, f32, shape=(B, Nb))
        self.bv = ti.Vector.field(D, f32, shape=(B, Nb))
        self.bomega = ti.field(f32, shape=(B, Nb)) if D == 2 else ti.Vector.field(3, f32, shape=(B, Nb))
        self.br = ti.field(f32, shape=(B, Nb))
        self.bmass = ti.field(f32, shape=(B, Nb))
        self.bactive = ti.field(ti.i32, shape=(B, Nb))
        self.bimpulse = ti.Vector.field(D, f32, shape=(B, Nb))  # water impulse over the control step
        self.bcontact = ti.field(ti.i32, shape=(B, Nb, contact_kinds))  # contact of each kind this control step

    @ti.func
    def _rigid_step(self, b, dt):
        """One substep of scene ``b``'s balls: surface contacts, ball/ball contacts, integration."""
        for k in range(self.N):
            if self.bactive[b, k] == 1:
                self._surface_contacts(b, k, dt)
        self._ball_pairs(b)
        self._integrate_balls(b, dt)

    @ti.func
    def _static_contact(self, b, k, nrm, pen, vs, kind):
        """Impulse and projection of ball k against a surface moving at ``vs``, penetrating ``pen`` along ``nrm``.

        A ball approaching the surface gets a normal impulse with the
        config's restitution and a Coulomb friction impulse that also spins
        it; it is then moved out along the normal and flagged in contact
        ``kind`` for this control step.
        """
        r = self.br[b, k]
        m = self.bmass[b, k]
        inertia = self.INERTIA * m * r * r
        rc = -r * nrm
        V = self.bv[b, k]
        om = self.bomega[b, k]
        vrel = V + spin_velocity(om, rc) - vs
        vn = vrel.dot(nrm)
        if vn < 0.0:
            jn = -(1.0 + self.cfg.restitution) * vn * m
            kt = 1.0 / m + r * r / inertia
            ft, slips = self._friction(vrel, vn, nrm, jn, kt)
            imp = jn * nrm
            if slips:
                imp += ft
                om += moment(rc, ft) / inertia
            V += imp / m
        self.bv[b, k] = V
        self.bomega[b, k] = om
        self.bx[b, k] = self.bx[b, k] + pen * nrm
        self.bcontact[b, k, kind] = 1

    @ti.func
    def _ball_pairs(self, b):
        """Ball/ball contacts of scene ``b``: impulses with restitution and friction, then projection apart."""
        for k in range(self.N):
            for l in range(k + 1, self.N):
                if self.bactive[b, k] == 1 and self.bactive[b, l] == 1:
                    d = self.bx[b, l] - self.bx[b, k]
                    rk, rl = self.br[b, k], self.br[b, l]
                    dist = d.norm()
                    if dist < rk + rl and dist > 1e-9:
                        nrm = d / dist
                        mk, ml = self.bmass[b, k], self.bmass[b, l]
                        ik, il = self.INERTIA * mk * rk * rk, self.INERTIA * ml * rl * rl
                        ck, cl = rk * nrm, -rl * nrm
                        vrel = ((self.bv[b, l] + spin_velocity(self.bomega[b, l], cl))
                                - (self.bv[b, k] + spin_velocity(self.bomega[b, k], ck)))
                        vn = vrel.dot(nrm)
                        if vn < 0.0:
                            jn = -(1.0 + self.cfg.restitution) * vn / (1.0 / mk + 1.0 / ml)
                            kt = 1.0 / mk + 1.0 / ml + rk * rk / ik + rl * rl / il
                            ft, slips = self._friction(vrel, vn, nrm, jn, kt)
                            imp = jn * nrm
                            if slips:
                                imp += ft
                                self.bomega[b, l] = self.bomega[b, l] + moment(cl, ft) / il
                                self.bomega[b, k] = self.bomega[b, k] - moment(ck, ft) / ik
                            self.bv[b, l] = self.bv[b, l] + imp / ml
                            self.bv[b, k] = self.bv[b, k] - imp / mk
                        pen = rk + rl - dist
                        wk = (1.0 / mk) / (1.0 / mk + 1.0 / ml)
                        self.bx[b, k] = self.bx[b, k] - wk * pen * nrm
                        self.bx[b, l] = self.bx[b, l] + (1.0 - wk) * pen * nrm
                        self.bcontact[b, k, 1] = 1
                        self.bcontact[b, l, 1] = 1

    @ti.func
    def _integrate_balls(self, b, dt):
        """Move scene ``b``'s balls; a non-finite or run-away velocity flags the scene (reason 4)."""
        for k in range(self.N):
            if self.bactive[b, k] == 1:
                V = self.bv[b, k]
                om = self.bomega[b, k]
                if not (all_finite(V) and all_finite(om)):
                    self.diverged[b] = 4
                    self.bv[b, k] = ti.Vector.zero(ti.f32, self.DIM)
                    if ti.static(self.DIM == 2):
                        self.bomega[b, k] = 0.0
                    else:
                        self.bomega[b, k] = ti.Vector.zero(ti.f32, 3)
                elif V.norm_sqr() > self.speed_limit * self.speed_limit:
                    self.diverged[b] = 4
                self.bx[b, k] = ti.min(ti.max(self.bx[b, k] + dt * self.bv[b, k], 0.0), ti.Vector(self._ball_hi))
                self._turn_ball(b, k, dt)

    @ti.func
    def _out_of_ball(self, b, k, x, v):
        """A fluid point (x, v) moved out of ball k if it ended inside: (x, v, vn, nrm).

        The point goes to the ball's surface along ``nrm`` and loses ``vn``,
        its velocity into the ball relative to the ball's centre (the surface
        of a free-slip ball moves with its centre along the normal) when
        ``vn`` is negative; ``vn`` is 0 for a point outside the ball.
        """
        xo = x
        vo = v
        vn = 0.0
        nrm = ti.Vector.unit(self.DIM, 1, ti.f32)
        d = x - self.bx[b, k]
        r = self.br[b, k]
        d2 = d.norm_sqr()
        if d2 < r * r:
            dist = ti.sqrt(d2)
            if dist > 1e-9:
                nrm = d / dist
            xo = self.bx[b, k] + nrm * r
            vn = (v - self.bv[b, k]).dot(nrm)
            if vn < 0.0:
                vo = v - vn * nrm
        return xo, vo, vn, nrm
