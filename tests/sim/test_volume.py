"""The 2D MPM water keeps its volume after a strong disturbance, and makes no energy doing so.

A disc of water (radius 0.06, its top at the surface) is kicked down at 2 m/s in the scenes' pool at
64^2, without a ball. Without the crowding relaxation (``crowd_relax=0``) its particles crowd together
unseen by J: after 300 control steps the water's mean height is 0.29 cells lower and its mechanical
energy 1.5 times the energy put in below the pool at rest (``benchmarks/energy2d.py --resolutions 64
--kick 2 --crowd-relax 0``). With it: 0.04 cells higher, a quarter of the input left.
"""

import pytest
import torch

from torchrl_fluid.sim import MPM2DConfig, MPMSimulator2D, SceneParams2D
from torchrl_fluid.sim.scene2d.energy import kick_water_disc, water_kinetic_energy, water_mechanical_energy
from torchrl_fluid.sim.scene2d.floating import PARKED_SPOON

GRAVITY, STIFFNESS = 30.0, 800.0


def mean_height(sim) -> float:
    x, _, mask = sim.particles()
    return x[0][mask[0]][:, 1].mean().item()


def test_kicked_water_keeps_its_height_and_loses_energy():
    sim = MPMSimulator2D(MPM2DConfig(resolution=64, batch_size=1, max_balls=1))
    params = SceneParams2D.default(1, max_balls=1, num_balls=0, gravity=GRAVITY, stiffness=STIFFNESS)
    params.spoon_pose = torch.tensor([PARKED_SPOON])
    sim.reset(params)
    height0, rest = mean_height(sim), water_mechanical_energy(sim, GRAVITY, STIFFNESS)[0].item()
    put_in = kick_water_disc(sim, 2.0, 0.06)[0].item()
    # half the disc's mass (its area, water density 1) times (2 m/s)^2, to the lattice's resolution
    assert put_in == pytest.approx(0.5 * torch.pi * 0.06**2 * 4.0, rel=0.15)
    assert water_kinetic_energy(sim)[0].item() == put_in
    for _ in range(300):
        sim.step(torch.zeros(1, 3))
    height, energy = mean_height(sim), water_mechanical_energy(sim, GRAVITY, STIFFNESS)[0].item()
    assert abs(height - height0) < 0.1 * sim.dx, f"mean height moved {(height - height0) / sim.dx:+.2f} cells"
    assert 0.0 < (energy - rest) / put_in < 1.0, (energy - rest) / put_in


def test_water_energy_of_a_pool_at_rest_is_its_potential_and_elastic_energy():
    """By hand: m g y summed over the particles, plus k (1 - J)^2 / 2 per rest volume; no kinetic energy."""
    sim = MPMSimulator2D(MPM2DConfig(resolution=64, batch_size=1, max_balls=1))
    params = SceneParams2D.default(1, max_balls=1, num_balls=0, gravity=GRAVITY, stiffness=STIFFNESS)
    params.spoon_pose = torch.tensor([PARKED_SPOON])
    sim.reset(params)
    x, _, mask = sim.particles()
    J = sim.particle_J()[0][mask[0]]
    by_hand = (sim.p_mass * GRAVITY * x[0][mask[0]][:, 1].double().sum()
               + sim.p_vol * 0.5 * STIFFNESS * ((1.0 - J.double()) ** 2).sum()).item()
    assert water_kinetic_energy(sim)[0].item() == 0.0
    assert water_mechanical_energy(sim, GRAVITY, STIFFNESS)[0].item() == pytest.approx(by_hand, rel=1e-5)
    with pytest.raises(ValueError, match="radius > 0 and speed > 0"):
        kick_water_disc(sim, 2.0, 0.0)
