"""The rigid spheres of the 3D scenes: their surfaces (box, cuboid, strainer, keys) and spin (Taichi funcs).

:class:`Balls3D` is a mixin of :class:`~torchrl_fluid.sim.mpm3d.simulator.MPMSimulator3D`.
The contact law, ball/ball contacts and the integration with its divergence
checks are :class:`~torchrl_fluid.sim.core.rigid.RigidBalls`' (shared with
2D); here are the 3D surfaces a ball meets each substep (the box's six faces,
the faces of an enabled cuboid it is inside, the strainer, the note keys, which
count each new hit and its time), the friction in the contact plane and the
quaternion that integrates a ball's spin.
"""
import taichi as ti
import torch

from ..core.rigid import RigidBalls
from .state import CONTACT_KINDS_3D

CONTACT_KINDS = len(CONTACT_KINDS_3D)  # wall, ball, cuboid, strainer, key: SimState3D.contacts' columns


@ti.data_oriented
class Balls3D(RigidBalls):
    """Sphere fields and funcs of the 3D scenes (one scene ``b`` per call)."""

    DIM = 3
    INERTIA = 0.4  # a uniform sphere: I = 2 m r^2 / 5

    def _alloc_spheres(self) -> None:
        """Ball fields (core.rigid.RigidBalls), orientations, the keys and their hit records, the cuboids."""
        B, Nb, Kb, f32 = self.B, self._nb, self._kb, ti.f32
        self._alloc_balls(contact_kinds=CONTACT_KINDS)
        self.bq = ti.Vector.field(4, f32, shape=(B, Nb))  # orientation quaternion (w, x, y, z)
        self.bkey = ti.field(ti.i32, shape=(B, Nb))  # key touched in the last substep, -1 none
        self.key_box = ti.Vector.field(6, f32, shape=Kb)
        self.key_hits = ti.field(ti.i32, shape=(B, Kb, Nb))
        self.key_time = ti.field(f32, shape=(B, Kb, Nb))
        self.cuboid = ti.Vector.field(6, f32, shape=B)
        self.cuboid_on = ti.field(ti.i32, shape=B)

    def _init_keys(self) -> None:
        """The keys' boxes (far outside the domain when there are none)."""
        boxes = torch.tensor(self.cfg.key_boxes, dtype=torch.float32) if self.K else torch.full((1, 6), -10.0)
        self.key_box.from_torch(boxes.contiguous())

    @ti.func
    def _begin_control_step(self, b):
        """Clear scene ``b``'s water impulses, contact flags and key hits: they add up over one control step."""
        for k in range(self._nb):
            self.bimpulse[b, k] = ti.Vector([0.0, 0.0, 0.0])
            for c in ti.static(range(CONTACT_KINDS)):
                self.bcontact[b, k, c] = 0
            for kk in range(self._kb):
                self.key_hits[b, kk, k] = 0
                self.key_time[b, kk, k] = 0.0

    # ---------------------------------------------------------------- contacts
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
    def _surface_contacts(self, b, k, dt):
        """Ball k against the box, the cuboid, the strainer (surfaces 0..12), then the keys (recording new key hits).

        Surfaces and keys share one loop, so the contact law is inlined (and compiled) once.
        """
        r = self.br[b, k]
        still = ti.Vector([0.0, 0.0, 0.0])
        touching = -1
        for f in range(13 + self.K):
            pen, nrm, kind = 0.0, ti.Vector([0.0, 1.0, 0.0]), 0
            contact = False
            if f < 13:
                pen, nrm, kind = self._surface(b, k, f)
                contact = pen > 0.0
            else:
                if ti.static(self.K > 0):
                    pen, nrm, contact, touching = self._key_contact(b, k, f - 13, dt, touching)
                    kind = 4
            if contact:
                self._static_contact(b, k, nrm, pen, still, kind)
        if ti.static(self.K > 0):
            self.bkey[b, k] = touching

    @ti.func
    def _key_contact(self, b, k, kk, dt, touching):
        """Ball k against key kk: (penetration, normal, in contact, the key touched so far); a new hit is counted.

        A ball in contact, or still within a quarter cell of the key it touched, keeps touching it: one hit per
        contact, not one per substep of a resting contact.
        """
        bx = self.key_box[kk]
        c = self.bx[b, k]
        r = self.br[b, k]
        lo = ti.Vector([bx[0], bx[1], bx[2]])
        hi = ti.Vector([bx[3], bx[4], bx[5]])
        q = ti.min(ti.max(c, lo), hi)
        d = c - q
        dist = d.norm()
        touched = touching
        if dist < r or (self.bkey[b, k] == kk and dist < r + 0.25 * self.dx):
            touched = kk
        nrm = ti.Vector([0.0, -1.0, 0.0])
        pen = 0.0
        contact = dist < r
        if contact:
            pen = c[1] - lo[1] + r
            if dist > 1e-9:
                nrm = d / dist
                pen = r - dist
            if self.bkey[b, k] != kk:  # a new hit (not a resting contact)
                if self.key_hits[b, kk, k] == 0:
                    self.key_time[b, kk, k] = ti.cast(self.time[b], ti.f32) + dt
                self.key_hits[b, kk, k] += 1
                self.bkey[b, k] = kk
        return pen, nrm, contact, touched

    @ti.func
    def _friction(self, vrel, vn, nrm, jn, kt):
        """Coulomb friction against the sliding velocity in the contact plane: (impulse, slides).

        No impulse (and ``slides`` False) when the contact does not slide.
        """
        vt = vrel - vn * nrm
        vtn = vt.norm()
        ft = ti.Vector.zero(ti.f32, 3)
        slides = False
        if vtn > 1e-9:
            t = vt / vtn
            jt = ti.min(vtn / kt, self.cfg.friction * jn)
            ft = -jt * t
            slides = True
        return ft, slides

    @ti.func
    def _turn_ball(self, b, k, dt):
        """Integrate the orientation: dq/dt = 0.5 (0, omega) * q, renormalised."""
        q = self.bq[b, k]
        om = self.bomega[b, k]
        qv = ti.Vector([q[1], q[2], q[3]])
        dw = -om.dot(qv)
        dv = q[0] * om + om.cross(qv)
        qn = q + 0.5 * dt * ti.Vector([dw, dv[0], dv[1], dv[2]])
        self.bq[b, k] = qn / ti.max(qn.norm(), 1e-12)

    # ------------------------------------------------------------------ reset
    @ti.func
    def _reset_balls(self, b, q, balls: ti.template(), bvel: ti.template(), scal: ti.template()):
        """Scene ``b``'s balls and cuboid from row ``q`` of a reset's arrays, unturned, with no contact or hit."""
        self.cuboid[b] = ti.Vector([scal[q, 3], scal[q, 4], scal[q, 5], scal[q, 6], scal[q, 7], scal[q, 8]])
        self.cuboid_on[b] = ti.cast(scal[q, 9], ti.i32)
        for k in range(self._nb):
            self.bx[b, k] = ti.Vector([balls[q, k, 0], balls[q, k, 1], balls[q, k, 2]])
            self.br[b, k] = balls[q, k, 3]
            self.bmass[b, k] = balls[q, k, 4]
            self.bactive[b, k] = ti.cast(balls[q, k, 5], ti.i32)
            self.bv[b, k] = ti.Vector([bvel[q, k, 0], bvel[q, k, 1], bvel[q, k, 2]])
            self.bq[b, k] = ti.Vector([1.0, 0.0, 0.0, 0.0])
            self.bomega[b, k] = ti.Vector.zero(ti.f32, 3)
            self.bimpulse[b, k] = ti.Vector.zero(ti.f32, 3)
            self.bkey[b, k] = -1
            for c in ti.static(range(CONTACT_KINDS)):
                self.bcontact[b, k, c] = 0
            for kk in range(self._kb):
                self.key_hits[b, kk, k] = 0
                self.key_time[b, kk, k] = 0.0
