"""Archimedes at the scenes' own ball size on 2D MPM: the error shrinks with resolution and is small at 128^2+.

A ball of density ratio r (radius 0.03, the scenes' default: 1.9 cells at 64^2, 3.8 at 128^2, 5.8 at 192^2)
released at rest with its centre on the still-water line must float with the fraction r of its disc under
water. The pool is 0.12 deep instead of the scenes' 0.3, which cuts the particles and this test's time by 2.5:
a floating ball reaches at most 0.054 below the surface, so the floor stays 4 cells or more below it.
"""

import math

import torch

from torchrl_fluid.sim import MPM2DConfig, MPMSimulator2D
from torchrl_fluid.sim.scene2d.floating import floating_equilibrium

#: density ratios per resolution: 192^2 costs most, so it tests the two ends of the range
RATIOS = {64: (0.3, 0.5, 0.7, 0.9), 128: (0.3, 0.5, 0.7, 0.9), 192: (0.3, 0.9)}
DEPTH = 0.12


def test_floating_equilibrium_converges_to_archimedes_as_the_grid_refines():
    """Submerged fraction against the density ratio at 64^2, 128^2 and 192^2 (100 steps, the last 40 read).

    Measured here: largest errors 0.038, 0.029, 0.013 (spreads at most 0.015, 0.039, 0.040); the benchmark's
    150 steps, the last 50 read, give 0.036, 0.028, 0.012.

    The benchmark's longer runs: ``python benchmarks/buoyancy2d.py --solvers mpm --starts surface
    --ratios 0.3 0.5 0.7 0.9 --water-depth 0.12 --steps 150 --measure 50`` (docs/simulator.md).
    """
    errors, fractions = {}, {}
    for resolution, ratios in RATIOS.items():
        sim = MPMSimulator2D(MPM2DConfig(resolution=resolution, batch_size=len(ratios), max_balls=1,
                                         water_depth=DEPTH))
        result = floating_equilibrium(sim, ratios, steps=100, measure=40,
                                      energy_every=50 if resolution == 64 else 0)
        assert bool(torch.isfinite(result.fractions).all()), (resolution, result.fractions)
        assert bool((result.spread < 0.05).all()), f"not settled at {resolution}^2: {result.spread.tolist()}"
        if resolution == 64:
            # the water's kinetic energy, read every 50 steps: a tank that starts hydrostatic can hold no more
            # than the ball released settling (its weight over at most a radius of travel)
            assert result.energy_steps == (50, 100) and result.energy.shape == (2, len(ratios))
            released = result.ratios * math.pi * 0.03**2 * 30.0 * 0.03
            assert bool(((result.energy >= 0) & (result.energy < released)).all()), (result.energy, released)
        else:
            assert result.energy is None and result.energy_steps == ()
        errors[resolution] = result.max_abs_error
        fractions[resolution] = [round(f, 3) for f in result.fractions.tolist()]
    assert errors[64] < 0.1, fractions
    assert errors[128] < 0.08 and errors[192] < 0.08, fractions
    assert errors[64] > errors[128] > errors[192], ("the error does not shrink as the grid refines", fractions)
