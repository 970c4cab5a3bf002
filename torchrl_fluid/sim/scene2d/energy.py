"""The 2D water's energy, and a disturbance whose energy is known: what the energy checks of the solvers read.

A pool that starts hydrostatic sits at its minimum of potential and elastic energy, so after
:func:`kick_water_disc` neither the water's kinetic energy nor its whole mechanical energy above the
pool at rest may exceed the kinetic energy the kick put in; more is energy the solver made, and a
whole far below 0 is potential energy freed by water that lost volume (``benchmarks/energy2d.py``,
``tests/sim/test_volume.py``). Works on any 2D simulator with ``particles()``, ``particle_J()``,
``p_mass``, ``p_vol`` and a writable velocity field ``v`` (both MPM and SPH expose these).
"""
from __future__ import annotations

import torch

from .layout import pool_box


def water_kinetic_energy(sim) -> torch.Tensor:
    """(B,) kinetic energy of each scene's water, 1/2 sum m v^2 over its live particles."""
    _, v, mask = sim.particles()
    return 0.5 * sim.p_mass * ((v ** 2).sum(-1) * mask).sum(-1)


def water_mechanical_energy(sim, gravity: torch.Tensor | float, stiffness: torch.Tensor | float) -> torch.Tensor:
    """(B,) kinetic + gravitational (m g y) + elastic energy of each scene's water.

    The pressure ``k (1 - J)`` stores ``k (1 - J)^2 / 2`` per unit of rest volume. ``gravity`` and
    ``stiffness`` are the scenes' (scalars or (B,) tensors).
    """
    x, _, mask = sim.particles()
    J = sim.particle_J()
    g = torch.as_tensor(gravity, dtype=torch.float32).expand(sim.B)
    k = torch.as_tensor(stiffness, dtype=torch.float32).expand(sim.B)
    potential = sim.p_mass * g * (x[..., 1] * mask).sum(-1)
    elastic = sim.p_vol * 0.5 * k * (((1.0 - J) ** 2) * mask).sum(-1)
    return water_kinetic_energy(sim) + potential + elastic


def kick_water_disc(sim, speed: float, radius: float) -> torch.Tensor:
    """Give every scene's water in a disc of ``radius`` at the tank's centre line, its top at the still-water
    line, the downward velocity ``speed``; returns (B,) the kinetic energy that put in (the water must be at rest)."""
    if radius <= 0 or speed <= 0:
        raise ValueError(f"the kick needs radius > 0 and speed > 0; got radius={radius}, speed={speed}")
    _, _, _, still = pool_box(sim.cfg)
    x, v, mask = sim.particles()
    centre = torch.tensor([0.5, still - radius])
    disc = ((x - centre).norm(dim=-1) < radius) & mask
    v[disc] = torch.tensor([0.0, -speed])
    sim.v.from_torch(v.contiguous())
    return water_kinetic_energy(sim)
