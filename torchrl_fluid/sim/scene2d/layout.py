"""Initial layouts of the 2D scenes: the water lattice, floating or resting balls, the spoon.

Pure torch, drawn from a torch Generator, so a seed fixes a layout. The pool
starts in hydrostatic equilibrium (each particle's volume ratio J carries the
pressure of the water above it), so a tank at rest stays at rest from the
first step instead of sloshing while it compresses.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..core.layout import (ball_centres, floating_depth as _floating_depth, hydrostatic_J, outside_balls, pack_kept,
                           resting_height)
from .spoon import spoon_sdf


@dataclass
class InitialLayout:
    particles: torch.Tensor  # (n, P, 2)
    J: torch.Tensor  # (n, P)
    num_particles: torch.Tensor  # (n,)
    balls: torch.Tensor  # (n, max(N, 1), 5): x, y, radius, mass, present
    spoon: torch.Tensor  # (n, 8): pose (3) + shape (5)


def tank_walls(cfg) -> tuple[float, float]:
    """(low, high) coordinate of the tank's faces, the same on both axes.

    Grid nodes ``0..bound-1`` and ``n-bound..n-1`` hold the wall boundary
    condition; a quadratic B-spline reaches 1.5 cells, so water in equilibrium
    fills up to 1.5 cells from the last wall node: the faces lie there.
    """
    dx = 1.0 / cfg.resolution
    return (cfg.boundary_cells - 1.5) * dx, 1.0 - (cfg.boundary_cells - 0.5) * dx


def pool_box(cfg) -> tuple[float, float, float, float]:
    """(x0, x1, y0, y1) of the initial water block, inside the tank walls.

    ``y1`` is the still-water line: the top of the particle lattice's last row (its
    centre plus half a spacing), the whole rows nearest to ``water_depth``, so that
    balls placed at a depth under it sit at that depth in the water actually there.
    """
    lo, hi = tank_walls(cfg)
    h = 1.0 / (cfg.resolution * cfg.particles_per_cell)
    return lo, hi, lo, lo + round(cfg.water_depth / h) * h


def _lattice(cfg) -> torch.Tensor:
    x0, x1, y0, y1 = pool_box(cfg)
    h = 1.0 / (cfg.resolution * cfg.particles_per_cell)
    nx = int(round((x1 - x0) / h))
    ny = int(round((y1 - y0) / h))
    xs = x0 + (torch.arange(nx, dtype=torch.float64) + 0.5) * h
    ys = y0 + (torch.arange(ny, dtype=torch.float64) + 0.5) * h
    gx, gy = torch.meshgrid(xs, ys, indexing="ij")
    return torch.stack([gx.reshape(-1), gy.reshape(-1)], -1).float()


def max_particles(cfg) -> int:
    """Particle slots per scene: the full pool lattice (balls only remove particles); at least 1."""
    return max(int(_lattice(cfg).shape[0]), 1)


def submerged_fraction(depth: torch.Tensor, radius: torch.Tensor) -> torch.Tensor:
    """Area fraction of a disc below a waterline ``depth`` above its lowest point."""
    d = (depth / radius).clamp(0.0, 2.0)
    theta = 2.0 * torch.acos((1.0 - d).clamp(-1.0, 1.0))
    return (theta - torch.sin(theta)) / (2.0 * math.pi)


def floating_depth(ratio: torch.Tensor, radius: torch.Tensor) -> torch.Tensor:
    """Depth of the lowest point below the waterline at which a disc of this density ratio floats."""
    return _floating_depth(submerged_fraction, ratio.clamp(0.0, 1.0), radius)


def _draw_ball_x(n_balls: int, radius: torch.Tensor, x0: float, x1: float, gen, gap: float) -> torch.Tensor:
    """Non-overlapping x positions along the pool (rejection, then an even spread if crowded)."""
    for attempt in range(200):
        cand = x0 + radius[:n_balls] + (x1 - x0 - 2 * radius[:n_balls]) * torch.rand(n_balls, generator=gen)
        order = torch.argsort(cand)
        c, r = cand[order], radius[:n_balls][order]
        if n_balls < 2 or bool(((c[1:] - c[:-1]) > (r[1:] + r[:-1] + gap)).all()):
            return cand
    # crowded: spread evenly
    return torch.linspace(x0 + radius.max(), x1 - radius.max(), n_balls)


def initial_layout(cfg, params, P: int, generator: torch.Generator | None = None) -> InitialLayout:
    """Water particles, ball states and spoon pose for ``params.n`` scenes."""
    n, N = params.n, params.max_balls
    Nb = max(N, 1)
    x0, x1, y0, y1 = pool_box(cfg)
    width = x1 - x0
    lattice = _lattice(cfg)
    radius = params.ball_radius
    ratio = params.density_ratio
    present = torch.arange(N)[None, :] < params.num_balls[:, None]
    # Water level rises by the area the balls displace.
    sub_depth = floating_depth(ratio, radius)
    displaced = torch.where(ratio < 1.0, submerged_fraction(sub_depth, radius), torch.ones_like(ratio)) * math.pi * radius**2
    level = y1 + (displaced * present).sum(-1) / width  # (n,)

    balls = torch.zeros(n, Nb, 5)
    if N:
        def draw(s, k):  # along the pool, each floating or resting on the floor
            x = _draw_ball_x(k, radius[s], x0 + 0.01, x1 - 0.01, generator, gap=0.01)
            return torch.stack([x, resting_height(y0, level[s], sub_depth[s, :k], radius[s, :k], ratio[s, :k])], -1)

        pos = ball_centres(params, 2, draw)
        lo = x0 + radius
        hi = x1 - radius
        if present.any():
            px, py = pos[..., 0][present], pos[..., 1][present]
            if ((px < lo[present] - 1e-6) | (px > hi[present] + 1e-6) | (py < y0 + radius[present] - 1e-6) | (py > 1.0 - y0 - radius[present] + 1e-6)).any():
                raise ValueError(
                    f"ball_position must keep every ball inside the tank walls [{x0:.4f}, {x1:.4f}] x [{y0:.4f}, {1 - y0:.4f}]"
                )
        balls[:, :N, 0:2] = pos
        balls[:, :N, 2] = radius
        balls[:, :N, 3] = ratio * math.pi * radius**2  # water density 1
        balls[:, :N, 4] = present.float()
        balls[:, :N, :4] *= present[..., None]
        balls[:, :N, 2] = torch.where(present, radius, torch.full_like(radius, 0.01))
        balls[:, :N, 3] = torch.where(present, balls[:, :N, 3], torch.ones_like(radius))

    if params.spoon_pose is not None:
        pose = params.spoon_pose.clone()
    else:
        pose = torch.zeros(n, 3)
        pose[:, 0] = 0.5
        pose[:, 1] = level + 0.12
    plo = torch.tensor(cfg.spoon_position_bounds[0])
    phi = torch.tensor(cfg.spoon_position_bounds[1])
    if ((pose < plo) | (pose > phi)).any():
        raise ValueError(f"spoon_pose must lie within spoon_position_bounds {cfg.spoon_position_bounds}; got {pose.tolist()}")
    spoon = torch.cat([pose, params.spoon_shape], -1)

    # Water: the lattice minus what lies inside a ball or the spoon.
    pts = lattice[None].expand(n, -1, -1)
    keep = torch.ones(n, lattice.shape[0], dtype=torch.bool)
    if N:
        keep &= outside_balls(pts, balls[:, :N, :2], radius, present, 0.25 / (cfg.resolution * cfg.particles_per_cell))
    keep &= spoon_sdf(pts, pose, params.spoon_shape) > 0.0
    packed, counts = pack_kept(pts, keep)
    # Hydrostatic start: pressure E (1 - J) = rho g (level - y).
    J = hydrostatic_J(packed[..., 1], level, params.gravity, params.stiffness, counts)
    if lattice.shape[0] < P:  # an empty tank still has one (unused) slot
        pad = P - lattice.shape[0]
        packed = torch.cat([packed, torch.full((n, pad, 2), 0.5)], 1)
        J = torch.cat([J, torch.ones(n, pad)], 1)
    if packed.shape[1] != P:
        raise RuntimeError("particle lattice size changed; config and simulator disagree")
    return InitialLayout(particles=packed, J=J, num_particles=counts, balls=balls, spoon=spoon)
