"""The 2D SPH simulator against physical laws: rest, hydrostatic force, Archimedes, conservation, a scoop."""
import math

import pytest
import torch

from torchrl_fluid.sim import SceneParams2D, ScriptedScoop, SPH2DConfig, SPHSimulator2D
from torchrl_fluid.sim.scene2d.floating import water_level
from torchrl_fluid.sim.scene2d.layout import floating_depth, submerged_fraction, tank_walls
from torchrl_fluid.sim.scene2d.params import VALID_RANGES
from torchrl_fluid.sim.scene2d.spoon import spoon_sdf

from .helpers import fraction_inside_bodies


def spoon_area(pose, shape, n=800):
    """Area of the spoon's material (the union of its capsules), by counting points of a fine grid."""
    xs = (torch.arange(n) + 0.5) / n
    gx, gy = torch.meshgrid(xs, xs, indexing="ij")
    pts = torch.stack([gx, gy], -1).reshape(1, -1, 2)
    inside = spoon_sdf(pts, pose[None], shape[None])[0] < 0
    return inside.float().mean().item()


@pytest.fixture(scope="module")
def sim40():
    """One simulator (res 40, three scenes, one ball slot) for the runs below: compiled once."""
    return SPHSimulator2D(SPH2DConfig(resolution=40, batch_size=3, max_balls=1))


@pytest.fixture(scope="module")
def rest_run(sim40):
    """Three tanks at rest (res 40): default, heaviest/softest corner, and one with a spoon held under water."""
    sim = sim40
    p = SceneParams2D.default(3, max_balls=1, num_balls=0)
    p.gravity[1], p.stiffness[1] = 50.0, 500.0  # the paper's heaviest SPH gravity at the softest stiffness
    p.spoon_pose = torch.tensor([[0.5, 0.85, 0.0], [0.5, 0.85, 0.0], [0.5, 0.12, 0.0]])
    sim.reset(p)
    peak = []
    for t in range(60):
        sim.step(torch.zeros(3, 3))
        if t >= 45:
            peak.append(sim.state(grid=False).spoon_force[2].clone())
    x, v, m = sim.particles()
    return sim, p, torch.stack(peak), x.clone(), v.clone(), m.clone(), sim.particle_density().clone(), fraction_inside_bodies(sim)


def test_tank_at_rest_has_hydrostatic_density_and_stays_still(rest_run):
    sim, p, _, x, v, m, rho, inside = rest_run
    lo, hi = tank_walls(sim.cfg)
    for b in range(2):
        xb, vb, rb = x[b][m[b]], v[b][m[b]], rho[b][m[b]]
        level = xb[:, 1].max().item() + 0.5 * sim.h
        interior = xb[:, 1] < level - 2 * sim.h  # the top rows lack neighbours above them
        err = (rb[interior] - 1.0).abs()
        assert err.mean() < 0.03 and err.max() < 0.05, f"scene {b}: density error mean {err.mean():.4f} max {err.max():.4f}"
        # and the compression is hydrostatic: Tait density at p = rho0 g depth, within 1% of rest density
        g, K = p.gravity[b].item(), p.stiffness[b].item()
        depth = (level - xb[interior, 1]).clamp_min(0)
        expected = (1.0 + 7.0 * g * depth / K) ** (1.0 / 7.0)
        assert (rb[interior] - expected).abs().mean() < 0.01
        # near-zero motion: against the free-fall speed sqrt(g H) of the pool
        scale = math.sqrt(g * sim.cfg.water_depth)
        speed = vb.norm(dim=-1)
        assert speed.mean() < 0.005 * scale and speed.max() < 0.03 * scale, (speed.mean(), speed.max())
        potential = sim.p_mass * len(xb) * g * sim.cfg.water_depth / 2
        assert 0.5 * sim.p_mass * (vb**2).sum().item() < 1e-4 * potential
        # nothing left the tank
        assert ((xb >= lo - 1e-6) & (xb <= hi + 1e-6)).all()
    assert inside == 0.0


def test_water_pushes_a_submerged_spoon_up_with_its_displaced_weight(rest_run):
    """Archimedes on the kinematic spoon: the force the solver reports is rho g (spoon area)."""
    sim, p, force = rest_run[:3]
    area = spoon_area(p.spoon_pose[2], p.spoon_shape[2])
    expected = p.gravity[2].item() * area  # rho0 = 1
    measured = force[:, 1].mean().item()
    assert abs(measured - expected) < 0.15 * expected, (measured, expected)
    assert abs(force[:, 0].mean().item()) < 0.05 * expected


@pytest.fixture(scope="module")
def archimedes_run(sim40, rest_run):
    """Balls of density ratio 0.6, 0.9, 1.4 (radius 4 spacings at res 40) released half-submerged, at rest."""
    sim = sim40
    r = 0.05
    p = SceneParams2D.default(3, max_balls=1, num_balls=1, ball_radius=r)
    p.density_ratio = torch.tensor([[0.6], [0.9], [1.4]])
    _, _, _, y1 = sim.pool_box()
    p.ball_position = torch.tensor([[[0.5, y1]]] * 3)
    p.spoon_pose = torch.tensor([[0.15, 0.85, 0.0]] * 3)
    sim.reset(p)
    ys, fractions, inside = [], [], []
    for t in range(70):
        sim.step(torch.zeros(3, 3))
        if t >= 40 and t % 3 == 0:
            y = sim.state(grid=False).balls[:, 0, 1].clone()
            ys.append(y)
            levels = [water_level(sim, b, 0.5) for b in range(3)]
            fractions.append(torch.tensor([submerged_fraction(torch.tensor(levels[b] - (y[b].item() - r)), torch.tensor(r)).item() for b in range(3)]))
            inside.append(fraction_inside_bodies(sim))
    return sim, torch.stack(ys), torch.stack(fractions), inside


def test_archimedes_light_ball_floats_at_its_density_ratio(archimedes_run):
    sim, ys, fr, inside = archimedes_run
    frac = fr[:, 0].mean().item()
    assert abs(frac - 0.6) < 0.1, f"submerged fraction {frac:.3f}"
    assert ys[:, 0].std() < sim.h, "the floating ball has not settled"
    assert max(inside) == 0.0, "water inside a ball"


def test_archimedes_denser_floater_sits_lower_and_heavy_ball_sinks(archimedes_run):
    sim, ys, fr, _ = archimedes_run
    f06, f09 = fr[:, 0].mean().item(), fr[:, 1].mean().item()
    assert abs(f09 - 0.9) < 0.1 and f09 > f06 + 0.15, (f06, f09)
    lo, _ = tank_walls(sim.cfg)
    # the 1.4 ball rests on the floor (on the last film of water between the boundary layers)
    assert abs(ys[-1, 2].item() - (lo + 0.05)) < sim.h
    assert ys[:, 2].std() < 0.1 * sim.h


def test_scripted_scoop_lifts_a_floating_ball_out_of_the_water(sim40, archimedes_run):
    """ScriptedScoop, driven by state as the demo does, lifts a floating ball at the default and two corners of the paper's SPH ranges.

    SPH keeps the water the spoon scoops (no leak through its walls, unlike MPM at this
    resolution), so the 0.7 ball rides on the bowl's water near the rim rather than on its
    base: the test asserts it is carried clear of the pool between the spoon's walls.
    """
    sim = sim40
    cfg = sim.cfg
    p = SceneParams2D.default(3, max_balls=1, num_balls=1, density_ratio=0.7)
    p.gravity = torch.tensor([40.0, 30.0, 50.0])
    p.stiffness = torch.tensor([800.0, 500.0, 1000.0])
    _, _, y0, y1 = sim.pool_box()
    r = p.ball_radius[0, 0]
    y = y1 - floating_depth(torch.tensor(0.7), r) + r
    p.ball_position = torch.tensor([[[0.62, float(y)]]] * 3)
    sim.reset(p)
    ctrl = ScriptedScoop(3, water_level=y1, floor=y0, accel_bounds=cfg.spoon_acceleration_bounds)
    for _ in range(170):  # long enough to lift the ball and hold it still (the checks below)
        sim.step(ctrl.from_state(sim.state(grid=False)))
    st = sim.state(grid=False)
    assert (st.balls[:, 0, 1] - r > y1 + 0.02).all(), "ball not above the water"
    # carried: above the spoon's base, between its walls, no higher than a radius above the rim
    local_x = st.balls[:, 0, 0] - st.spoon[:, 0]
    local_y = st.balls[:, 0, 1] - st.spoon[:, 1]
    w, h, t = st.spoon_shape[:, 0], st.spoon_shape[:, 1], st.spoon_shape[:, 4]
    assert (local_x.abs() < w / 2).all() and (local_y > t / 2).all() and (local_y < h + r).all()
    assert st.spoon[:, 3:5].norm(dim=-1).max() < 0.05, "the spoon is not holding still"
    assert (st.balls[:, 0, 3:5].norm(dim=-1) < 0.05).all(), "the ball is not at rest in the spoon"


def _corner_params():
    """Two scenes holding both ends of every range: one all low (lightest balls, softest water, no
    viscosity or vorticity confinement), one all high (heaviest gravity, stiffest water, the largest
    viscosity and the strongest vorticity confinement)."""
    lows = dict(gravity=30.0, density_ratio=0.5, stiffness=500.0, viscosity=0.0, vorticity=0.0)
    highs = dict(gravity=50.0, density_ratio=1.0, stiffness=1000.0, viscosity=0.02, vorticity=VALID_RANGES["vorticity"][1])
    return [lows, highs]


def test_random_commands_at_range_corners_conserve_mass_and_stay_finite():
    """200 random-command steps (2.4 s, 40 commands at up to the full spoon accelerations) in
    the all-low and the all-high corner of every range: the water keeps its particles and mass,
    stays in the tank and out of the bodies, and every scene stays finite."""
    rows = _corner_params()
    B = len(rows)
    sim = SPHSimulator2D(SPH2DConfig(resolution=32, batch_size=B, max_balls=3))
    p = SceneParams2D.default(B, max_balls=3, num_balls=3)
    p.gravity = torch.tensor([r["gravity"] for r in rows])
    p.stiffness = torch.tensor([r["stiffness"] for r in rows])
    p.density_ratio = torch.tensor([[r["density_ratio"]] * 3 for r in rows])
    p.viscosity = torch.tensor([r["viscosity"] for r in rows])
    p.vorticity = torch.tensor([r["vorticity"] for r in rows])
    # the narrowest parallelogram and the widest bowl
    p.spoon_shape = torch.tensor([[0.12, 0.05, -0.5, 0.0, 0.025], [0.3, 0.12, 0.5, 0.6, 0.04]])
    sim.reset(p, generator=torch.Generator().manual_seed(0))
    count0 = sim.state(grid=False).particle_count.clone()
    gen = torch.Generator().manual_seed(0)
    scale = torch.tensor([50.0, 50.0, 150.0])
    lo, hi = tank_walls(sim.cfg)
    worst_inside = 0.0
    for t in range(200):
        if t % 5 == 0:
            cmd = (torch.rand(B, 3, generator=gen) * 2 - 1) * scale
        sim.step(cmd)  # raises SimulationDiverged on any non-finite or runaway scene
        if t % 50 == 49:
            st = sim.state(grid=False)
            assert torch.equal(st.particle_count, count0)
            # every particle is still in the tank, so the water's mass is all there
            torch.testing.assert_close(st.fluid_mass, count0.float() * sim.p_mass, rtol=1e-6, atol=0)
            worst_inside = max(worst_inside, fraction_inside_bodies(sim))
    st = sim.state()
    x, v, m = sim.particles()
    assert torch.isfinite(x[m]).all() and torch.isfinite(v[m]).all()
    assert ((x[m] >= lo - 1e-6) & (x[m] <= hi + 1e-6)).all()
    for value in st.to_dict().values():
        if value.is_floating_point():
            assert torch.isfinite(value).all()
    assert not st.diverged.any()
    assert worst_inside < 0.005, worst_inside
