"""The water spouts of the 3D scenes and the recycling of drained water (Taichi funcs and their commands).

:class:`Spouts3D` is a mixin of :class:`~torchrl_fluid.sim.mpm3d.simulator.MPMSimulator3D`.
A spout is a kinematic emitter whose q = (x_X, x_Z, w_XY) moves in the
horizontal X-Z plane at the nozzle height and turns in the vertical X-Y plane
(w = pi/2 points up), driven by clipped accelerations (the paper's section 4).
Its out-flux f in [0, 1] sets the cross-section of the emitted column (area
f * pi * nozzle_radius^2) and the scene's jet speed its speed, so the volume
flux is f * A * jet_speed exactly: each substep a spout emits whole layers of
a fixed lattice of the nozzle's disc. Water that drains through the floor
frees its particle slot (see :mod:`.fluid`); after each control step the live
particles are packed to the front, so the slots go back to the spouts and the
particle count stays below ``max_particles`` however long an episode runs. A
spout that finds no free slot waits (its column thins) until water drains.
"""
import math

import taichi as ti
import torch

from ..core.commands import checked_command
from ..core.ti_math import bounded_motion


@ti.data_oriented
class Spouts3D:
    """Spout fields, emission, kinematics, commands and the compaction of drained slots."""

    def _init_spouts(self) -> None:
        """The nozzles' height, area, bounds and emission lattice, from the config."""
        cfg = self.cfg
        self.spout_y = cfg.nozzle_height
        self.nozzle_area = math.pi * cfg.nozzle_radius**2
        self._vel_lo = [float(v) for v in cfg.spout_velocity_bounds[0]]
        self._vel_hi = [float(v) for v in cfg.spout_velocity_bounds[1]]
        self._pos_lo = [float(v) for v in cfg.position_bounds[0]]
        self._pos_hi = [float(v) for v in cfg.position_bounds[1]]
        self._lattice = self._nozzle_lattice()
        self.L = self._lattice.shape[0]

    def _nozzle_lattice(self) -> torch.Tensor:
        """(L, 3) lattice offsets (i, j, radius^2) in units of h inside the full nozzle, nearest first."""
        R = self.cfg.nozzle_radius / self.h
        k = int(math.ceil(R)) + 1
        ij = torch.stack(torch.meshgrid(torch.arange(-k, k + 1), torch.arange(-k, k + 1), indexing="ij"), -1).reshape(-1, 2).float()
        r2 = (ij**2).sum(-1)
        keep = r2 <= R * R + 1e-6
        ij, r2 = ij[keep], r2[keep]
        order = torch.argsort(r2 + 1e-3 * torch.arange(r2.numel()), stable=True)
        return torch.cat([ij[order], r2[order, None]], -1)

    def _alloc_spouts(self) -> None:
        """Per-spout pose, velocity, command, flux and emission carry; per-scene jet speed and counts."""
        B, Sb, f32 = self.B, self._sb, ti.f32
        self.jet_speed = ti.field(f32, shape=B)
        self.emitted = ti.field(ti.i32, shape=B)
        self.recycled = ti.field(ti.i32, shape=B)
        self.sp_q = ti.Vector.field(3, f32, shape=(B, Sb))
        self.sp_v = ti.Vector.field(3, f32, shape=(B, Sb))
        self.sp_cmd = ti.Vector.field(3, f32, shape=(B, Sb))
        self.sp_flux = ti.field(f32, shape=(B, Sb))
        self.sp_acc = ti.field(f32, shape=(B, Sb))  # column length emitted but not yet a whole layer
        self.lat = ti.Vector.field(3, f32, shape=self.L)

    def _init_nozzle(self) -> None:
        self.lat.from_torch(self._lattice.contiguous())

    # ------------------------------------------------------------------ funcs
    @ti.func
    def _spout_frame(self, b, s):
        """Nozzle position, jet direction and the in-plane axis across the jet of spout ``s``."""
        q = self.sp_q[b, s]
        c, sn = ti.cos(q[2]), ti.sin(q[2])
        nozzle = ti.Vector([q[0], self.spout_y, q[1]])
        d = ti.Vector([c, sn, 0.0])
        e1 = ti.Vector([-sn, c, 0.0])
        return nozzle, d, e1

    @ti.func
    def _emit(self, b, dt, owned: ti.template()):
        """Each spout emits whole lattice layers of its column at its volume flux f * A * jet_speed."""
        jet = self.jet_speed[b]
        e2 = ti.Vector([0.0, 0.0, 1.0])
        R2 = (self.cfg.nozzle_radius / self.h) ** 2
        for s in range(self.S):
            f = ti.min(ti.max(self.sp_flux[b, s], 0.0), 1.0)
            if f > 0.0:
                r2 = f * R2
                npts = 1
                for l in range(self.L):
                    if self.lat[l][2] <= r2 + 1e-6:
                        npts = l + 1
                spacing = npts * self.p_vol / (f * self.nozzle_area)  # layer spacing for the exact flux
                acc = self.sp_acc[b, s] + jet * dt
                nozzle, d, e1 = self._spout_frame(b, s)
                while acc >= spacing and self.n_part[b] + npts <= self.P:
                    acc -= spacing
                    base = nozzle + acc * d
                    n0 = self.n_part[b]
                    for l in range(npts):
                        o = self.lat[l]
                        p = n0 + l
                        pos = base + (o[0] * self.h) * e1 + (o[1] * self.h) * e2
                        self.x[b, p] = pos
                        self.v[b, p] = jet * d
                        self.C[b, p] = ti.Matrix.zero(ti.f32, 3, 3)
                        self.J[b, p] = 1.0
                        self.alive[b, p] = 1
                        if ti.static(owned):
                            self._grow_pbox(b, pos)
                            self._mark_blocks(b, pos, self.bpar[b])
                    self.n_part[b] = n0 + npts
                    self.emitted[b] += npts
                self.sp_acc[b, s] = ti.min(acc, spacing)
            else:
                self.sp_acc[b, s] = 0.0

    @ti.func
    def _spout_kinematics(self, b, dt):
        vlo = ti.Vector(self._vel_lo)
        vhi = ti.Vector(self._vel_hi)
        plo = ti.Vector(self._pos_lo)
        phi = ti.Vector(self._pos_hi)
        for s in range(self.S):
            pose, vel = bounded_motion(self.sp_q[b, s], self.sp_v[b, s], self.sp_cmd[b, s], dt, vlo, vhi, plo, phi)
            self.sp_q[b, s] = pose
            self.sp_v[b, s] = vel

    @ti.func
    def _compact(self, b):
        """Move live particles to the front; drained slots become free for the spouts."""
        n = self.n_part[b]
        p = 0
        while p < n:
            if self.alive[b, p] == 0:
                n -= 1
                if p < n:
                    self.x[b, p] = self.x[b, n]
                    self.v[b, p] = self.v[b, n]
                    self.C[b, p] = self.C[b, n]
                    self.J[b, p] = self.J[b, n]
                    self.alive[b, p] = self.alive[b, n]
                self.alive[b, n] = 0
            else:
                p += 1
        self.n_part[b] = n

    @ti.func
    def _end_control_step(self, b):
        """After a control step's substeps (owned layout): recycle the drained slots."""
        if self.active[b] == 1:
            self._compact(b)

    # -------------------------------------------- atomic layout (GPU): per-phase launches
    @ti.kernel
    def _k_emit(self, dt: ti.f32):
        for b in range(self.B):
            if self.active[b] == 1:
                self._emit(b, dt, False)

    @ti.kernel
    def _k_compact(self):
        for b in range(self.B):
            if self.active[b] == 1:
                self._compact(b)

    def _atomic_sources(self, dt: float) -> None:
        """The spouts emit before each substep's P2G."""
        self._k_emit(dt)

    def _atomic_control_step_end(self) -> None:
        """The drained slots are recycled after each control step."""
        self._k_compact()

    # ------------------------------------------------------------------ reset
    @ti.func
    def _reset_spouts(self, b, q, spouts: ti.template(), scal: ti.template()):
        """Scene ``b``'s spouts at the poses of row ``q``, at rest with zero flux; its jet speed and counts."""
        self.jet_speed[b] = scal[q, 2]
        self.emitted[b] = 0
        self.recycled[b] = 0
        for s in range(self._sb):
            self.sp_q[b, s] = ti.Vector([spouts[q, s, 0], spouts[q, s, 1], spouts[q, s, 2]])
            self.sp_v[b, s] = ti.Vector.zero(ti.f32, 3)
            self.sp_cmd[b, s] = ti.Vector.zero(ti.f32, 3)
            self.sp_flux[b, s] = 0.0
            self.sp_acc[b, s] = 0.0

    # ---------------------------------------------------------------- command
    def _check_command(self, command) -> tuple[torch.Tensor, torch.Tensor]:
        command = checked_command(command, (self.B, self.S, 4), "command", "(scenes, spouts, [a_X, a_Z, a_w, flux])")
        lo = torch.tensor(self.cfg.spout_acceleration_bounds[0])
        hi = torch.tensor(self.cfg.spout_acceleration_bounds[1])
        acc = torch.maximum(torch.minimum(command[..., :3], hi), lo)
        flux = command[..., 3].clamp(0.0, 1.0)
        return acc, flux

    def _write_command(self, command: tuple[torch.Tensor, torch.Tensor]) -> None:
        acc, flux = command
        if self.S:
            self.sp_cmd.from_torch(acc.contiguous())
            self.sp_flux.from_torch(flux.contiguous())

    def _spout_state(self) -> dict:
        """The :class:`SimState3D` entries of the spouts (the paper's q, their world frames) and the counts."""
        S = self.S
        q = self.sp_q.to_torch()[:, :S]
        return dict(
            spouts=torch.cat([q, self.sp_v.to_torch()[:, :S], self.sp_flux.to_torch()[:, :S, None]], -1),
            spout_position=torch.stack([q[..., 0], torch.full_like(q[..., 0], self.spout_y), q[..., 1]], -1),
            spout_direction=torch.stack([torch.cos(q[..., 2]), torch.sin(q[..., 2]), torch.zeros_like(q[..., 2])], -1),
            emitted=self.emitted.to_torch().long(),
            recycled=self.recycled.to_torch().long(),
        )
