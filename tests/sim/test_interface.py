"""Batched interface of the 2D simulators: resets, determinism, divergence, bad input, clipping.

The tests that take ``solver`` are the contract both 2D solvers keep (``MPMSimulator2D`` and the
drop-in ``SPHSimulator2D``, whose own tests are in ``test_sph_interface.py``); the rest are MPM's."""
from dataclasses import dataclass
from typing import Callable

import pytest
import torch

from torchrl_fluid.sim import (
    MPM2DConfig, MPMSimulator2D, Scene2DConfig, SceneParams2D, SimulationDiverged, SPH2DConfig, SPHSimulator2D,
)

from .helpers import SPH_CFG, sph_params

CFG = dict(resolution=64, batch_size=3, max_balls=4)


@pytest.fixture(scope="module")
def sim():
    return MPMSimulator2D(MPM2DConfig(**CFG))


def params(n=3, **kw):
    p = SceneParams2D.default(n, max_balls=4, num_balls=3, density_ratio=0.8, **kw)
    return p


@dataclass
class Solver:
    """One 2D solver under the shared contract: its simulator, its scene parameters, its particle velocities."""

    sim: object
    params: Callable
    velocity: Callable  # the Taichi field of the water's particle velocities


@pytest.fixture(scope="module", params=["mpm", "sph"])
def solver(request, sim):
    if request.param == "mpm":
        return Solver(sim, params, lambda s: s.v)
    return Solver(SPHSimulator2D(SPH2DConfig(**SPH_CFG)), sph_params, lambda s: s.vel)


def snapshot(sim):
    x, v, _ = sim.particles()
    st = sim.state()
    extra = {"J": sim.particle_J()} if hasattr(sim, "particle_J") else {"rho": sim.particle_density()}
    return {"x": x, "v": v, **extra, **st.to_dict()}


def assert_same(a, b, rows=slice(None)):
    for k in a:
        assert torch.equal(a[k][rows], b[k][rows]), k


def commands(gen, B=3):
    return (torch.rand(B, 3, generator=gen) * 2 - 1) * torch.tensor([50.0, 50.0, 150.0])


def test_state_shapes_and_types(sim):
    sim.reset(params(), generator=torch.Generator().manual_seed(0))
    sim.step(torch.zeros(3, 3))
    st = sim.state()
    B, N, n = 3, 4, 64
    assert st.grid_velocity.shape == (B, 2, n, n)
    assert st.balls.shape == (B, N, 6) and st.ball_mask.shape == (B, N)
    assert st.spoon.shape == (B, 6) and st.spoon_force.shape == (B, 2) and st.spoon_torque.shape == (B,)
    assert st.in_spoon.dtype == torch.bool and st.contacts.shape == (B, N, 3)
    assert st.ball_mask.sum(-1).tolist() == [3, 3, 3]
    assert (st.balls[~st.ball_mask] == 0).all()
    # velocity field holds water motion only where water is
    assert st.grid_velocity[:, :, 40:, :].abs().max() == 0  # above the pool (y > 0.6) is dry


def test_same_seed_same_rollout_other_seed_other_rollout(solver):
    sim = solver.sim
    runs = []
    for seed in (0, 0, 1):
        sim.reset(solver.params(), generator=torch.Generator().manual_seed(seed))
        g = torch.Generator().manual_seed(5)
        for _ in range(6):
            sim.step(commands(g))
        runs.append(snapshot(sim))
    assert_same(runs[0], runs[1])
    assert not torch.equal(runs[0]["balls"], runs[2]["balls"])


def test_partial_reset_changes_only_flagged_scenes(solver):
    sim = solver.sim
    sim.reset(solver.params(), generator=torch.Generator().manual_seed(0))
    g = torch.Generator().manual_seed(3)
    for _ in range(4):
        sim.step(commands(g))
    before = snapshot(sim)
    new = solver.params(1, gravity=20.0)
    sim.reset(new, env_ids=torch.tensor([False, True, False]), generator=torch.Generator().manual_seed(9))
    after = snapshot(sim)
    assert_same(before, after, rows=[0, 2])
    assert not torch.equal(before["x"][1], after["x"][1])
    assert after["time"][1] == 0 and after["time"][0] > 0
    assert sim.params.gravity.tolist() == [40.0, 20.0, 40.0]


def test_reset_restores_a_scene_fully(sim):
    """A scene reset mid-run then stepped equals a fresh run with the same seed."""
    g = torch.Generator().manual_seed(2)
    cmds = [commands(g) for _ in range(6)]
    sim.reset(params(), generator=torch.Generator().manual_seed(4))
    for c in cmds:
        sim.step(c)
    fresh = snapshot(sim)
    sim.reset(params(), generator=torch.Generator().manual_seed(0))
    for c in cmds[:3]:
        sim.step(c)
    sim.reset(params(), generator=torch.Generator().manual_seed(4))
    for c in cmds:
        sim.step(c)
    assert_same(fresh, snapshot(sim))


def test_parameters_change_at_reset_without_recompiling(sim):
    compiled = MPMSimulator2D._step_owned._primal.compiled_kernels  # Taichi's per-instantiation cache
    sim.reset(params(), generator=torch.Generator().manual_seed(0))
    sim.step(torch.zeros(3, 3))
    before = len(compiled)
    p = SceneParams2D.sample(3, generator=torch.Generator().manual_seed(1), max_balls=4, num_balls=2)
    p.spoon_shape[:, 2] = torch.tensor([-0.4, 0.0, 0.4])
    sim.reset(p, generator=torch.Generator().manual_seed(1))
    sim.step(torch.zeros(3, 3))
    assert len(compiled) == before, "new per-scene parameters compiled a new kernel"
    torch.testing.assert_close(sim.params.gravity, p.gravity)
    torch.testing.assert_close(sim.state().spoon_shape, p.spoon_shape)
    assert sim.state().ball_mask.sum(-1).tolist() == [2, 2, 2]


def test_owned_and_atomic_layouts_agree():
    out = []
    for layout in ("owned", "atomic"):
        s = MPMSimulator2D(MPM2DConfig(resolution=64, batch_size=2, max_balls=2, layout=layout))
        s.reset(SceneParams2D.default(2, max_balls=2, num_balls=2, density_ratio=0.7, ball_radius=0.06),
                generator=torch.Generator().manual_seed(0))
        g = torch.Generator().manual_seed(1)
        for _ in range(5):
            s.step(commands(g, 2))
        out.append(s.state())
    torch.testing.assert_close(out[0].balls, out[1].balls, atol=2e-3, rtol=0)
    torch.testing.assert_close(out[0].spoon, out[1].spoon, atol=1e-4, rtol=0)
    torch.testing.assert_close(out[0].fluid_mass, out[1].fluid_mass, rtol=1e-4, atol=0)


def test_divergence_raises_naming_the_scene(solver):
    sim = solver.sim
    sim.reset(solver.params(), generator=torch.Generator().manual_seed(0))
    solver.velocity(sim)[1, 0] = [float("nan"), 0.0]  # poison one particle of scene 1
    with pytest.raises(SimulationDiverged, match=r"scene 1 diverged: .*gravity"):
        sim.step(torch.zeros(3, 3))


def test_divergence_flag_freezes_only_that_scene(solver):
    sim = solver.sim
    sim.cfg.on_divergence = "flag"  # read at every step; sharing the simulator saves a compile
    try:
        sim.reset(solver.params(), generator=torch.Generator().manual_seed(0))
        solver.velocity(sim)[2, 5] = [1e9, 0.0]  # a runaway particle in scene 2
        sim.step(torch.zeros(3, 3))
        sim.step(torch.zeros(3, 3))
        st = sim.state()
        assert st.diverged.tolist() == [False, False, True]
        for v in st.to_dict().values():
            if v.is_floating_point():
                assert torch.isfinite(v).all()
        assert st.time[0] > st.time[2]  # the flagged scene stopped, the others went on
        sim.reset(solver.params(1), env_ids=[2])
        sim.step(torch.zeros(3, 3))
        assert not sim.state().diverged.any()
    finally:
        sim.cfg.on_divergence = "raise"


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("gravity", torch.tensor([40.0, 150.0, 40.0]), r"gravity must lie in \[0.0, 100.0\]"),
        ("gravity", torch.tensor([40.0, float("nan"), 40.0]), "gravity must be finite"),
        ("stiffness", torch.tensor([800.0, 800.0, 3000.0]), "max_stiffness=1000"),
        ("stiffness", torch.tensor([800.0, 10.0, 800.0]), r"stiffness must lie in \[50.0, 5000.0\]"),
        ("density_ratio", torch.full((3, 4), 5.0), r"density_ratio must lie in \[0.2, 3.0\]"),
        ("ball_radius", torch.full((3, 4), 0.5), r"ball_radius must lie in"),
        ("num_balls", torch.tensor([1, 2, 9]), r"num_balls must lie in \[0, 4\]"),
        ("gravity", torch.tensor([40.0, 40.0]), "params describe 2 scenes but 3 scenes are being reset"),
        ("stiffness", torch.tensor([800.0, 800.0]), r"stiffness must have shape \(3,\)"),
        ("density_ratio", torch.full((3, 2), 1.0), r"density_ratio must have shape \(3, 4\)"),
        ("spoon_shape", torch.tensor([[0.2, 0.08, 0.0, 0.15, 0.001]] * 3), "spoon_thickness must lie in"),
        ("spoon_shape", torch.tensor([[0.9, 0.08, 0.0, 0.15, 0.03]] * 3), "spoon_width must lie in"),
        ("ball_position", torch.full((3, 4, 2), -1.0), "ball_position must keep every ball inside"),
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
        (torch.zeros(3, 2), r"shape \(3, 3\)"),
        (torch.zeros(3, 3, dtype=torch.int64), "floating-point"),
        (torch.tensor([[0.0, 0.0, 0.0], [float("nan"), 0, 0], [0, 0, 0]]), r"finite; scenes \[1\]"),
        (torch.tensor([[float("inf"), 0.0, 0.0]] * 3), "finite"),
        ([[0.0] * 3] * 3, "torch.Tensor"),
    ],
)
def test_bad_commands_raise_clear_errors(solver, command, match):
    solver.sim.reset(solver.params())
    with pytest.raises(ValueError, match=match):
        solver.sim.step(command)


def test_commands_are_clipped_to_table9_bounds(solver):
    sim = solver.sim
    sim.reset(solver.params())
    p0 = sim.state(grid=False).spoon.clone()
    sim.step(torch.tensor([[1e6, 0.0, 0.0]] * 3))
    p1 = sim.state(grid=False).spoon
    # velocity after one step is a_max * dt = 50 * 0.012 = 0.6 (below the 4 m/s bound)
    torch.testing.assert_close(p1[:, 3], torch.full((3,), 50.0 * 0.012), atol=1e-4, rtol=0)
    assert (p1[:, 0] > p0[:, 0]).all()


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(resolution=16), r"resolution must be an int in \[32, 1024\]"),
        (dict(resolution=128.0), "resolution must be an int"),
        (dict(batch_size=0), "batch_size must be an int >= 1"),
        (dict(layout="fast"), "layout must be"),
        (dict(water_depth=0.95), r"water_depth must lie in \[0, 0.8\]"),
        (dict(spoon_velocity_bounds=((1, 1, 1), (0, 0, 0))), "spoon_velocity_bounds"),
        (dict(on_divergence="ignore"), "on_divergence"),
        (dict(crowd_relax=1.5), r"crowd_relax must lie in \[0, 1\]; got 1.5"),
        (dict(crowd_tolerance=-0.1), r"crowd_tolerance must lie in \[0, 1\]; got -0.1"),
    ],
)
def test_bad_config_raises(kw, match):
    with pytest.raises(ValueError, match=match):
        MPMSimulator2D(MPM2DConfig(**kw))


def test_bad_env_ids(solver):
    sim = solver.sim
    sim.reset(solver.params())
    with pytest.raises(ValueError, match=r"env_ids must lie in \[0, 2\]"):
        sim.reset(solver.params(1), env_ids=[5])
    with pytest.raises(ValueError, match="3 entries"):
        sim.reset(solver.params(1), env_ids=torch.tensor([True, False]))
    with pytest.raises(ValueError, match="params describe 3 scenes but 1"):
        sim.reset(solver.params(3), env_ids=[0])


@pytest.mark.parametrize("n_steps", [0, -1, 1.5, True])
def test_bad_n_steps_raise_and_leave_the_scenes_untouched(solver, n_steps):
    sim = solver.sim
    sim.reset(solver.params(), generator=torch.Generator().manual_seed(0))
    before = snapshot(sim)
    with pytest.raises(ValueError, match=r"n_steps must be an int >= 1; got"):
        sim.step(torch.zeros(3, 3), n_steps=n_steps)
    assert_same(before, snapshot(sim))

def test_the_shared_config_alone_says_to_use_a_solvers_config():
    """Scene2DConfig validates the shared settings but has no time step of its own: asking for one
    names the solver configs instead of failing deep inside a simulator."""
    cfg = Scene2DConfig(resolution=64).validate()
    assert cfg.dx == 1 / 64 and cfg.reference_speed == 6.0
    with pytest.raises(NotImplementedError, match="use MPM2DConfig or SPH2DConfig"):
        cfg.substep_dt
    assert MPM2DConfig(resolution=64).substep_dt * MPM2DConfig(resolution=64).num_substeps == pytest.approx(0.012)
