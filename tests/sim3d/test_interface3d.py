"""Batched interface of the 3D simulator: shapes, determinism, partial resets, divergence, bad input,
command clipping, and the atomic layout against the owned one."""
import math

import pytest
import torch

from torchrl_fluid.sim import (
    MPM3DConfig, MPMSimulator3D, SceneParams3D, SimulationDiverged, TABLE10_ACCELERATION_BOUNDS,
)
from torchrl_fluid.sim.core.runtime import generation

from .helpers3d import tank_config


def _tank_params(n=2, **kw):
    kw.setdefault("density_ratio", 0.7)
    return SceneParams3D.default(n, max_balls=1, num_balls=1, ball_radius=0.07, **kw)


def _snapshot(sim):
    x, v, _ = sim.particles()
    return {"x": x, "v": v, "J": sim.particle_J(), **sim.state().to_dict()}


def test_state_shapes_and_types(tank):
    sim = tank
    sim.reset(_tank_params(), generator=torch.Generator().manual_seed(0))
    sim.step(torch.zeros(2, 0, 4))
    st = sim.state()
    assert st.balls.shape == (2, 1, 13) and st.ball_mask.tolist() == [[True], [True]]
    assert torch.allclose(st.balls[..., 3:7].norm(dim=-1), torch.ones(2, 1))  # unit quaternions
    assert st.spouts.shape == (2, 0, 7) and st.key_hits.shape == (2, 0, 1)
    assert st.grid_velocity.shape == (2, 3, 16, 16, 16) and st.grid_velocity.dtype == torch.float32
    assert st.contacts.shape == (2, 1, 5) and st.contacts.dtype == torch.bool
    assert st.particle_count.dtype == torch.int64 and float(st.time[0]) == pytest.approx(0.004)
    # the velocity grid holds water motion only where water is: the top of the tank is dry
    assert st.grid_velocity[:, :, :, 10:, :].abs().max() == 0


def test_same_seed_same_rollout_other_seed_other_layout(tank):
    sim = tank
    runs = []
    for seed in (0, 0, 1):
        sim.reset(_tank_params(), generator=torch.Generator().manual_seed(seed))
        sim.step(torch.zeros(2, 0, 4), n_steps=5)
        runs.append(_snapshot(sim))
    for k in runs[0]:
        assert torch.equal(runs[0][k], runs[1][k]), k
    assert not torch.equal(runs[0]["balls"], runs[2]["balls"])


def test_partial_reset_changes_only_the_named_scene(tank):
    sim = tank
    sim.reset(_tank_params(), generator=torch.Generator().manual_seed(0))
    sim.step(torch.zeros(2, 0, 4), n_steps=3)
    before = _snapshot(sim)
    sim.reset(_tank_params(1, gravity=5.0), env_ids=torch.tensor([False, True]), generator=torch.Generator().manual_seed(3))
    after = _snapshot(sim)
    for k in before:
        assert torch.equal(before[k][0], after[k][0]), k
    assert after["time"][1] == 0 and after["time"][0] > 0
    assert sim.params.gravity.tolist() == [10.0, 5.0]
    # a scene reset mid-run then stepped equals a fresh run from the same layout
    layout = sim.params.ball_position.clone()
    sim.step(torch.zeros(2, 0, 4), n_steps=2)
    mid = _snapshot(sim)
    sim.reset(_tank_params(2, gravity=5.0).replace(ball_position=layout))
    sim.step(torch.zeros(2, 0, 4), n_steps=2)
    fresh = _snapshot(sim)
    assert torch.equal(mid["x"][1], fresh["x"][1]) and torch.equal(mid["balls"][1], fresh["balls"][1])


def test_a_paused_scene_keeps_its_state_while_the_other_steps_and_reset_resumes_it(tank):
    """The 3D simulator pauses as the 2D ones do (shared batching.BatchedScenes): a pool or an env
    can hold scenes still without stepping them."""
    sim = tank
    sim.reset(_tank_params(), generator=torch.Generator().manual_seed(0))
    sim.step(torch.zeros(2, 0, 4), n_steps=2)
    before = _snapshot(sim)
    sim.pause([1])
    sim.step(torch.zeros(2, 0, 4), n_steps=3)
    after = _snapshot(sim)
    for k in before:
        assert torch.equal(before[k][1], after[k][1]), k
    assert after["time"][0] > before["time"][0] and not torch.equal(before["x"][0], after["x"][0])
    sim.reset(_tank_params(1), env_ids=[1], generator=torch.Generator().manual_seed(0))
    sim.step(torch.zeros(2, 0, 4), n_steps=1)
    assert float(sim.state().time[1]) == pytest.approx(sim.cfg.control_dt)


def test_divergence_raises_or_flags_and_freezes_only_that_scene(tank):
    sim = tank
    p = _tank_params()
    sim.reset(p, generator=torch.Generator().manual_seed(0))
    p.ball_position = sim.params.ball_position.clone()
    p.ball_velocity = torch.zeros(2, 1, 3)
    p.ball_velocity[1, 0, 0] = 1e4  # a runaway ball: far above dx/dt
    sim.reset(p)
    with pytest.raises(SimulationDiverged, match=r"scene 1 diverged: .*Parameters: .*'gravity'"):
        sim.step(torch.zeros(2, 0, 4))
    sim.reset(p)
    sim.cfg.on_divergence = "flag"  # read in Python only: no recompilation
    try:
        sim.step(torch.zeros(2, 0, 4), n_steps=3)
        st = sim.state()
        assert st.diverged.tolist() == [False, True]
        assert (st.balls[1] == 0).all() and (st.grid_velocity[1] == 0).all() and st.time[1] == 0
        assert st.time[0] == pytest.approx(0.012)  # the healthy scene goes on
        sim.reset(_tank_params(1), env_ids=[1])  # reset revives it
        sim.step(torch.zeros(2, 0, 4))
        assert not sim.state(grid=False).diverged.any()
    finally:
        sim.cfg.on_divergence = "raise"


@pytest.mark.parametrize("field, value, match", [
    ("gravity", torch.tensor([10.0, -1.0]), r"gravity must lie in \[0.0, 50.0\]"),
    ("gravity", torch.tensor([10.0, 30.0]), r"gravity must be <= the simulator's max_gravity=20.0"),
    ("stiffness", torch.tensor([400.0, 900.0]), r"stiffness must be <= the simulator's max_stiffness=500.0"),
    ("jet_speed", torch.tensor([4.0, 20.0]), r"jet_speed must lie in \[0.5, 12.0\]"),
    ("density_ratio", torch.tensor([[0.7], [5.0]]), r"density_ratio must lie in \[0.1, 3.0\]"),
    ("ball_radius", torch.tensor([[0.07], [0.01]]), r"ball_radius must lie in \[0.0375, 0.2\]"),
    ("num_balls", torch.tensor([1, 2]), r"num_balls must lie in \[0, 1\]"),
    ("density_ratio", torch.ones(2, 3), r"density_ratio must have shape \(2, 1\)"),
    ("ball_position", torch.tensor([[[0.2, 0.2, 0.2]], [[0.01, 0.2, 0.2]]]), r"ball_position must keep every ball inside the walls"),
    ("ball_velocity", torch.full((2, 1, 3), float("nan")), r"ball_velocity must be finite"),
    ("cuboid", torch.tensor([[0.1, 0.1, 0.1, 0.05, 0.3, 0.3]] * 2), r"cuboid rows must be \(x0, y0, z0, x1, y1, z1\)"),
])
def test_bad_parameters_raise_clear_errors(tank, field, value, match):
    p = _tank_params()
    setattr(p, field, value)
    with pytest.raises(ValueError, match=match):
        tank.reset(p)


@pytest.mark.parametrize("command, match", [
    (torch.zeros(2, 1, 4), r"command must have shape \(2, 0, 4\)"),
    (torch.zeros(2, 0, 4, dtype=torch.int64), "floating-point"),
    ([[0.0]], "must be a torch.Tensor"),
])
def test_bad_commands_raise_clear_errors(tank, command, match):
    tank.reset(_tank_params())
    with pytest.raises(ValueError, match=match):
        tank.step(command)


def test_bad_calls_raise_clear_errors(tank):
    tank.reset(_tank_params())
    with pytest.raises(ValueError, match="n_steps must be an int >= 1"):
        tank.step(torch.zeros(2, 0, 4), n_steps=0)
    with pytest.raises(ValueError, match="params must be a SceneParams3D"):
        tank.reset({"gravity": 1.0})
    with pytest.raises(ValueError, match="params describe 2 scenes but 1 scenes are being reset"):
        tank.reset(_tank_params(2), env_ids=[0])
    with pytest.raises(ValueError, match=r"env_ids must lie in \[0, 1\]"):
        tank.reset(_tank_params(1), env_ids=[2])
    with pytest.raises(ValueError, match="a bool env_ids mask must have 2 entries"):
        tank.reset(_tank_params(1), env_ids=torch.tensor([True, False, False]))
    with pytest.raises(ValueError, match="env_ids must not repeat"):
        tank.reset(_tank_params(2), env_ids=[1, 1])


@pytest.mark.parametrize("kw, match", [
    (dict(resolution=7), r"resolution \(cells along x\) must be an int in \[8, 512\]"),
    (dict(resolution=82), r"domain side y=0.96 must be a whole number"),
    (dict(layout="gpu"), "layout must be 'auto', 'owned' or 'atomic'"),
    (dict(max_stiffness=1e5), r"max_stiffness must lie in \[50.0, 5000.0\]"),
    (dict(spout_position_bounds=((0.0, 0.1, 1.0), (1.4, 0.54, 2.2))), "spout_position_bounds must keep the nozzles inside the walls"),
    (dict(strainer_height=2.0), "strainer_height must lie inside the walls"),
    (dict(water_box=((0.1, 0.1, 0.1), (0.05, 0.3, 0.3))), "water_box must lie inside the walls"),
    (dict(on_divergence="ignore"), "on_divergence must be 'raise' or 'flag'"),
    (dict(spout_height=0.01), r"spout_height must lie in"),
])
def test_bad_config_raises(kw, match):
    with pytest.raises(ValueError, match=match):
        MPM3DConfig(**kw).validate()


def test_step_before_reset_raises():
    sim = MPMSimulator3D.__new__(MPMSimulator3D)  # no fields: nothing to compile for a check made before any kernel
    sim._generation = generation()
    sim._has_reset = False
    with pytest.raises(RuntimeError, match="call reset"):
        sim.step(torch.zeros(1, 2, 4))


def test_commands_are_clipped_to_table10_bounds(scene_sim):
    sim = scene_sim
    sim.reset(SceneParams3D.default(2, max_balls=3, num_balls=0))
    cmd = torch.zeros(2, 2, 4)
    cmd[0, 0, :3] = torch.tensor([1e6, -1e6, 1e6])
    cmd[0, :, 3] = torch.tensor([5.0, -1.0])  # flux clipped to [0, 1]
    cmd[1, 0, :3] = torch.tensor([100.0, 0.0, 0.0])
    sim.step(cmd)
    st = sim.state(grid=False)
    hi = torch.tensor(TABLE10_ACCELERATION_BOUNDS[1])
    dt = sim.cfg.control_dt
    assert torch.allclose(st.spouts[0, 0, 3:6], torch.tensor([hi[0], -hi[1], hi[2]]) * dt, rtol=1e-4)
    assert st.spouts[0, :, 6].tolist() == [1.0, 0.0]
    assert float(st.spouts[1, 0, 3]) == pytest.approx(100.0 * dt, rel=1e-4)
    # velocity and pose bounds hold however long the push lasts
    sim.step(cmd, n_steps=40)
    st = sim.state(grid=False)
    assert st.spouts[..., 3:6].abs().max() <= 20.0 + 1e-4
    plo, phi = (torch.tensor(b) for b in sim.cfg.position_bounds)
    assert ((st.spouts[..., :3] >= plo - 1e-5) & (st.spouts[..., :3] <= phi + 1e-5)).all()
    assert float(st.spouts[0, 0, 0]) == pytest.approx(phi[0].item(), abs=1e-5)
    assert st.emitted[0] > 0 and torch.allclose(st.spout_direction.norm(dim=-1), torch.ones(2, 2))
    with pytest.raises(ValueError, match=r"command must be finite; scenes \[1\]"):
        bad = torch.zeros(2, 2, 4)
        bad[1, 1, 2] = math.inf
        sim.step(bad)


def test_atomic_layout_agrees_with_owned(tank):
    atomic = MPMSimulator3D(tank_config(layout="atomic"))
    assert atomic.layout == "atomic" and tank.layout == "owned"
    p = _tank_params(density_ratio=0.6)
    for sim in (tank, atomic):
        sim.reset(p, generator=torch.Generator().manual_seed(4))
        sim.step(torch.zeros(2, 0, 4), n_steps=10)
    a, o = atomic.state(), tank.state()
    assert torch.equal(a.particle_count, o.particle_count)
    assert torch.allclose(a.balls, o.balls, atol=1e-4)
    assert torch.allclose(a.fluid_mass, o.fluid_mass, rtol=1e-5)
    xa, _, _ = atomic.particles()
    xo, _, _ = tank.particles()
    assert (xa - xo).abs().max() < 1e-4


def test_sample_keeps_a_fixed_parameter_fixed_whatever_the_ranges():
    g = torch.Generator().manual_seed(0)
    p = SceneParams3D.sample(16, generator=g, gravity=9.0, density_ratio=0.7)  # the default ranges name both
    assert torch.equal(p.gravity, torch.full((16,), 9.0))
    assert torch.allclose(p.density_ratio, torch.full_like(p.density_ratio, 0.7))
    assert p.stiffness.std() > 0  # what is not fixed is still drawn
