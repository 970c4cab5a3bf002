"""Does the 2D MPM water gain energy? A kicked tank's kinetic energy against the energy put in.

One scene per resolution: the hydrostatic pool of the scenes (no ball, the spoon parked out of the
water), and at the start a disc of water just under the surface is given a downward velocity
(``--kick``, m/s). That is the only energy put in (the pool starts at rest at its minimum of
potential and elastic energy), so neither the water's kinetic energy nor its whole mechanical
energy above the pool at rest (kinetic + m g y + the elastic energy of its pressure) may exceed it:
a ratio above 1 is energy the solver made; an inviscid solver's numerical dissipation lowers the
whole, and a whole far below 0 is potential energy freed by water that lost volume.
Prints both ratios every ``--every`` control steps and the kinetic one's largest value per
resolution; the last line is one JSON object (``energy_in``, ``kinetic_over_input`` and
``total_over_input`` per resolution, step -> ratio, and ``max_over_input``).

    python benchmarks/energy2d.py                                  # 64^2 and 128^2, 400 steps
    python benchmarks/energy2d.py --resolutions 128 --cfl 0.25     # the same with half the time step
"""
from __future__ import annotations

import argparse
import json
import os
import time

import torch

from torchrl_fluid.sim import MPM2DConfig, MPMSimulator2D, SceneParams2D, init_taichi
from torchrl_fluid.sim.scene2d.energy import kick_water_disc, water_kinetic_energy, water_mechanical_energy
from torchrl_fluid.sim.scene2d.floating import PARKED_SPOON


def kicked_tank(resolution: int, kick: float, radius: float, cfl: float, gravity: float, stiffness: float,
                crowd_relax: float):
    """A reset one-scene simulator whose water disc below the surface moves down at ``kick``; the energy that put
    in, and the mechanical energy of the pool at rest before it."""
    sim = MPMSimulator2D(MPM2DConfig(resolution=resolution, batch_size=1, max_balls=1, cfl=cfl,
                                     crowd_relax=crowd_relax))
    params = SceneParams2D.default(1, max_balls=1, num_balls=0, gravity=gravity, stiffness=stiffness)
    params.spoon_pose = torch.tensor([PARKED_SPOON])
    sim.reset(params)
    rest = water_mechanical_energy(sim, gravity, stiffness)[0].item()  # the pool at rest, before the kick
    return sim, kick_water_disc(sim, kick, radius)[0].item(), rest


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolutions", type=int, nargs="+", default=[64, 128])
    ap.add_argument("--steps", type=int, default=400, help="control steps")
    ap.add_argument("--every", type=int, default=50, help="read the energy every this many control steps")
    ap.add_argument("--kick", type=float, default=1.0, help="the disc's downward speed (m/s)")
    ap.add_argument("--radius", type=float, default=0.06, help="the kicked disc's radius (its top at the surface)")
    ap.add_argument("--cfl", type=float, default=0.5, help="the solver's Courant number (the scenes' 0.5)")
    ap.add_argument("--crowd-relax", type=float, default=MPM2DConfig.crowd_relax,
                    help="the solver's crowding relaxation per substep (0: J from the divergence alone)")
    ap.add_argument("--gravity", type=float, default=30.0)
    ap.add_argument("--stiffness", type=float, default=800.0)
    args = ap.parse_args()
    init_taichi("cpu")
    print(f"machine: {os.cpu_count()} cores; kick {args.kick} m/s on a disc of radius {args.radius}; "
          f"gravity {args.gravity}, stiffness {args.stiffness}, cfl {args.cfl}, crowd_relax {args.crowd_relax}",
          flush=True)
    energy_in, ratios, totals, largest = {}, {}, {}, {}
    for res in args.resolutions:
        t0 = time.perf_counter()
        sim, e0, rest = kicked_tank(res, args.kick, args.radius, args.cfl, args.gravity, args.stiffness,
                                     args.crowd_relax)
        trace, total = {}, {}
        for t in range(args.steps):
            sim.step(torch.zeros(1, 3))
            if (t + 1) % args.every == 0:
                kinetic = water_kinetic_energy(sim)[0].item()
                whole = water_mechanical_energy(sim, args.gravity, args.stiffness)[0].item()
                trace[t + 1], total[t + 1] = kinetic / e0, (whole - rest) / e0
        energy_in[res] = e0
        ratios[res] = {t: round(r, 4) for t, r in trace.items()}
        totals[res] = {t: round(r, 4) for t, r in total.items()}
        largest[res] = round(max(trace.values()), 4)
        row = "  ".join(f"{t}: {r:.2f}" for t, r in trace.items())
        row_total = "  ".join(f"{t}: {r:.2f}" for t, r in total.items())
        print(f"{res:>4d}^2 ({sim.n_substeps} substeps per step), over the energy put in, after step\n"
              f"   kinetic  {row}   largest {largest[res]:.2f}\n"
              f"   all (kinetic + gravity + elastic, above the pool at rest)  {row_total}"
              f"   ({time.perf_counter() - t0:.0f} s)", flush=True)
    print(json.dumps({"energy_in": energy_in, "kinetic_over_input": ratios, "total_over_input": totals,
                      "max_over_input": largest, "steps": args.steps, "kick": args.kick, "radius": args.radius,
                      "cfl": args.cfl, "crowd_relax": args.crowd_relax}))


if __name__ == "__main__":
    main()
