"""Batched interface of the 2D SPH simulator beyond the contract it shares with MPM (test_interface.py):
the state and lattice, SPH's own parameters and config, bad input."""
import pytest
import taichi as ti
import torch

from torchrl_fluid.sim import MPM2DConfig, SceneParams2D, SPH2DConfig, SPHSimulator2D, init_taichi
from torchrl_fluid.sim.scene2d import layout
from torchrl_fluid.sim.core.observation import resample_velocity
from torchrl_fluid.sim.sph.boundary import wall_calibration, particle_mass
from torchrl_fluid.sim.sph.kernels import SIGMA_2D, cubic_grad_shape, cubic_shape, cubic_w_torch, lattice_sum

from .helpers import SPH_CFG, sph_params as params


@pytest.fixture(scope="module")
def sim():
    return SPHSimulator2D(SPH2DConfig(**SPH_CFG))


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


def test_kernel_shapes_are_the_spline_and_its_gradient_over_r():
    """The hot loops' unnormalised shapes: W = SIGMA_2D / h^2 shape(q), and (dW/dr) / r = SIGMA_2D / h^4
    grad_shape(q), the latter checked against a central difference of the torch twin of W."""
    init_taichi("cpu")  # the runtime the simulators use (a no-op once one is running)
    h = 1.0 / 64
    r = torch.linspace(0.05, 2.2, 60, dtype=torch.float64) * h
    shape, grad = torch.zeros(60), torch.zeros(60)

    @ti.kernel
    def shapes(q: ti.types.ndarray(), w: ti.types.ndarray(), g: ti.types.ndarray()):
        for i in range(q.shape[0]):
            w[i] = cubic_shape(q[i])
            g[i] = cubic_grad_shape(q[i])

    shapes((r / h).float(), shape, grad)
    torch.testing.assert_close(SIGMA_2D / h**2 * shape.double(), cubic_w_torch(r, h), rtol=1e-5, atol=1e-6 / h**2)
    eps = 1e-6 * h
    dw = (cubic_w_torch(r + eps, h) - cubic_w_torch(r - eps, h)) / (2 * eps)
    torch.testing.assert_close(SIGMA_2D / h**4 * grad.double() * r, dw, rtol=1e-4, atol=1e-3 / h**3)
    assert (shape[r > 2 * h] == 0).all() and (grad[r > 2 * h] == 0).all()


def test_a_partial_reset_sets_the_scene_viscosity(sim):
    """SPH's own per-scene parameters follow a partial reset (the rest of the reset contract is in
    test_interface.py, shared with MPM)."""
    sim.reset(params(), generator=torch.Generator().manual_seed(0))
    sim.step(torch.zeros(3, 3))
    new = params(1, gravity=30.0)
    new.viscosity = torch.tensor([0.01])
    sim.reset(new, env_ids=torch.tensor([False, True, False]), generator=torch.Generator().manual_seed(9))
    assert sim.params.gravity.tolist() == [40.0, 30.0, 40.0]
    torch.testing.assert_close(sim.params.viscosity, torch.tensor([sim.cfg.viscosity, 0.01, sim.cfg.viscosity]))
    assert sim.scene_parameters(1)["viscosity"] == pytest.approx(0.01)
    assert sim.scene_parameters(1)["solver"] == "sph"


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
    "kw, match",
    [
        (dict(resolution=16), r"resolution must be an int in \[32, 1024\]"),
        (dict(batch_size=0), "batch_size must be an int >= 1"),
        (dict(particles_per_cell=3), "particles_per_cell must be 2"),
        (dict(viscosity=0.5), "viscosity must lie in"),
        (dict(on_divergence="ignore"), "on_divergence"),
        (dict(spoon_velocity_bounds=((1, 1, 1), (0, 0, 0))), "spoon_velocity_bounds"),
        (dict(cfl=1.0), r"cfl must lie in \[0.05, 0.8\]"),
        (dict(neighbour_skin=0.0), r"neighbour_skin must lie in \[0.05, 1\]"),
        (dict(per_scene_substeps="yes"), "per_scene_substeps must be True or False"),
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


def test_each_scene_takes_the_largest_substep_its_own_limits_allow(sim):
    """Per-scene time steps: each scene's dt meets its own sound (CFL), force and viscous limits, one
    substep fewer would break one of them, and every scene still advances by one control step."""
    p = params(stiffness=800.0)
    p.stiffness = torch.tensor([500.0, 1000.0, 800.0])
    p.gravity = torch.tensor([30.0, 50.0, 40.0])
    p.viscosity = torch.tensor([0.0, 0.02, 0.004])
    sim.reset(p)
    cfg, h = sim.cfg, sim.h
    n = sim.scene_substeps()
    assert n[1] == sim.n_substeps and n[0] < n[2] < n[1]  # the config's maxima bound the stiffest scene's

    def worst(steps):
        dt = cfg.control_dt / steps.double()
        c = p.stiffness.double().sqrt()
        nu = p.viscosity.double() + cfg.artificial_viscosity * h * c / 8.0
        return torch.stack([dt * (c + cfg.reference_speed) / (cfg.cfl * h),
                            dt / (0.25 * (h / p.gravity.double()).sqrt()),
                            dt / (0.125 * h * h / nu)]).amax(0)  # <= 1: every limit met

    assert (worst(n) <= 1 + 1e-9).all() and (worst(n - 1) > 1).all()
    t0 = sim.state(grid=False).time.clone()
    sim.step(torch.zeros(3, 3))
    torch.testing.assert_close(sim.state(grid=False).time - t0, torch.full((3,), cfg.control_dt), rtol=1e-5, atol=0)
    fixed = SPH2DConfig(**SPH_CFG, per_scene_substeps=False).scene_substeps(p.stiffness, p.gravity, p.viscosity)
    assert (fixed == sim.n_substeps).all()


def test_neighbour_lists_hold_every_pair_within_the_support_until_rebuilt(sim):
    """The Verlet lists: built from everything within 2h + skin, and, while nothing has moved half a skin
    (water) or the water plus the body a whole skin, every pair within 2h is in them, and once either has,
    the next substep rebuilds them; under a fast spoon that happens, though far less often than every
    substep."""
    sim.reset(params(), generator=torch.Generator().manual_seed(1))
    gen = torch.Generator().manual_seed(1)
    P, B0, two_h, skin = sim.P, sim.BALL0, sim.support, sim.skin
    checked = stale_seen = 0
    for t in range(12):
        sim.step((torch.rand(3, 3, generator=gen) * 2 - 1) * torch.tensor([50.0, 50.0, 150.0]))
        pos, live = sim.pos.to_torch(), sim.live.to_torch() == 1
        ref = sim.pos_ref.to_torch()
        cand, n_cand = sim.cand.to_torch(), sim.n_cand.to_torch()
        bcand, n_bcand = sim.bcand.to_torch(), sim.n_bcand.to_torch()
        n_part = sim.n_part.to_torch()
        mw, mb = (f.to_torch().view(torch.float32).sqrt() for f in (sim.moved_water, sim.moved_body))
        for b in range(3):
            slots = torch.arange(sim.T)
            others = (slots < n_part[b]) | (live[b] & (slots >= P))  # water and live boundary particles
            idx = torch.nonzero(others).squeeze(1)
            lists = [set(cand[b, i, : n_cand[b, i]].tolist()) for i in range(int(n_part[b]))]
            # at build time: exactly the particles within 2h + skin
            d_ref = torch.cdist(ref[b, : int(n_part[b])].double(), ref[b, idx].double())
            for i in range(0, int(n_part[b]), 7):
                built = set(idx[(d_ref[i] < two_h + skin) & (idx != i)].tolist())
                assert lists[i] == built, (b, i)
            if max(2 * mw[b], mw[b] + mb[b]) < skin:  # not stale: every pair within 2h is listed
                d = torch.cdist(pos[b, : int(n_part[b])].double(), pos[b, idx].double())
                for i in range(int(n_part[b])):
                    near = set(idx[(d[i] < two_h) & (idx != i)].tolist())
                    assert near <= lists[i], (b, i, near - lists[i])
                bodies = torch.nonzero(live[b, B0:]).squeeze(1)
                db = torch.cdist(pos[b, B0 + bodies].double(), pos[b, : int(n_part[b])].double())
                for r, j in enumerate(bodies.tolist()):
                    near = set(torch.nonzero(db[r] < two_h).squeeze(1).tolist())
                    assert near <= set(bcand[b, j, : n_bcand[b, j]].tolist()), (b, j)
                checked += 1
        # and once they might miss a pair, the next substep rebuilds them (it may also for the bodies' move
        # at its start): checked over single substeps
        for _ in range(10):
            mw, mb = (f.to_torch().view(torch.float32).sqrt() for f in (sim.moved_water, sim.moved_body))
            stale = torch.maximum(2 * mw, mw + mb) >= skin
            before = sim.builds.to_torch()
            sim._k_substep(0)
            rebuilt = sim.builds.to_torch() - before
            assert (rebuilt >= stale.int()).all() and (rebuilt <= 1).all(), (t, stale, rebuilt)
            stale_seen += int(stale.sum())
    builds = sim.builds.to_torch()
    assert checked >= 6 and stale_seen >= 1
    assert (builds > 2).all() and (builds < 12 * (sim.n_substeps + 10) / 4).all(), builds
