"""Initial layouts of the 3D scenes: water lattice, balls and spout poses (pure torch).

A pool starts in hydrostatic equilibrium (each particle's J carries the
pressure of the water above it) so a tank at rest stays at rest. Balls float at
their Archimedes depth on a pool, rest on its floor when denser than water, or
hang in the air (in the cuboid when one is enabled) when there is no pool.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..core.layout import ball_centres, floating_depth, hydrostatic_J, outside_balls, pack_kept, resting_height


@dataclass
class InitialLayout3D:
    particles: torch.Tensor  # (n, P, 3)
    J: torch.Tensor  # (n, P)
    num_particles: torch.Tensor  # (n,)
    balls: torch.Tensor  # (n, max(N, 1), 8): x, y, z, radius, mass, present, (spare), (spare)
    ball_velocity: torch.Tensor  # (n, max(N, 1), 3)
    spouts: torch.Tensor  # (n, max(S, 1), 3)


def _axis(a: float, b: float, h: float) -> torch.Tensor:
    k = max(int(round((b - a) / h)), 0)
    return a + (torch.arange(k, dtype=torch.float64) + 0.5) * h


def _block(lo, hi, h) -> torch.Tensor:
    xs, ys, zs = (_axis(lo[d], hi[d], h) for d in range(3))
    g = torch.meshgrid(xs, ys, zs, indexing="ij")
    return torch.stack([c.reshape(-1) for c in g], -1).float()


def water_lattice(cfg) -> torch.Tensor:
    """(M, 3) initial water particles before balls cut into them: the pool, then the water box."""
    h = cfg.dx / cfg.particles_per_cell
    lo, hi = cfg.walls()
    parts = []
    if cfg.pool_depth > 0:
        parts.append(_block(lo, (hi[0], lo[1] + cfg.pool_depth, hi[2]), h))
    if cfg.water_box is not None:
        box = _block(cfg.water_box[0], cfg.water_box[1], h)
        if cfg.pool_depth > 0:
            box = box[box[:, 1] > lo[1] + cfg.pool_depth]
        parts.append(box)
    return torch.cat(parts, 0) if parts else torch.zeros(0, 3)


def jet_particle_budget(cfg) -> int:
    """Particle slots for the spouts: ``jet_budget_seconds`` of full flux at ``max_jet_speed``."""
    h = cfg.dx / cfg.particles_per_cell
    vol = cfg.num_spouts * math.pi * cfg.nozzle_radius**2 * cfg.max_jet_speed * cfg.jet_budget_seconds
    return int(math.ceil(vol / h**3))


def max_particles(cfg) -> int:
    """Particle slots per scene (at least 1)."""
    if cfg.max_particles is not None:
        return cfg.max_particles
    return max(int(water_lattice(cfg).shape[0]) + jet_particle_budget(cfg), 1)


def cap_volume(depth: torch.Tensor, radius: torch.Tensor) -> torch.Tensor:
    """Volume of a sphere's cap of height ``depth`` (0 .. 2r)."""
    h = depth.clamp(min=torch.zeros_like(radius), max=2 * radius)
    return math.pi * h**2 * (3 * radius - h) / 3.0


def floating_depth_3d(ratio: torch.Tensor, radius: torch.Tensor) -> torch.Tensor:
    """Depth of a sphere's lowest point under the waterline at which it floats (Archimedes)."""
    return floating_depth(cap_volume, ratio.clamp(0.0, 1.0) * (4.0 / 3.0) * math.pi * radius**3, radius)


def _spread(k: int, radius: torch.Tensor, lo, hi, gen, dims=(0, 2)) -> torch.Tensor:
    """Non-overlapping (k, len(dims)) positions in the box lo..hi (rejection, then a row)."""
    rmax = float(radius[:k].max()) if k else 0.0
    lo_t = torch.tensor([lo[d] for d in dims]) + rmax
    hi_t = torch.tensor([hi[d] for d in dims]) - rmax
    span = (hi_t - lo_t).clamp_min(0.0)
    for _ in range(200):
        cand = lo_t + span * torch.rand(k, len(dims), generator=gen)
        d = (cand[:, None] - cand[None]).norm(dim=-1) + 1e9 * torch.eye(k)
        if k < 2 or bool((d > (radius[:k, None] + radius[None, :k] + 0.01)).all()):
            return cand
    t = torch.linspace(0, 1, k + 2)[1:-1, None]
    return lo_t + span * t


def initial_layout_3d(cfg, params, P: int, generator: torch.Generator | None = None) -> InitialLayout3D:
    """Water particles, ball states and spout poses for ``params.n`` scenes."""
    n, N, S = params.n, params.max_balls, cfg.num_spouts
    Nb, Sb = max(N, 1), max(S, 1)
    lo, hi = cfg.walls()
    lattice = water_lattice(cfg)
    radius, ratio = params.ball_radius, params.density_ratio
    present = torch.arange(N)[None, :] < params.num_balls[:, None]
    pool_top = lo[1] + cfg.pool_depth
    # The balls cut their submerged volume out of the pool, so the free surface stays at the pool's
    # top and a ball whose lowest point is its floating depth below it is in equilibrium.
    sub = floating_depth_3d(ratio, radius)
    level = torch.full((n,), pool_top)

    balls = torch.zeros(n, Nb, 8)
    vel = torch.zeros(n, Nb, 3)
    if N:
        def draw(s, k):  # on the pool, or in the cuboid (the middle of the box) without one
            if cfg.pool_depth > 0:
                xz = _spread(k, radius[s], lo, hi, generator)
                y = resting_height(lo[1], level[s], sub[s, :k], radius[s, :k], ratio[s, :k])
                return torch.stack([xz[:, 0], y, xz[:, 1]], -1)
            if params.cuboid is not None and bool(params.cuboid_enabled[s]):
                blo, bhi = params.cuboid[s, :3].tolist(), params.cuboid[s, 3:].tolist()
            else:
                blo = [lo[0] + 0.25 * (hi[0] - lo[0]), lo[1] + 0.4 * (hi[1] - lo[1]), lo[2]]
                bhi = [hi[0] - 0.25 * (hi[0] - lo[0]), lo[1] + 0.6 * (hi[1] - lo[1]), hi[2]]
            return _spread(k, radius[s], blo, bhi, generator, dims=(0, 1, 2))

        pos = ball_centres(params, 3, draw)
        lo_t, hi_t = torch.tensor(lo), torch.tensor(hi)
        r = radius[..., None]
        out = ((pos < lo_t + r - 1e-6) | (pos > hi_t - r + 1e-6)).any(-1) & present
        if out.any():
            raise ValueError(f"ball_position must keep every ball inside the walls {tuple(round(v, 4) for v in lo)} - "
                             f"{tuple(round(v, 4) for v in hi)} (centre at least a radius from each face)")
        balls[:, :N, 0:3] = pos * present[..., None]
        balls[:, :N, 3] = torch.where(present, radius, torch.full_like(radius, 0.01))
        mass = ratio * (4.0 / 3.0) * math.pi * radius**3
        balls[:, :N, 4] = torch.where(present, mass, torch.ones_like(mass))
        balls[:, :N, 5] = present.float()
        if params.ball_velocity is not None:
            vel[:, :N] = params.ball_velocity * present[..., None]

    (plo, phi) = cfg.position_bounds
    if S:
        if params.spout_pose is not None:
            spouts = params.spout_pose.clone()
        else:
            spouts = torch.zeros(n, S, 3)
            for k in range(S):
                spouts[:, k, 0] = plo[0] + (k + 1) / (S + 1) * (phi[0] - plo[0])
            spouts[:, :, 1] = 0.5 * (plo[1] + phi[1])
            spouts[:, :, 2] = math.pi / 2
        if ((spouts < torch.tensor(plo) - 1e-6) | (spouts > torch.tensor(phi) + 1e-6)).any():
            raise ValueError(f"spout_pose must lie within spout_position_bounds {(plo, phi)}; got {spouts.tolist()}")
    else:
        spouts = torch.zeros(n, Sb, 3)

    # Water: the lattice minus what lies inside a ball, packed to the front.
    M = lattice.shape[0]
    pts = lattice[None].expand(n, -1, -1)
    keep = torch.ones(n, M, dtype=torch.bool)
    if N and M:
        keep &= outside_balls(pts, balls[:, :N, :3], radius, present, 0.25 * (cfg.dx / cfg.particles_per_cell))
    packed, counts = pack_kept(pts, keep)
    in_pool = (packed[..., 1] < pool_top + 1e-6 if cfg.pool_depth > 0
               else torch.zeros_like(packed[..., 1], dtype=torch.bool))
    J = hydrostatic_J(packed[..., 1], level, params.gravity, params.stiffness, counts, in_pool=in_pool)
    if M > P:
        raise ValueError(f"max_particles={P} is below the {M} particles of the initial water; raise it or leave it None")
    pad = P - M
    centre = torch.tensor([0.5 * (lo[d] + hi[d]) for d in range(3)])
    packed = torch.cat([packed, centre.expand(n, pad, 3)], 1)
    J = torch.cat([J, torch.ones(n, pad)], 1)
    return InitialLayout3D(particles=packed.contiguous(), J=J.contiguous(), num_particles=counts,
                           balls=balls, ball_velocity=vel, spouts=spouts)
