"""End-to-end behaviour: a scripted scoop lifts a ball; random commands at the range corners stay finite."""
import itertools

import torch

from torchrl_fluid.sim import MPM2DConfig, MPMSimulator2D, SceneParams2D, ScriptedScoop
from torchrl_fluid.sim.scene2d.layout import floating_depth, pool_box


def test_scripted_scoop_lifts_a_ball_at_default_and_corner_parameters():
    """Move down into the pool beside a floating ball, slide under it, lift, hold.

    Default parameters and two corners of the paper's gravity x stiffness ranges, one floating
    ball (density ratio 0.7) per scene at the same place, so the test is about the physics of
    carrying a ball (coupling, contacts, no leaks), not the luck of a layout. With five balls the
    hand-designed scoop succeeds in only some layouts, as the paper's Table 6 baseline does.
    """
    cfg = MPM2DConfig(resolution=96, batch_size=3, max_balls=1)
    sim = MPMSimulator2D(cfg)
    p = SceneParams2D.default(3, max_balls=1, num_balls=1, density_ratio=0.7)
    p.gravity = torch.tensor([40.0, 10.0, 70.0])
    p.stiffness = torch.tensor([800.0, 500.0, 1000.0])
    _, _, y0, y1 = pool_box(cfg)
    r = p.ball_radius[0, 0]
    y = y1 - floating_depth(torch.tensor(0.7), r) + r
    p.ball_position = torch.tensor([[[0.62, float(y)]]] * 3)
    sim.reset(p)
    ctrl = ScriptedScoop(3, water_level=y1, floor=y0)
    # all three are lifted clear by step 110 and held still from 130; step 160 is 30 steps into the hold
    for _ in range(160):
        sim.step(ctrl.from_state(sim.state(grid=False)))
    st = sim.state(grid=False)
    assert st.in_spoon[:, 0].all(), f"in spoon: {st.in_spoon.tolist()}"
    assert (st.balls[:, 0, 1] - r > y1 + 0.02).all(), "ball not above the water"


def test_random_commands_at_range_corners_stay_finite():
    """120 random-command steps (1.4 s, 24 commands at up to the full spoon accelerations, so
    the spoon strikes walls, water and balls many times) at the 8 corners of the paper's gravity
    x stiffness x density ranges, with the narrowest parallelogram and the widest bowl: every
    scene stays finite and inside the domain, and keeps its particles and its water's mass."""
    corners = list(itertools.product((10.0, 70.0), (500.0, 1000.0), (0.5, 1.6)))
    B = len(corners)
    sim = MPMSimulator2D(MPM2DConfig(resolution=64, batch_size=B, max_balls=5))
    p = SceneParams2D.default(B, max_balls=5, num_balls=5)
    p.gravity = torch.tensor([c[0] for c in corners])
    p.stiffness = torch.tensor([c[1] for c in corners])
    p.density_ratio = torch.tensor([[c[2]] * 5 for c in corners])
    # alternate the spoon between its narrowest parallelogram and widest bowl
    p.spoon_shape = torch.tensor([[0.12, 0.05, -0.5, 0.0, 0.025], [0.3, 0.12, 0.5, 0.6, 0.04]] * (B // 2))
    sim.reset(p, generator=torch.Generator().manual_seed(0))
    start = sim.state(grid=False)
    gen = torch.Generator().manual_seed(0)
    scale = torch.tensor([50.0, 50.0, 150.0])
    for t in range(120):
        if t % 5 == 0:
            cmd = (torch.rand(B, 3, generator=gen) * 2 - 1) * scale
        sim.step(cmd)  # raises SimulationDiverged on any non-finite or runaway scene
    st = sim.state()
    x, v, m = sim.particles()
    assert torch.isfinite(x[m]).all() and torch.isfinite(v[m]).all()
    assert ((x[m] >= 0) & (x[m] <= 1)).all()
    for value in st.to_dict().values():
        if value.is_floating_point():
            assert torch.isfinite(value).all()
    assert not st.diverged.any()
    assert torch.equal(st.particle_count, start.particle_count)
    torch.testing.assert_close(st.fluid_mass, start.fluid_mass, rtol=1e-5, atol=0)
