"""Measurements on 3D simulator state shared by the tests (checked against physical laws)."""
import math

import torch

from torchrl_fluid.sim import MPM3DConfig

# A small closed tank: 16^3 cells of 2.5 cm, a 15 cm pool, no spouts. Shared by several test files
# so that its kernels compile once per session.
TANK = dict(resolution=16, domain=(0.4, 0.4, 0.4), batch_size=2, max_balls=1, num_spouts=0,
            pool_depth=0.15, drain=False)


def tank_config(**kw) -> MPM3DConfig:
    return MPM3DConfig(**{**TANK, **kw})


def water(sim, scene):
    x, v, mask = sim.particles()
    return x[scene][mask[scene]], v[scene][mask[scene]]


def free_surface(sim, scene, avoid=None, clearance=0.0):
    """Median height of the top particle of each (x, z) column of cells, plus half a spacing.

    Columns whose centre lies within ``clearance`` of ``avoid`` (x, z) are left out.
    """
    x, _ = water(sim, scene)
    cols = (x[:, 0] / sim.dx).long() * 10000 + (x[:, 2] / sim.dx).long()
    if avoid is not None:
        far = ((x[:, 0] - avoid[0]) ** 2 + (x[:, 2] - avoid[1]) ** 2) > clearance**2
        x, cols = x[far], cols[far]
    uniq, inv = torch.unique(cols, return_inverse=True)
    tops = torch.full((uniq.numel(),), -1.0).scatter_reduce(0, inv, x[:, 1], reduce="amax")
    return tops, tops.median().item() + 0.5 * sim.h


def submerged_fraction(level, centre_y, radius):
    """Fraction of a sphere's volume below a waterline (spherical cap volume over sphere volume)."""
    h = min(max(level - (centre_y - radius), 0.0), 2 * radius)
    return math.pi * h * h * (3 * radius - h) / 3.0 / (4.0 / 3.0 * math.pi * radius**3)
STRAINER = 0.2  # strainer height of the scene_sim fixture
