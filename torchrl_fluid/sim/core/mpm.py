"""What the 2D and 3D MLS-MPM solvers share: the layout choice, the water's volume update, the phases.

:class:`MPMLayouts` is a mixin of :class:`~torchrl_fluid.sim.mpm2d.MPMSimulator2D`
and :class:`~torchrl_fluid.sim.mpm3d.MPMSimulator3D`. Both run one control step
as the same phases (begin, [emit,] clear, P2G, grid, bodies, G2P, end) in one of
two memory layouts:

* ``"owned"`` (CPU): one kernel launch per call, each scene owned by one
  thread (``_step_owned``, written per solver: its grid loops differ);
* ``"atomic"`` (GPU): one launch per phase, parallel over (scene, particle)
  and (scene, node) with atomic scatter. The phases that do not touch the
  grid's dimensions are defined here (``_k_begin`` is every simulator's, in
  :class:`.batching.BatchedScenes`); a solver adds ``_k_clear``, ``_k_grid``,
  ``_k_bodies`` and ``_step_atomic``.

The host class provides the funcs ``_p2g(b, p, dt, owned)`` and ``_g2p(b, p, dt, owned)``
and the fields ``active, diverged, time, n_part, J``.
"""
import taichi as ti

SCENE_STRIDE = 512  # loop iterations per scene in an owned kernel: Taichi's CPU blocks give each scene a thread


def resolve_layout(layout: str, runtime) -> str:
    """``"owned"`` or ``"atomic"``: ``"auto"`` is owned on CPU (float atomics are slow there), atomic elsewhere."""
    if layout == "auto":
        return "owned" if runtime.is_cpu else "atomic"
    return layout


@ti.data_oriented
class MPMLayouts:
    """The atomic layout's dimension-free phases, the water's J update and the layout switch."""

    @ti.func
    def _next_J(self, b, p, dt, new_C):
        """Particle ``p``'s volume ratio after a substep of velocity gradient ``new_C``.

        Water holds no tension, so J > 1 would only store a stretch that never
        acts: capping it at 1 lets separated water rejoin at zero pressure (free-
        surface behaviour). A J at or below 0.05 (20x compression) flags the
        scene as diverged (reason 3) and is held there.
        """
        Jn = ti.min(self.J[b, p] * (1.0 + dt * new_C.trace()), 1.0)
        if not (Jn > 0.05):
            self.diverged[b] = 3
            Jn = ti.max(Jn, 0.05)
        return Jn

    def _advance(self, n_steps: int) -> None:
        if self.layout == "owned":
            self._step_owned(n_steps, self.n_substeps, self.dt)
        else:
            self._step_atomic(n_steps, self.n_substeps, self.dt)

    # -------------------------------------------- atomic layout (GPU): per-phase launches
    @ti.kernel
    def _k_p2g(self, dt: ti.f32):
        for b, p in ti.ndrange(self.B, self.P):
            if self.active[b] == 1 and p < self.n_part[b]:
                self._p2g(b, p, dt, False)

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
