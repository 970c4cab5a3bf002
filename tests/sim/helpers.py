"""Measurements on simulator state used by several tests (physics checked against laws, not itself)."""
import torch

from torchrl_fluid.sim import SceneParams2D
from torchrl_fluid.sim.scene2d.spoon import spoon_sdf

SPH_CFG = dict(resolution=32, batch_size=3, max_balls=3)  # the SPH simulator of the interface tests


def sph_params(n=3, **kw):
    """Scene parameters for SPH_CFG: 2 balls of 3 slots, lighter than water."""
    return SceneParams2D.default(n, max_balls=3, num_balls=2, density_ratio=0.8, **kw)


def water_particles(sim, scene):
    x, v, mask = sim.particles()
    return x[scene][mask[scene]], v[scene][mask[scene]]


def kinetic_energy(sim, scene):
    _, v = water_particles(sim, scene)
    return 0.5 * sim.p_mass * (v**2).sum().item()


def surface_heights(sim, scene, x_lo, x_hi, bins):
    """Highest particle per column bin (the free surface), for columns within [x_lo, x_hi]."""
    x, _ = water_particles(sim, scene)
    edges = torch.linspace(x_lo, x_hi, bins + 1)
    tops = []
    for a, b in zip(edges[:-1], edges[1:]):
        col = x[(x[:, 0] >= a) & (x[:, 0] < b)]
        tops.append(col[:, 1].max().item())
    return torch.tensor(tops)


def fraction_inside_bodies(sim, tol_cells=0.05):
    """Fraction of water particles (all scenes) deeper than tol inside a ball or the spoon."""
    x, _, mask = sim.particles()
    st = sim.state(grid=False)
    tol = tol_cells * sim.dx
    inside = torch.zeros_like(mask)
    d = (x[:, :, None, :] - st.balls[:, None, :, :2]).norm(dim=-1)  # (B, P, N)
    inside |= ((d < st.ball_radius[:, None, :] - tol) & st.ball_mask[:, None, :]).any(-1)
    inside |= spoon_sdf(x, st.spoon[:, :3], st.spoon_shape) < -tol
    inside &= mask
    return inside.sum().item() / mask.sum().item()
