"""Do the 2D MPM water's particles crowd together? Cells holding far more particles than at rest, under a stirring spoon.

Two scenes without balls, the spoon started in the water and driven by random accelerations (each
held for 5 control steps, up to the action bounds, as in ``tests/sim/test_physics.py``'s random run).
At rest each cell holds ``particles_per_cell^2`` particles (4); pressure comes from J, which follows the
velocity's divergence and not where the particles are, so particles pushed together (by the spoon's
projection out of it) are not pushed apart again, and the water loses volume. Prints, every
``--every`` control steps, per scene: the cells holding more than twice the rest count, the most
particles in one cell and how many distinct positions they sit at (particles at one position never
part again). The last line is one JSON object (``crowded_cells``, ``most_in_a_cell`` and
``distinct_positions`` per scene, step -> value).

    python benchmarks/crowding2d.py                    # 64^2, 600 steps
    python benchmarks/crowding2d.py --resolution 128
"""
from __future__ import annotations

import argparse
import json
import os

import torch

from torchrl_fluid.sim import MPM2DConfig, MPMSimulator2D, SceneParams2D, init_taichi
from torchrl_fluid.sim.scene2d.config import TABLE9_ACCELERATION_BOUNDS

LOW, HIGH = (torch.tensor(b) for b in TABLE9_ACCELERATION_BOUNDS)  # spoon accelerations (x, y, angle)


def crowding(sim, rest: int) -> list[tuple[int, int, int]]:
    """Per scene: (cells holding more than 2 x ``rest`` particles, the most in one cell, their distinct positions)."""
    x, _, mask = sim.particles()
    n = sim.cfg.resolution
    out = []
    for b in range(x.shape[0]):
        xb = x[b][mask[b]]
        cell = (xb * n).long().clamp(0, n - 1)
        index = cell[:, 0] * n + cell[:, 1]
        counts = torch.bincount(index, minlength=n * n)
        fullest = int(counts.argmax())
        distinct = torch.unique(xb[index == fullest], dim=0).shape[0]
        out.append((int((counts > 2 * rest).sum()), int(counts.max()), distinct))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", type=int, default=64)
    ap.add_argument("--steps", type=int, default=600, help="control steps")
    ap.add_argument("--every", type=int, default=150, help="read the particles every this many control steps")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    init_taichi("cpu")
    sim = MPMSimulator2D(MPM2DConfig(resolution=args.resolution, batch_size=2, max_balls=1))
    gen = torch.Generator().manual_seed(args.seed)
    params = SceneParams2D.default(2, max_balls=1, num_balls=0)
    params.spoon_pose = torch.tensor([[0.5, 0.3, 0.0], [0.4, 0.45, 0.5]])  # in the water from the start
    sim.reset(params, generator=gen)
    rest = sim.cfg.particles_per_cell ** 2
    print(f"machine: {os.cpu_count()} cores; {args.resolution}^2, {rest} particles per cell at rest; "
          f"random spoon accelerations, seed {args.seed}", flush=True)
    record = {"crowded_cells": {}, "most_in_a_cell": {}, "distinct_positions": {}}
    command = torch.zeros(2, 3)
    for t in range(args.steps):
        if t % 5 == 0:
            command = LOW + torch.rand(2, 3, generator=gen) * (HIGH - LOW)
        sim.step(command)
        if (t + 1) % args.every == 0:
            scenes = crowding(sim, rest)
            for key, i in (("crowded_cells", 0), ("most_in_a_cell", 1), ("distinct_positions", 2)):
                record[key][t + 1] = [s[i] for s in scenes]
            print(f"after step {t + 1}: " + " | ".join(
                f"scene {b}: {c} cells over {2 * rest}, most {m} in one cell at {d} distinct positions"
                for b, (c, m, d) in enumerate(scenes)), flush=True)
    print(json.dumps({"resolution": args.resolution, "steps": args.steps, "seed": args.seed, **record}))


if __name__ == "__main__":
    main()
