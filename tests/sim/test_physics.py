"""The 2D MPM simulator against physical laws: conservation, rest, Archimedes, free fall."""

import math

import pytest
import torch

from torchrl_fluid.sim import MPM2DConfig, MPMSimulator2D, SceneParams2D
from torchrl_fluid.sim.scene2d.floating import floating_equilibrium, submerged_fractions, water_level
from torchrl_fluid.sim.scene2d.layout import pool_box, submerged_fraction, tank_walls

from .helpers import fraction_inside_bodies, kinetic_energy, surface_heights


def random_commands(B, gen, scale=1.0):
    lo = torch.tensor([-50.0, -50.0, -150.0])
    return (torch.rand(B, 3, generator=gen) * 2 - 1) * lo.abs() * scale


@pytest.fixture(scope="module")
def sim64():
    """One 64^2 simulator of two scenes and five ball slots, compiled once for the tests that reset it."""
    return MPMSimulator2D(MPM2DConfig(resolution=64, batch_size=2, max_balls=5))


@pytest.fixture(scope="module")
def random_run(sim64):
    """400 control steps (4.8 s) of random spoon commands at 64^2, two scenes, with metrics every 10 steps."""
    gen = torch.Generator().manual_seed(1)
    sim = sim64
    params = SceneParams2D.default(2, max_balls=5, num_balls=5, density_ratio=0.8)
    params.density_ratio[1] = 1.3
    # start the spoon in the water so it churns it from the first step
    params.spoon_pose = torch.tensor([[0.5, 0.3, 0.0], [0.4, 0.45, 0.5]])
    sim.reset(params, generator=gen)
    st0 = sim.state(grid=False)
    count0 = st0.particle_count.clone()
    x0, _, _ = sim.particles()
    record = {"count": [], "mass": [], "inside": [], "finite": [], "in_tank": []}
    lo, hi = tank_walls(sim.cfg)
    cmd = random_commands(2, gen)
    for t in range(400):
        if t % 5 == 0:  # hold each random command for 5 steps so the spoon really moves
            cmd = random_commands(2, gen)
        sim.step(cmd)
        if t % 10 == 9:
            st = sim.state(grid=False)
            x, v, m = sim.particles()
            record["count"].append(st.particle_count.clone())
            record["mass"].append(st.fluid_mass.clone())
            record["inside"].append(fraction_inside_bodies(sim))
            record["finite"].append(bool(torch.isfinite(x).all() and torch.isfinite(v).all() and torch.isfinite(st.balls).all()))
            xm = x[m]
            record["in_tank"].append(bool(((xm > lo - 2 * sim.dx) & (xm < hi + 2 * sim.dx)).all()))
    return sim, count0, st0.fluid_mass.clone(), record


def test_particle_count_and_mass_conserved(random_run):
    sim, count0, mass0, rec = random_run
    assert all(torch.equal(c, count0) for c in rec["count"])
    expected = count0.float() * sim.p_mass
    # the grid mass of P2G equals the particle mass: no particle left the grid or was lost
    torch.testing.assert_close(mass0, expected, rtol=1e-4, atol=0)
    for m in rec["mass"]:
        torch.testing.assert_close(m, expected, rtol=1e-4, atol=0)
    assert all(rec["finite"]) and all(rec["in_tank"])


def test_few_particles_inside_rigid_bodies(random_run):
    _, _, _, rec = random_run
    assert max(rec["inside"]) < 0.005, f"worst fraction inside a body: {max(rec['inside']):.4f}"


def test_tank_at_rest_stays_at_rest(sim64):
    sim = sim64
    params = SceneParams2D.default(2, max_balls=5, num_balls=0)
    params.gravity[1], params.stiffness[1] = 70.0, 500.0  # heaviest water, softest stiffness
    params.spoon_pose = torch.tensor([[0.5, 0.85, 0.0], [0.5, 0.85, 0.0]])
    sim.reset(params)
    x0, x1, y0, y1 = pool_box(sim.cfg)
    potential = sim.p_mass * sim.P * 70.0 * (y1 - y0) / 2
    for t in range(100):
        sim.step(torch.zeros(2, 3))
        if t % 20 == 19:
            for b in range(2):
                assert kinetic_energy(sim, b) < 1e-4 * potential
    for b in range(2):
        tops = surface_heights(sim, b, x0 + 0.05, x1 - 0.05, bins=16)
        assert (tops.max() - tops.min()).item() < sim.dx, "free surface not flat within a cell"
        _, v = sim.particles()[0][b], sim.particles()[1][b]
        assert v.norm(dim=-1).max() < 0.05


@pytest.fixture(scope="module")
def archimedes_run():
    """Balls of density ratio 0.6 and 1.4 (radius 6.4 cells at 128^2) released half-submerged, at rest.

    The pool is 0.16 deep (the scenes' is 0.3): deep enough for the 0.05 ball to float free of the floor,
    with half the particles to step. (Balls of the scenes' own radius, ratios 0.3 to 0.9, at three
    resolutions: ``test_floating_mpm.py``.)"""
    sim = MPMSimulator2D(MPM2DConfig(resolution=128, batch_size=2, max_balls=1, water_depth=0.16))
    r = 0.05
    params = SceneParams2D.default(2, max_balls=1, num_balls=1, ball_radius=r)
    params.density_ratio = torch.tensor([[0.6], [1.4]])
    _, _, _, y1 = pool_box(sim.cfg)
    # centre at the still-water line: half submerged, so each ball must find its own depth
    params.ball_position = torch.tensor([[[0.5, y1]]] * 2)
    params.spoon_pose = torch.tensor([[0.15, 0.85, 0.0]] * 2)
    sim.reset(params)
    ys, fractions = [], []
    # settled by step 50 (1.3 s: the floater's height varies by 0.13 cells after it); measured over the next 36
    for t in range(86):
        sim.step(torch.zeros(2, 3))
        if t >= 50 and t % 4 == 0:
            y = sim.state(grid=False).balls[:, 0, 1].clone()
            ys.append(y)
            fractions.append(torch.tensor([submerged(sim, b, y[b].item(), r) for b in range(2)]))
    return sim, torch.stack(ys), torch.stack(fractions)


def submerged(sim, scene, y, r):
    level = water_level(sim, scene, 0.5)
    return submerged_fraction(torch.tensor(level - (y - r)), torch.tensor(r)).item()


def test_archimedes_light_ball_floats_at_its_density_ratio(archimedes_run):
    sim, ys, fr = archimedes_run
    frac = fr[:, 0].mean().item()
    assert abs(frac - 0.6) < 0.1, f"submerged fraction {frac:.3f}"
    assert ys[:, 0].std() < sim.dx, "the floating ball has not settled"


def test_archimedes_heavy_ball_rests_on_floor(archimedes_run):
    sim, ys, _ = archimedes_run
    lo, _ = tank_walls(sim.cfg)
    assert abs(ys[-1, 1].item() - (lo + 0.05)) < 0.5 * sim.dx
    assert ys[:, 1].std() < 0.1 * sim.dx


def test_free_fall_matches_g_t2_over_2():
    g = 40.0
    sim = MPMSimulator2D(MPM2DConfig(resolution=64, batch_size=1, max_balls=1, water_depth=0.0))
    params = SceneParams2D.default(1, max_balls=1, num_balls=1, gravity=g)
    y0 = 0.85
    params.ball_position = torch.tensor([[[0.5, y0]]])
    params.spoon_pose = torch.tensor([[0.15, 0.9, 0.0]])
    sim.reset(params)
    lo, _ = tank_walls(sim.cfg)
    r = params.ball_radius[0, 0].item()
    checked = 0
    for k in range(1, 40):
        sim.step(torch.zeros(1, 3))
        st = sim.state(grid=False)
        t = st.time[0].item()
        y = st.balls[0, 0, 1].item()
        if st.contacts[0, 0].any() or y - r < lo + 1e-3:
            break
        fallen, expected = y0 - y, 0.5 * g * t * t
        assert abs(fallen - expected) <= 0.02 * expected, (t, fallen, expected)
        assert abs(st.balls[0, 0, 4].item() + g * t) <= 0.02 * g * t
        checked += 1
    assert checked >= 10, "the ball landed before the check had enough samples"
    assert t > 0.12


def test_submerged_fraction_reads_the_layouts_archimedes_depth(sim64):
    """The default layout puts a floating ball at Archimedes' depth; the measurement reads it back.

    At reset the water is the pool's lattice (its top at the still-water line) minus what the ball
    covers, while the ball sits at its depth under the level raised by its displaced area
    (pi r^2 ratio / pool width, 0.09 of a cell here), so the reading is low by that rise: at most
    0.03 of the disc for a disc of 1.9 cells (its waterline chord over its area, times the rise).
    """
    sim = sim64
    params = SceneParams2D.default(2, max_balls=5, num_balls=1, gravity=30.0)
    params.density_ratio[:, 0] = torch.tensor([0.45, 0.8])
    sim.reset(params, generator=torch.Generator().manual_seed(3))
    fr = submerged_fractions(sim)
    assert fr.shape == (2, 5) and torch.isnan(fr[:, 1:]).all(), "empty ball slots must read NaN"
    x0, x1, _, _ = pool_box(sim.cfg)
    rise = math.pi * 0.03**2 * params.density_ratio[:, 0] / (x1 - x0)
    chord_over_area = 2 * 0.03 / (math.pi * 0.03**2)  # at most the diameter
    low = fr[:, 0] - params.density_ratio[:, 0]
    assert (low <= 1e-3).all() and (low >= -rise * chord_over_area - 5e-3).all(), (fr[:, 0], rise)


def test_floating_equilibrium_refuses_what_it_cannot_measure(sim64):
    with pytest.raises(ValueError, match="one per ratio"):
        floating_equilibrium(sim64, [0.5, 0.6, 0.7])
    with pytest.raises(ValueError, match=r"ratios must lie in \(0, 1\)"):
        floating_equilibrium(sim64, [0.5, 1.2])
    with pytest.raises(ValueError, match="start must be one of"):
        floating_equilibrium(sim64, [0.5, 0.6], start="sideways")
    with pytest.raises(ValueError, match="measure <= steps"):
        floating_equilibrium(sim64, [0.5, 0.6], steps=10, measure=20)
