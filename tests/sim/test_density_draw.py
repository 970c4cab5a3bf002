"""How the density ratio is drawn: per ball or per simulator, in ball/water or in the paper's water/ball."""
from __future__ import annotations

import pytest
import torch

import torchrl_fluid
from torchrl_fluid.envs import SimulatorDistribution
from torchrl_fluid.sim import PAPER_TRAIN_RANGES, SceneParams2D

PAPER_LITERAL = {**{k: v for k, v in PAPER_TRAIN_RANGES.items() if k != "density_ratio"},
                 "fluid_solid_density": (0.8, 1.6)}


def draw(n=4000, **kw):
    return SceneParams2D.sample(n, generator=torch.Generator().manual_seed(0), max_balls=6, num_balls=6, **kw)


def test_default_draw_is_per_ball_uniform_in_ball_over_water():
    rho = draw().density_ratio
    assert rho.min() >= 0.625 and rho.max() <= 1.25
    assert (rho.std(dim=1) > 0).all()  # the balls of a scene differ
    sinks = (rho > 1.0).float().mean().item()
    assert abs(sinks - 0.4) < 0.02  # (1.25 - 1) / (1.25 - 0.625)


def test_fluid_solid_density_per_simulator_is_the_papers_literal_reading():
    rho = draw(ranges=PAPER_LITERAL, density_per="simulator").density_ratio
    assert torch.equal(rho, rho[:, :1].expand_as(rho))  # one value per scene, shared by its balls
    water_over_ball = 1.0 / rho[:, 0]
    assert water_over_ball.min() >= 0.8 - 1e-6 and water_over_ball.max() <= 1.6 + 1e-6
    # uniform in water/ball: a quarter of the scenes (0.8-1.0 of 0.8-1.6) have balls heavier than water
    sinks = (rho[:, 0] > 1.0).float().mean().item()
    assert abs(sinks - 0.25) < 0.03
    # and the draw is uniform in the paper's quantity, not in ours: its mean is the range's middle
    assert abs(water_over_ball.mean().item() - 1.2) < 0.02


def test_per_simulator_with_ball_over_water_range():
    rho = draw(ranges={"density_ratio": (0.5, 0.9)}, density_per="simulator").density_ratio
    assert torch.equal(rho, rho[:, :1].expand_as(rho)) and rho.min() >= 0.5 and rho.max() <= 0.9


@pytest.mark.parametrize("kw, match", [
    (dict(ranges={"density_ratio": (0.6, 1.2), "fluid_solid_density": (0.8, 1.6)}), "not both"),
    (dict(density_per="episode"), "density_per must be one of"),
    (dict(ranges={"fluid_solid_density": (0.0, 1.6)}), "must be positive"),
])
def test_bad_density_draws_raise_clear_errors(kw, match):
    with pytest.raises(ValueError, match=match):
        draw(n=4, **kw)


@pytest.mark.parametrize("cfg, match", [
    (dict(ranges={"density_ratio": (0.6, 1.2), "fluid_solid_density": (0.8, 1.6)}), "not both"),
    (dict(density_per="per_ball"), "density_per must be one of"),
    (dict(ranges={"fluid_solid_density": (0.1, 1.6)}), "valid range"),
])
def test_distribution_validates_the_density_draw(cfg, match):
    with pytest.raises(ValueError, match=match):
        SimulatorDistribution.from_config(cfg)


def test_env_draws_one_density_ratio_per_episode_for_all_its_balls():
    env = torchrl_fluid.make_env("TargetedScoop2D", batch_size=4, seed=3, num_bad=4, obs_grid=(32, 32),
                                 distribution={"resolutions": [64], "ranges": PAPER_LITERAL, "density_per": "simulator"})
    td = env.reset()
    rho = td.get(("sim_params", "density_ratio"))
    mask = td.get("ball_mask").bool()
    for k in range(4):
        present = rho[k][mask[k]]
        assert torch.allclose(present, present[0].expand_as(present))
        assert 1 / 1.6 - 1e-6 <= present[0] <= 1 / 0.8 + 1e-6


def test_a_fixed_parameter_is_not_drawn_whatever_the_ranges():
    # fixed means fixed: the default ranges (and the literal reading's) name gravity, the density and
    # the spoon's shear, yet a value given in `fixed` is what every scene gets
    shape = (0.25, 0.08, 0.1, 0.15, 0.025)
    for ranges in (None, PAPER_LITERAL):
        p = draw(n=64, ranges=ranges, density_per="simulator", gravity=40.0, density_ratio=0.9, spoon_shape=shape)
        assert torch.equal(p.gravity, torch.full((64,), 40.0))
        assert torch.allclose(p.density_ratio, torch.full((64, 6), 0.9))  # also stops fluid_solid_density
        assert torch.allclose(p.spoon_shape, torch.tensor(shape).expand(64, 5))  # and every spoon_* range
        assert p.stiffness.min() >= 500.0 and p.stiffness.std() > 0  # what is not fixed is still drawn

