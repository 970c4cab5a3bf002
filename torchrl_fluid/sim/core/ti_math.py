"""Small Taichi funcs that every solver's kernels use: finiteness, planar vector algebra, body motion.

Taichi inlines a func into each kernel that calls it, so keeping these in one
module costs nothing at run time. The funcs that take vectors of either length
(:func:`all_finite`, :func:`spin_velocity`, :func:`moment`) pick the 2D or 3D
formula from the vector's length at compile time.
"""
import taichi as ti


@ti.func
def is_finite(x):
    """True unless the scalar ``x`` is NaN, infinite or beyond 1e30 (a run-away value)."""
    return (x == x) and (ti.abs(x) < 1e30)


@ti.func
def all_finite(x):
    """:func:`is_finite` of a scalar, or of every entry of a vector."""
    if ti.static(x.is_tensor()):
        ok = is_finite(x[0])
        for d in ti.static(range(1, x.n)):
            ok = ok and is_finite(x[d])
        return ok
    else:
        return is_finite(x)


@ti.func
def cross2(a, b):
    """The z component of the cross product of two planar vectors."""
    return a[0] * b[1] - a[1] * b[0]


@ti.func
def perp(a):
    """A planar vector turned by +90 degrees."""
    return ti.Vector([-a[1], a[0]])


@ti.func
def rotate2(v, c, s):
    """A planar vector turned by the angle whose cosine is ``c`` and sine ``s``."""
    return ti.Vector([c * v[0] - s * v[1], s * v[0] + c * v[1]])


@ti.func
def segment_closest(p, a, b):
    """The point of segment ``a``-``b`` nearest to ``p``."""
    ab = b - a
    t = ti.math.clamp((p - a).dot(ab) / ti.max(ab.dot(ab), 1e-12), 0.0, 1.0)
    return a + t * ab


@ti.func
def spin_velocity(omega, arm):
    """Velocity of the point at ``arm`` from a body's centre when the body spins at ``omega``.

    2D: ``omega`` is a scalar rate about z; 3D: the angular-velocity vector.
    """
    if ti.static(arm.n == 2):
        return omega * perp(arm)
    else:
        return omega.cross(arm)


@ti.func
def moment(arm, force):
    """Torque of ``force`` applied at ``arm`` from the centre: a scalar in 2D, a vector in 3D."""
    if ti.static(arm.n == 2):
        return cross2(arm, force)
    else:
        return arm.cross(force)


@ti.func
def bounded_motion(pose, vel, acc, dt, vel_lo, vel_hi, pos_lo, pos_hi):
    """One substep of an actuated body: ``acc`` integrated into ``vel`` within its bounds, then the pose.

    A pose that reaches a bound stops there and keeps only the velocity that
    leads back inside. Returns the new (pose, velocity). The 2D spoon and the
    3D spouts move this way (their commands are accelerations, Tables 9/10).
    """
    v = ti.min(ti.max(vel + dt * acc, vel_lo), vel_hi)
    q = pose + dt * v
    for d in ti.static(range(q.n)):
        if q[d] < pos_lo[d]:
            q[d] = pos_lo[d]
            v[d] = ti.max(v[d], 0.0)
        if q[d] > pos_hi[d]:
            q[d] = pos_hi[d]
            v[d] = ti.min(v[d], 0.0)
    return q, v
