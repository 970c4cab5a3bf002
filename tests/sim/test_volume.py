"""The 2D MPM water keeps its volume after a strong disturbance, and makes no energy doing so.

A disc of water (radius 0.06, its top at the surface) is kicked down at 2 m/s in the scenes' pool at
64^2, without a ball. Without the crowding relaxation (``crowd_relax=0``) its particles crowd together
unseen by J: after 300 control steps the water's mean height is 0.29 cells lower and its mechanical
energy 1.5 times the energy put in below the pool at rest (``benchmarks/energy2d.py --resolutions 64
--kick 2 --crowd-relax 0``). With it: 0.04 cells higher, a quarter of the input left.
"""

import torch

from torchrl_fluid.sim import MPM2DConfig, MPMSimulator2D, SceneParams2D
from torchrl_fluid.sim.scene2d.floating import PARKED_SPOON, water_kinetic_energy
from torchrl_fluid.sim.scene2d.layout import pool_box

GRAVITY, STIFFNESS = 30.0, 800.0


def mechanical_energy(sim) -> tuple[float, float]:
    """Scene 0's water: mean particle height, and kinetic + m g y + elastic energy (k (1 - J)^2 / 2 per rest volume)."""
    x, _, mask = sim.particles()
    y = x[0][mask[0]][:, 1]
    J = sim.particle_J()[0][mask[0]]
    energy = (water_kinetic_energy(sim)[0].item() + sim.p_mass * GRAVITY * y.sum().item()
              + sim.p_vol * 0.5 * STIFFNESS * ((1.0 - J) ** 2).sum().item())
    return y.mean().item(), energy


def test_kicked_water_keeps_its_height_and_loses_energy():
    sim = MPMSimulator2D(MPM2DConfig(resolution=64, batch_size=1, max_balls=1))
    params = SceneParams2D.default(1, max_balls=1, num_balls=0, gravity=GRAVITY, stiffness=STIFFNESS)
    params.spoon_pose = torch.tensor([PARKED_SPOON])
    sim.reset(params)
    height0, rest = mechanical_energy(sim)
    _, _, _, still = pool_box(sim.cfg)
    x, v, mask = sim.particles()
    disc = ((x[0] - torch.tensor([0.5, still - 0.06])).norm(dim=1) < 0.06) & mask[0]
    v[0][disc] = torch.tensor([0.0, -2.0])
    sim.v.from_torch(v.contiguous())
    put_in = water_kinetic_energy(sim)[0].item()
    assert put_in > 0
    for _ in range(300):
        sim.step(torch.zeros(1, 3))
    height, energy = mechanical_energy(sim)
    assert abs(height - height0) < 0.1 * sim.dx, f"mean height moved {(height - height0) / sim.dx:+.2f} cells"
    assert 0.0 < (energy - rest) / put_in < 1.0, (energy - rest) / put_in
