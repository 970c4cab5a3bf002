"""Where balls of the scenes' own size float, against Archimedes, per solver and resolution.

For each solver, resolution and start, one simulator of one scene per density
ratio: a ball of the default radius (0.03) released at rest with its centre on
the still-water line ("surface"), dropped from 0.1 above it ("above") or two
radii below it ("below"), the spoon parked out of the water, zero commands
(gravity 30, stiffness 800). Prints the mean submerged fraction over the last steps against
the density ratio (Archimedes: they are equal), and the largest error per row.
Each row also prints the largest standard deviation of a fraction over the
measured steps (a ball that has not settled shows a large one) and the water's
kinetic energy per scene every ``--energy-every`` steps (a settling tank's
falls). The last line is one JSON object: ``fractions``, ``max_abs_error``,
``max_spread`` and ``kinetic_energy`` (step -> per scene) per solver,
resolution and start (keys like ``mpm128_above``).

    python benchmarks/buoyancy2d.py                      # MPM at 64, 128, 192; SPH at 64, 96
    python benchmarks/buoyancy2d.py --solvers mpm --resolutions 64 128 --steps 400 --measure 150
"""
from __future__ import annotations

import argparse
import json
import os
import time

from torchrl_fluid.sim import MPM2DConfig, MPMSimulator2D, SPH2DConfig, SPHSimulator2D, init_taichi
from torchrl_fluid.sim.scene2d.floating import STARTS, floating_equilibrium

DEFAULT_RESOLUTIONS = {"mpm": [64, 128, 192], "sph": [64, 96]}


def simulator(solver: str, resolution: int, scenes: int, water_depth: float):
    make = {"mpm": (MPMSimulator2D, MPM2DConfig), "sph": (SPHSimulator2D, SPH2DConfig)}[solver]
    return make[0](make[1](resolution=resolution, batch_size=scenes, max_balls=1, water_depth=water_depth))


def measure(sim, solver: str, resolution: int, ratios: list[float], radius: float, steps: int, measure_steps: int,
            start: str, energy_every: int = 100):
    t = time.perf_counter()
    result = floating_equilibrium(sim, ratios, radius=radius, steps=steps, measure=measure_steps, start=start,
                                  energy_every=energy_every)
    seconds = time.perf_counter() - t
    cells = radius * resolution
    row = "  ".join(f"{f:.3f}" for f in result.fractions.tolist())
    print(f"{solver:<4s} {resolution:>4d}^2 {start:<8s} (radius {cells:.1f} cells)  {row}"
          f"   max |error| {result.max_abs_error:.3f}"
          f"   largest spread {result.spread.max().item():.3f}   ({seconds:.0f} s)", flush=True)
    if result.energy is not None:
        # the water's kinetic energy per scene after each read step: a settling tank's falls
        trace = "  ".join(f"{t}: " + " ".join(f"{e:.1e}" for e in row.tolist())
                          for t, row in zip(result.energy_steps, result.energy))
        print(f"     water kinetic energy after step {trace}", flush=True)
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--solvers", nargs="+", default=["mpm", "sph"], choices=["mpm", "sph"])
    ap.add_argument("--resolutions", type=int, nargs="+", default=None,
                    help="default: MPM at 64 128 192, SPH at 64 96")
    ap.add_argument("--ratios", type=float, nargs="+", default=[0.3, 0.5, 0.7, 0.8, 0.9])
    ap.add_argument("--radius", type=float, default=0.03, help="ball radius in tank units (the scenes' default 0.03)")
    ap.add_argument("--steps", type=int, default=300, help="control steps per run")
    ap.add_argument("--measure", type=int, default=150, help="the last control steps the fraction is averaged over")
    ap.add_argument("--starts", nargs="+", default=["surface", "above", "below"], choices=list(STARTS),
                    help="where each ball starts: on the still-water line, dropped from 0.1 above, 2 radii below")
    ap.add_argument("--water-depth", type=float, default=0.3, help="the initial pool's depth (the scenes' 0.3)")
    ap.add_argument("--energy-every", type=int, default=100,
                    help="print the water's kinetic energy every this many control steps (0: never)")
    args = ap.parse_args()
    init_taichi("cpu")
    print(f"machine: {os.cpu_count()} cores; radius {args.radius}; {args.steps} steps, the last {args.measure} "
          f"measured; water depth {args.water_depth}", flush=True)
    print("submerged fraction at density ratio " + "  ".join(f"{r:.3f}" for r in args.ratios), flush=True)
    fractions, errors, spreads, energies = {}, {}, {}, {}
    for solver in args.solvers:
        for res in args.resolutions or DEFAULT_RESOLUTIONS[solver]:
            sim = simulator(solver, res, len(args.ratios), args.water_depth)
            for start in args.starts:
                result = measure(sim, solver, res, args.ratios, args.radius, args.steps, args.measure, start,
                                 args.energy_every)
                key = f"{solver}{res}_{start}"
                fractions[key] = [round(f, 4) for f in result.fractions.tolist()]
                errors[key] = round(result.max_abs_error, 4)
                spreads[key] = round(result.spread.max().item(), 4)
                if result.energy is not None:
                    energies[key] = {t: [float(f"{e:.3g}") for e in row.tolist()]
                                     for t, row in zip(result.energy_steps, result.energy)}
    print(json.dumps({"ratios": args.ratios, "radius": args.radius, "steps": args.steps, "measure": args.measure,
                      "water_depth": args.water_depth, "starts": args.starts, "fractions": fractions,
                      "max_abs_error": errors,
                      "max_spread": spreads, "kinetic_energy": energies}))


if __name__ == "__main__":
    main()
