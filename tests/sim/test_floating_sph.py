"""Archimedes at the scenes' own ball size on 2D SPH: within 0.08 of the density ratio, better on a finer lattice.

The same protocol as ``test_floating_mpm.py`` (radius 0.03, released on the still-water line, a 0.12 pool) at
the sizes SPH's cost allows in the suite: 32^2 (1.0 particle cell of radius) and 48^2 (1.4). Measured with
``python benchmarks/buoyancy2d.py --solvers sph --resolutions 32 48 64 96 --starts surface --ratios 0.3 0.5
0.7 0.9 --water-depth 0.12 --steps 100 --measure 40``: largest errors 0.045, 0.018, 0.020, 0.013.
"""

import torch

from torchrl_fluid.sim import SPH2DConfig, SPHSimulator2D
from torchrl_fluid.sim.scene2d.floating import floating_equilibrium

RATIOS = (0.3, 0.5, 0.7, 0.9)


def test_floating_equilibrium_within_archimedes_and_better_on_the_finer_lattice():
    errors, fractions = {}, {}
    for resolution in (32, 48):
        sim = SPHSimulator2D(SPH2DConfig(resolution=resolution, batch_size=len(RATIOS), max_balls=1,
                                         water_depth=0.12))
        result = floating_equilibrium(sim, RATIOS, steps=100, measure=40, energy_every=0)
        assert bool(torch.isfinite(result.fractions).all()), (resolution, result.fractions)
        assert bool((result.spread < 0.05).all()), f"not settled at {resolution}^2: {result.spread.tolist()}"
        errors[resolution] = result.max_abs_error
        fractions[resolution] = [round(f, 3) for f in result.fractions.tolist()]
    assert errors[32] < 0.08 and errors[48] < 0.08, fractions
    assert errors[48] < errors[32], ("no better at 48^2 than at 32^2", fractions)
