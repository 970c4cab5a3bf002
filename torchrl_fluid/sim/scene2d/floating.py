"""Where balls float: each ball's submerged fraction from a 2D simulator's state, and Archimedes' check of it.

A disc of density ratio ``s`` (ball over water) floating at rest on still water
has the fraction ``s`` of its area below the water level (Archimedes), so the
measured fraction against ``s`` is the error of a solver's buoyancy. The level
is read far from the ball, where the surface is undisturbed: it is what sets the
hydrostatic pressure around the ball. Both 2D solvers (MPM and SPH) share this
measurement, so their errors compare on one scale.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from .energy import water_kinetic_energy
from .layout import pool_box, submerged_fraction, tank_walls
from .params import DEFAULT_BALL_RADIUS, SceneParams2D

# Where the protocol parks the spoon: high in a corner, out of the water and away from the ball.
PARKED_SPOON = (0.15, 0.85, 0.0)
# Where a ball starts: its centre's height above the still-water line, as (tank units, ball radii).
# On the line ("surface", half submerged), dropped from 0.1 above it ("above": it plunges, as a ball
# falling off the spoon does) or released two radii below it ("below": it rises through the surface).
# A right solver ends all three alike.
STARTS = {"surface": (0.0, 0.0), "above": (0.1, 0.0), "below": (0.0, -2.0)}


def water_level(sim, scene: int, away_from: float, clearance: float = 0.15, bins: int = 24) -> float:
    """Height of the free surface of ``scene``, read at least ``clearance`` from x = ``away_from``.

    The median of the highest water particle of ``bins`` columns across the tank,
    plus half a particle spacing (a particle stands for the water up to half a
    spacing above its centre).
    """
    x, _, mask = sim.particles()
    return _level(x[scene][mask[scene]], sim.cfg, away_from, clearance, bins)


def _level(x: torch.Tensor, cfg, away_from: float, clearance: float, bins: int = 24) -> float:
    """:func:`water_level` from one scene's live particle positions ``x`` (P, 2)."""
    lo, hi = tank_walls(cfg)
    edges = torch.linspace(lo + 0.01, hi - 0.01, bins + 1)
    column = torch.bucketize(x[:, 0].contiguous(), edges) - 1
    tops = torch.full((bins,), float("-inf")).scatter_reduce(
        0, column.clamp(0, bins - 1), x[:, 1], reduce="amax", include_self=True)
    centres = 0.5 * (edges[:-1] + edges[1:])
    far = ((centres - away_from).abs() > clearance) & torch.isfinite(tops)
    if not bool(far.any()):
        raise ValueError(f"no water column lies {clearance} away from x = {away_from}; lower the clearance")
    spacing = 1.0 / (cfg.resolution * cfg.particles_per_cell)
    return tops[far].median().item() + 0.5 * spacing


def submerged_fractions(sim, clearance: float = 0.15) -> torch.Tensor:
    """(B, max_balls) area fraction of each ball below its scene's water level; NaN for empty ball slots.

    Meant for scenes of one floating ball each (with several, the level is read
    away from the first).
    """
    st = sim.state(grid=False)
    x, _, mask = sim.particles()
    centre, radius, present = st.balls[..., :2], st.ball_radius, st.ball_mask
    out = torch.full(radius.shape, float("nan"))
    for b in range(radius.shape[0]):
        if not bool(present[b].any()):
            continue
        first = int(present[b].nonzero()[0])
        level = _level(x[b][mask[b]], sim.cfg, centre[b, first, 0].item(), clearance)
        depth = level - (centre[b, :, 1] - radius[b])
        out[b] = torch.where(present[b], submerged_fraction(depth, radius[b]), out[b])
    return out


@dataclass
class FloatingEquilibrium:
    """What :func:`floating_equilibrium` measured, one entry per density ratio."""

    ratios: torch.Tensor  # (R,) ball/water density of each scene's ball
    fractions: torch.Tensor  # (R,) mean submerged fraction over the measured steps
    spread: torch.Tensor  # (R,) the fraction's standard deviation over them (has the ball settled?)
    energy_steps: tuple[int, ...] = ()  # the control steps the water's kinetic energy was read after
    energy: torch.Tensor | None = None  # (len(energy_steps), R) the water's kinetic energy, 1/2 sum m v^2

    @property
    def errors(self) -> torch.Tensor:
        """(R,) measured fraction minus Archimedes' (the density ratio): > 0 sits too deep."""
        return self.fractions - self.ratios

    @property
    def max_abs_error(self) -> float:
        return self.errors.abs().max().item()


def floating_equilibrium(sim, ratios, radius: float = DEFAULT_BALL_RADIUS, steps: int = 150, measure: int = 60,
                         every: int = 3, gravity: float = 30.0, stiffness: float = 800.0,
                         start: str = "surface", energy_every: int = 50) -> FloatingEquilibrium:
    """Release one ball per scene at rest and measure where it floats.

    Scene ``i`` holds a ball of density ratio ``ratios[i]`` (all below 1, so all
    float) at the tank's centre, starting as :data:`STARTS` says; the spoon is
    parked out of the water; zero commands for ``steps`` control steps; the
    submerged fraction is averaged over the last ``measure`` steps, read every
    ``every``. The water's kinetic energy is read every ``energy_every`` steps
    (0: never): a tank that keeps sloshing, or whose energy grows, has no
    equilibrium to read. ``sim`` needs ``batch_size == len(ratios)`` and
    ``max_balls >= 1``; it is reset.
    """
    ratios = torch.as_tensor(ratios, dtype=torch.float32).flatten()
    n = ratios.numel()
    if sim.B != n:
        raise ValueError(f"the simulator has {sim.B} scenes; floating_equilibrium needs one per ratio ({n})")
    if not bool(((ratios > 0) & (ratios < 1)).all()):
        raise ValueError(f"ratios must lie in (0, 1) so that every ball floats; got {ratios.tolist()}")
    if start not in STARTS:
        raise ValueError(f"start must be one of {tuple(STARTS)}; got {start!r}")
    if not 0 < measure <= steps or every < 1 or energy_every < 0:
        raise ValueError(f"need 0 < measure <= steps, every >= 1 and energy_every >= 0; got steps={steps}, "
                         f"measure={measure}, every={every}, energy_every={energy_every}")
    params = SceneParams2D.default(n, max_balls=sim.N, num_balls=1, ball_radius=radius, gravity=gravity,
                                   stiffness=stiffness)
    params.density_ratio[:, 0] = ratios
    _, _, _, still = pool_box(sim.cfg)
    position = torch.zeros(n, sim.N, 2)
    above, radii = STARTS[start]
    position[:, 0] = torch.tensor([0.5, still + above + radii * radius])
    params.ball_position = position
    params.spoon_pose = torch.tensor([PARKED_SPOON] * n)
    sim.reset(params)
    fractions, energy, energy_steps = [], [], []
    for t in range(steps):
        sim.step(torch.zeros(n, 3))
        if t >= steps - measure and (steps - 1 - t) % every == 0:
            fractions.append(submerged_fractions(sim)[:, 0])
        if energy_every and (t + 1) % energy_every == 0:
            energy.append(water_kinetic_energy(sim))
            energy_steps.append(t + 1)
    fr = torch.stack(fractions)
    return FloatingEquilibrium(ratios=ratios, fractions=fr.mean(0), spread=fr.std(0, correction=0),
                               energy_steps=tuple(energy_steps), energy=torch.stack(energy) if energy else None)
