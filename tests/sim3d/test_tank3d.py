"""3D water in a closed tank: mass conservation, a tank at rest, Archimedes."""
import torch

from torchrl_fluid.sim import SceneParams3D

from .helpers3d import free_surface, submerged_fraction, water


def test_closed_tank_conserves_mass_and_stays_at_rest(tank):
    sim = tank
    p = SceneParams3D.default(2, max_balls=1, num_balls=0)
    p.gravity = torch.tensor([10.0, 20.0])  # two gravities, two hydrostatic starts
    sim.reset(p)
    st0 = sim.state(grid=False)
    x0, _ = water(sim, 1)
    sim.step(torch.zeros(2, 0, 4), n_steps=60)  # 0.24 s, ~0.3 s for a wave to cross the tank
    st = sim.state(grid=True)
    # mass: no particle is created or lost, and all the water reaches the grid
    assert torch.equal(st.particle_count, st0.particle_count)
    assert (st.particle_count > 5000).all()
    expected = st0.particle_count.float() * sim.p_mass
    assert torch.allclose(st.fluid_mass, expected, rtol=1e-4)
    for s in range(2):
        x, v = water(sim, s)
        # at rest: the water's speed stays far below the gravity-wave speed sqrt(g h) ~ 1.2-2 m/s
        assert v.norm(dim=-1).max() < 0.03, v.norm(dim=-1).max()
        # the free surface stays flat (to a quarter cell) at the pool's top
        tops, level = free_surface(sim, s)
        assert (tops.max() - tops.min()) < 0.25 * sim.dx + sim.h
        assert abs(level - (sim.wall_lo[1] + 0.15)) < 0.25 * sim.dx
    # the particles did not drift either
    x1, _ = water(sim, 1)
    assert (x1 - x0).norm(dim=-1).max() < 0.2 * sim.dx
    assert st.grid_velocity.shape == (2, 3, 16, 16, 16)
    assert st.grid_velocity.abs().max() < 0.03


def test_archimedes_light_sphere_floats_heavy_sphere_sinks(tank):
    sim = tank
    r = 0.08
    p = SceneParams3D.default(2, max_balls=1, num_balls=1, ball_radius=r)
    p.density_ratio = torch.tensor([[0.6], [1.4]])
    lo, hi = sim.wall_lo, sim.wall_hi
    c = 0.5 * (lo[0] + hi[0])
    pool_top = lo[1] + 0.15
    # the light sphere at rest at its Archimedes depth; the heavy one at rest half submerged
    sim.reset(p)  # default layout: the light sphere floats at its Archimedes depth
    y_light = float(sim.params.ball_position[0, 0, 1])
    p.ball_position = torch.tensor([[[c, y_light, c]], [[c, pool_top, c]]])
    sim.reset(p)
    fractions, heights = [], []
    for _ in range(12):
        sim.step(torch.zeros(2, 0, 4), n_steps=10)
        st = sim.state(grid=False)
        b = st.balls[:, 0]
        _, level0 = free_surface(sim, 0, avoid=(b[0, 0], b[0, 2]), clearance=r + 0.04)
        _, level1 = free_surface(sim, 1, avoid=(b[1, 0], b[1, 2]), clearance=r + 0.04)
        fractions.append((submerged_fraction(level0, float(b[0, 1]), r), submerged_fraction(level1, float(b[1, 1]), r)))
        heights.append(float(b[1, 1]))
    light = torch.tensor([f[0] for f in fractions])
    heavy = torch.tensor([f[1] for f in fractions])
    # density ratio 0.6 floats with 0.6 of its volume under water (over the whole 0.48 s)
    assert (light - 0.6).abs().max() < 0.1, light
    # density ratio 1.4 goes under and keeps sinking
    assert heavy[-1] > 0.9, heavy
    assert heights[-1] < pool_top - 0.04 and all(a >= b - 1e-4 for a, b in zip(heights, heights[1:])), heights
