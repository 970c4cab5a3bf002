"""A vertical water jet under a ball: momentum balance, force against out-flux, a scripted hold."""
import math

import pytest
import torch

from torchrl_fluid.sim import MPM3DConfig, MPMSimulator3D, SceneParams3D

R = 0.06  # ball radius, 3 cells
NOZZLE = 0.03
JET = 4.0
FLUXES = (0.25, 0.5, 0.75, 1.0)


@pytest.fixture(scope="module")
def jet_sim():
    # a 0.4 x 0.8 x 0.4 m column of 2 cm cells with one spout 0.1 m above the floor
    cfg = MPM3DConfig(resolution=20, domain=(0.4, 0.8, 0.4), batch_size=4, max_balls=1, num_spouts=1,
                      spout_height=0.1, nozzle_radius=NOZZLE)
    return MPMSimulator3D(cfg)


def _scene(n, **kw):
    p = SceneParams3D.default(n, max_balls=1, num_balls=1, ball_radius=R, jet_speed=JET, **kw)
    p.ball_position = torch.tensor([0.2, 0.35, 0.2]).expand(n, 1, 3).clone()
    p.spout_pose = torch.tensor([0.2, 0.2, math.pi / 2]).expand(n, 1, 3).clone()
    return p


def test_jet_force_grows_with_flux_and_conserves_momentum(jet_sim):
    sim = jet_sim
    sim.reset(_scene(4, density_ratio=1.0, gravity=0.0))  # no gravity: all the ball's momentum is the jet's
    cmd = torch.zeros(4, 1, 4)
    cmd[:, 0, 3] = torch.tensor(FLUXES)
    forces = []
    for _ in range(40):  # 0.16 s; the jet reaches the ball after ~0.05 s
        sim.step(cmd)
        forces.append(sim.state(grid=False).ball_fluid_force[:, 0])
    st = sim.state(grid=False)
    F = torch.stack(forces)[10:].mean(0)  # (4, 3) mean force once the jet has arrived
    up = F[:, 1]
    assert (up[1:] > up[:-1] * 1.05).all(), up  # strictly growing with the out-flux
    assert (F[:, [0, 2]].abs() < 0.1 * up[:, None]).all()  # and vertical
    # the volume flux is f * A * v exactly: emitted particles over time
    area = math.pi * NOZZLE**2
    emitted_rate = st.emitted.float() * sim.p_vol / float(st.time[0])
    expected_rate = torch.tensor(FLUXES) * area * JET
    assert torch.allclose(emitted_rate, expected_rate, rtol=0.1), (emitted_rate, expected_rate)
    # a jet cannot push harder than reversing its momentum flux rho A f v^2
    assert (up < 2.0 * torch.tensor(FLUXES) * area * JET**2).all()
    # momentum balance without gravity: the emitted momentum is in the water or in the ball
    x, v, mask = sim.particles()
    water_p = (v * mask[..., None]).sum(1) * sim.p_mass  # (4, 3)
    ball_mass = 4.0 / 3.0 * math.pi * R**3
    ball_p = st.balls[:, 0, 7:10] * ball_mass
    emitted_p = st.emitted.float() * sim.p_mass * JET
    assert torch.allclose(water_p[:, 1] + ball_p[:, 1], emitted_p, rtol=0.02), (water_p[:, 1] + ball_p[:, 1], emitted_p)
    # the reported force is the ball's momentum change
    impulse = torch.stack(forces).sum(0)[:, 1] * sim.cfg.control_dt
    assert torch.allclose(impulse, ball_p[:, 1], rtol=0.02)


def test_feedback_controller_holds_ball_300_steps(jet_sim):
    sim = jet_sim
    p = _scene(4)
    p.density_ratio = torch.tensor([[0.5], [0.8], [0.5], [0.8]])
    p.gravity = torch.tensor([8.0, 8.0, 12.0, 12.0])
    sim.reset(p)
    target, centre = 0.35, 0.2
    heights = []
    for _ in range(300):
        st = sim.state(grid=False)
        b, s = st.balls[:, 0], st.spouts[:, 0]
        # put the nozzle slightly outside the ball (the deflected jet pushes it back to the centre)
        ox = (0.5 * (b[:, 0] - centre) + 0.05 * b[:, 7]).clamp(-0.03, 0.03)
        oz = (0.5 * (b[:, 2] - centre) + 0.05 * b[:, 9]).clamp(-0.03, 0.03)
        cmd = torch.zeros(4, 1, 4)
        cmd[:, 0, 0] = 800 * (b[:, 0] + ox - s[:, 0]) - 60 * s[:, 3]
        cmd[:, 0, 1] = 800 * (b[:, 2] + oz - s[:, 1]) - 60 * s[:, 4]
        cmd[:, 0, 2] = -400 * (s[:, 2] - math.pi / 2) - 40 * s[:, 5]
        cmd[:, 0, 3] = (0.5 + 4.0 * (target - b[:, 1]) - 0.8 * b[:, 8]).clamp(0, 1)
        sim.step(cmd)
        st = sim.state(grid=False)
        heights.append(st.balls[:, 0, 1])
    h = torch.stack(heights)
    # aloft the whole time: the ball's bottom never comes within 0.15 m of the floor
    assert (h > sim.wall_lo[1] + R + 0.15).all(), h.min(0)
    assert torch.isfinite(h).all() and (st.particle_count < sim.P).all()
    assert (h[-50:].mean(0) - target).abs().max() < 0.25
