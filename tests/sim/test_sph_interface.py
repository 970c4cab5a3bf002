"""Batched interface of the 2D SPH simulator: the MPM solver's contract, resets, determinism, bad input."""
import pytest
import torch

from torchrl_fluid.sim import (
    MPM2DConfig, SceneParams2D, SimulationDiverged, SPH2DConfig, SPHSimulator2D,
)
from torchrl_fluid.sim import layout
from torchrl_fluid.sim.observation import resample_velocity
from torchrl_fluid.sim.sph_boundary import wall_calibration, particle_mass
from torchrl_fluid.sim.sph_kernels import lattice_sum

CFG = dict(resolution=32, batch_size=3, max_balls=3)


@pytest.fixture(scope="module")
def sim():
    return SPHSimulator2D(SPH2DConfig(**CFG))


def params(n=3, **kw):
    return SceneParams2D.default(n, max_balls=3, num_balls=2, density_ratio=0.8, **kw)


def snapshot(sim):
    x, v, _ = sim.particles()
    return {"x": x, "v": v, "rho": sim.particle_density(), **sim.state().to_dict()}


def assert_same(a, b, rows=slice(None)):
    for k in a:
        assert torch.equal(a[k][rows], b[k][rows]), k


def commands(gen, B=3):
    return (torch.rand(B, 3, generator=gen) * 2 - 1) * torch.tensor([50.0, 50.0, 150.0])


def test_state_matches_the_mpm_contract(sim):
    sim.reset(params(), generator=torch.Generator().manual_seed(0))
    sim.step(torch.zeros(3, 3))
    st = sim.state()
    B, N, n = 3, 3, 32
    assert st.grid_velocity.shape == (B, 2, n, n)
    assert st.balls.shape == (B, N, 6) and st.ball_mask.shape == (B, N)
    assert st.spoon.shape == (B, 6) and st.spoon_force.shape == (B, 2) and st.spoon_torque.shape == (B,)
    assert st.ball_fluid_force.shape == (B, N, 2) and st.contacts.shape == (B, N, 3)
    assert st.in_spoon.dtype == torch.bool and st.diverged.dtype == torch.bool
    assert st.ball_mask.sum(-1).tolist() == [2, 2, 2]
    assert (st.balls[~st.ball_mask] == 0).all()
    # the velocity field holds water motion only where water is: dry above the pool (y > 0.6)
    assert st.grid_velocity[:, :, 20:, :].abs().max() == 0
    assert st.grid_velocity[:, :, :8, :].abs().max() > 0  # the settling pool moves a little
    # resampled to the observation grid exactly as the MPM field is
    assert resample_velocity(st.grid_velocity).shape == (B, 2, 128, 128)


def test_same_lattice_pool_and_particle_count_as_mpm_at_the_same_resolution(sim):
    mpm_cfg = MPM2DConfig(resolution=32)
    assert sim.pool_box() == layout.pool_box(mpm_cfg)
    assert sim.P == layout.max_particles(mpm_cfg)
    assert (sim.wall_lo, sim.wall_hi) == layout.tank_walls(mpm_cfg)


def test_grid_velocity_reads_a_uniform_flow_exactly(sim):
    """Shepard interpolation reproduces a uniform velocity wherever there is water."""
    sim.reset(params(), generator=torch.Generator().manual_seed(0))
    x, v, m = sim.particles()
    sim.vel.from_torch(torch.cat([torch.tensor([0.3, -0.2]).expand(3, sim.P, 2), sim.vel.to_torch()[:, sim.P :]], 1).contiguous())
    sim._k_sort()
    g = sim.grid_velocity()
    wet = g.abs().sum(1) > 0
    assert wet[:, 2:8, 2:30].all()  # every node inside the pool (row and column 0 lie in the wall)
    torch.testing.assert_close(g[:, 0][wet], torch.full_like(g[:, 0][wet], 0.3), atol=1e-5, rtol=0)
    torch.testing.assert_close(g[:, 1][wet], torch.full_like(g[:, 1][wet], -0.2), atol=1e-5, rtol=0)


def test_kernel_calibration_reads_rest_density_on_the_lattice():
    """The particle mass makes the lattice read rho0; gamma makes the first row beside a wall read rho0."""
    h = 1.0 / 64
    assert abs(particle_mass(h) * lattice_sum(h, h) - 1.0) < 1e-12
    gamma = wall_calibration(h, 2)
    assert 0.7 < gamma < 1.0  # Akinci's volumes over-count a flat two-layer wall by a few percent


def test_same_seed_same_rollout_other_seed_other_rollout(sim):
    runs = []
    for seed in (0, 0, 1):
        sim.reset(params(), generator=torch.Generator().manual_seed(seed))
        g = torch.Generator().manual_seed(5)
        for _ in range(4):
            sim.step(commands(g))
        runs.append(snapshot(sim))
    assert_same(runs[0], runs[1])
    assert not torch.equal(runs[0]["balls"], runs[2]["balls"])


def test_partial_reset_changes_only_flagged_scenes(sim):
    sim.reset(params(), generator=torch.Generator().manual_seed(0))
    g = torch.Generator().manual_seed(3)
    for _ in range(3):
        sim.step(commands(g))
    before = snapshot(sim)
    new = params(1, gravity=30.0)
    new.viscosity = torch.tensor([0.01])
    sim.reset(new, env_ids=torch.tensor([False, True, False]), generator=torch.Generator().manual_seed(9))
    after = snapshot(sim)
    assert_same(before, after, rows=[0, 2])
    assert not torch.equal(before["x"][1], after["x"][1])
    assert after["time"][1] == 0 and after["time"][0] > 0
    assert sim.params.gravity.tolist() == [40.0, 30.0, 40.0]
    torch.testing.assert_close(sim.params.viscosity, torch.tensor([sim.cfg.viscosity, 0.01, sim.cfg.viscosity]))
    assert sim.scene_parameters(1)["viscosity"] == pytest.approx(0.01)


def test_parameters_change_at_reset_without_recompiling(sim):
    compiled = SPHSimulator2D._k_substep._primal.compiled_kernels  # Taichi's per-instantiation cache
    sim.reset(params(), generator=torch.Generator().manual_seed(0))
    sim.step(torch.zeros(3, 3))
    before = len(compiled)
    p = SceneParams2D.sample(3, generator=torch.Generator().manual_seed(1), max_balls=3, num_balls=1,
                             ranges={"gravity": (30.0, 50.0), "density_ratio": (0.5, 1.0), "viscosity": (0.0, 0.02),
                                     "vorticity": (0.0, 0.5), "spoon_shear": (-0.5, 0.5)})
    sim.reset(p, generator=torch.Generator().manual_seed(1))
    sim.step(torch.zeros(3, 3))
    assert len(compiled) == before, "new per-scene parameters compiled a new kernel"
    torch.testing.assert_close(sim.params.gravity, p.gravity)
    torch.testing.assert_close(sim.params.vorticity, p.vorticity)
    torch.testing.assert_close(sim.state().spoon_shape, p.spoon_shape)
    assert sim.state().ball_mask.sum(-1).tolist() == [1, 1, 1]


def test_divergence_raises_naming_the_scene(sim):
    sim.reset(params(), generator=torch.Generator().manual_seed(0))
    sim.vel[1, 0] = [float("nan"), 0.0]  # poison one particle of scene 1
    with pytest.raises(SimulationDiverged, match=r"scene 1 diverged: .*gravity"):
        sim.step(torch.zeros(3, 3))


def test_divergence_flag_freezes_only_that_scene(sim):
    sim.cfg.on_divergence = "flag"  # read at every step; sharing the simulator saves a compile
    try:
        _flag_run(sim)
    finally:
        sim.cfg.on_divergence = "raise"


def _flag_run(s):
    s.reset(params(), generator=torch.Generator().manual_seed(0))
    s.vel[2, 5] = [1e9, 0.0]  # a runaway particle in scene 2
    s.step(torch.zeros(3, 3))
    s.step(torch.zeros(3, 3))
    st = s.state()
    assert st.diverged.tolist() == [False, False, True]
    for v in st.to_dict().values():
        if v.is_floating_point():
            assert torch.isfinite(v).all()
    assert st.time[0] > st.time[2]
    s.reset(params(1), env_ids=[2])
    s.step(torch.zeros(3, 3))
    assert not s.state().diverged.any()


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("gravity", torch.tensor([40.0, 150.0, 40.0]), r"gravity must lie in \[0.0, 100.0\]"),
        ("stiffness", torch.tensor([800.0, 800.0, 3000.0]), "max_stiffness=1000"),
        ("viscosity", torch.tensor([0.0, 0.1, 0.0]), r"viscosity must lie in \[0.0, 0.05\]"),
        ("viscosity", torch.tensor([0.0, 0.03, 0.0]), "max_viscosity=0.02"),
        ("viscosity", torch.tensor([0.0, 0.0]), r"viscosity must have shape \(3,\)"),
        ("vorticity", torch.tensor([0.0, -1.0, 0.0]), r"vorticity must lie in \[0.0, 1.0\]"),
        ("density_ratio", torch.full((3, 3), 5.0), r"density_ratio must lie in \[0.2, 3.0\]"),
        ("num_balls", torch.tensor([1, 2, 9]), r"num_balls must lie in \[0, 3\]"),
        ("spoon_shape", torch.tensor([[0.2, 0.08, 0.0, 0.15, 0.001]] * 3), "spoon_thickness must lie in"),
        ("spoon_pose", torch.tensor([[0.5, 0.5, 9.0]] * 3), "spoon_pose must lie within"),
    ],
)
def test_bad_parameters_raise_clear_errors(sim, field, value, match):
    p = params()
    setattr(p, field, value)
    with pytest.raises(ValueError, match=match):
        sim.reset(p)


@pytest.mark.parametrize(
    "command, match",
    [
        (torch.zeros(2, 3), r"shape \(3, 3\)"),
        (torch.zeros(3, 3, dtype=torch.int64), "floating-point"),
        (torch.tensor([[0.0, 0.0, 0.0], [float("nan"), 0, 0], [0, 0, 0]]), r"finite; scenes \[1\]"),
        ([[0.0] * 3] * 3, "torch.Tensor"),
    ],
)
def test_bad_commands_raise_clear_errors(sim, command, match):
    sim.reset(params())
    with pytest.raises(ValueError, match=match):
        sim.step(command)


def test_commands_are_clipped_to_table9_bounds(sim):
    sim.reset(params())
    p0 = sim.state(grid=False).spoon.clone()
    sim.step(torch.tensor([[1e6, 0.0, 0.0]] * 3))
    p1 = sim.state(grid=False).spoon
    torch.testing.assert_close(p1[:, 3], torch.full((3,), 50.0 * 0.012), atol=1e-4, rtol=0)
    assert (p1[:, 0] > p0[:, 0]).all()


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(resolution=16), r"resolution must be an int in \[32, 1024\]"),
        (dict(batch_size=0), "batch_size must be an int >= 1"),
        (dict(particles_per_cell=3), "particles_per_cell must be 2"),
        (dict(viscosity=0.5), "viscosity must lie in"),
        (dict(on_divergence="ignore"), "on_divergence"),
        (dict(spoon_velocity_bounds=((1, 1, 1), (0, 0, 0))), "spoon_velocity_bounds"),
    ],
)
def test_bad_config_raises(kw, match):
    with pytest.raises(ValueError, match=match):
        SPHSimulator2D(SPH2DConfig(**kw))


def test_render_and_time_step(sim):
    sim.reset(params())
    img = sim.render(0, size=64)
    assert img.shape == (64, 64, 3) and img.dtype == torch.uint8
    # CFL: the sound crosses at most cfl smoothing lengths per substep
    c = sim.cfg.max_stiffness ** 0.5
    assert sim.dt * (c + sim.cfg.reference_speed) <= sim.cfg.cfl * sim.h * (1 + 1e-6)
    assert sim.n_substeps * sim.dt == pytest.approx(sim.cfg.control_dt)


def test_viscosity_damps_and_vorticity_confinement_feeds_a_vortex(sim):
    """The per-scene viscosity and vorticity confinement act: the same vortex loses more energy at
    the largest viscosity and keeps more under confinement than in plain water."""
    p = SceneParams2D.default(3, max_balls=3, num_balls=0)
    p.viscosity = torch.tensor([0.0, 0.02, 0.0])
    p.vorticity = torch.tensor([0.0, 0.0, 1.0])
    p.spoon_pose = torch.tensor([[0.5, 0.85, 0.0]] * 3)
    sim.reset(p)
    x, _, m = sim.particles()
    x0, x1, y0, y1 = sim.pool_box()
    centre = torch.tensor([(x0 + x1) / 2, (y0 + y1) / 2])
    rel = x - centre
    swirl = 4.0 * torch.stack([-rel[..., 1], rel[..., 0]], -1) * torch.exp(-(rel**2).sum(-1, keepdim=True) / 0.02)
    vel = sim.vel.to_torch()
    vel[:, : sim.P] = swirl * m[..., None]
    sim.vel.from_torch(vel.contiguous())
    for _ in range(10):
        sim.step(torch.zeros(3, 3))
    _, v, m = sim.particles()
    ke = [(v[b][m[b]] ** 2).sum().item() for b in range(3)]
    assert ke[1] < 0.9 * ke[0], ke
    assert ke[2] > 1.1 * ke[0], ke
