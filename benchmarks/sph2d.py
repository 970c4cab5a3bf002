"""Throughput of the 2D SPH simulator against the MPM one, at the paper's SPH size (~54K particles).

Measures, in one run on this machine, for each batch size (default 1 and 8):
* SPHSimulator2D: particle-steps/s (water particles x substeps per wall second)
  and env-steps/s (0.012 s control steps per wall second, summed over scenes);
* MPMSimulator2D at the same resolution, which lays out the same particle
  lattice and so the same particle count: its particle-substeps/s and env-steps/s.

Both run the scoop scene (5 balls, density ratio 0.7, the spoon moving under
random commands). The last line is one JSON object: ``particle_steps_per_s``
and ``env_steps_per_s`` (SPH, per batch size), the MPM numbers, and
``ratio_vs_mpm`` (SPH env-steps/s over MPM env-steps/s, per batch size).

    python benchmarks/sph2d.py [--resolution 216] [--batches 1 8] [--steps 2]
"""
from __future__ import annotations

import argparse
import json
import os
import time

import torch


def bench(kind: str, resolution: int, B: int, steps: int) -> dict:
    from torchrl_fluid.sim import MPM2DConfig, MPMSimulator2D, SceneParams2D, SPH2DConfig, SPHSimulator2D

    if kind == "sph":
        sim = SPHSimulator2D(SPH2DConfig(resolution=resolution, batch_size=B, max_balls=5))
    else:
        sim = MPMSimulator2D(MPM2DConfig(resolution=resolution, batch_size=B, max_balls=5))
    sim.reset(SceneParams2D.default(B, max_balls=5, num_balls=5, density_ratio=0.7), generator=torch.Generator().manual_seed(0))
    gen = torch.Generator().manual_seed(0)
    scale = torch.tensor([50.0, 50.0, 150.0])
    cmds = [(torch.rand(B, 3, generator=gen) * 2 - 1) * scale for _ in range(steps)]
    t = time.perf_counter()
    if kind == "sph":  # compile (or load from cache) with one substep rather than a whole control step
        sim.s_cmd.from_torch(cmds[0])
        sim._k_begin()
        sim._k_substep(sim.dt)
    else:
        sim.step(cmds[0])
    warm = time.perf_counter() - t
    particles = int(sim.state(grid=False).particle_count.sum())
    t = time.perf_counter()
    for c in cmds:
        sim.step(c)
    sim.state(grid=True)  # include one observation export per run, as an env would
    dt = time.perf_counter() - t
    out = {
        "particles_per_scene": particles // B,
        "substeps": sim.n_substeps,
        "particle_steps_per_s": particles * sim.n_substeps * steps / dt,
        "env_steps_per_s": B * steps / dt,
        "warmup_s": warm,
    }
    print(f"{kind:<4s} B={B:<2d} particles/scene={particles // B:<6d} substeps/step={sim.n_substeps:<4d} "
          f"{out['particle_steps_per_s']:.3e} particle-steps/s  {out['env_steps_per_s']:.3f} env-steps/s "
          f"(warm-up {warm:.1f} s)", flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", type=int, default=216, help="216 gives ~54K particles per scene (the paper's SPH size)")
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 8])
    ap.add_argument("--steps", type=int, default=2, help="timed control steps per solver and batch size")
    args = ap.parse_args()
    from torchrl_fluid.sim import init_taichi

    init_taichi("cpu")
    print(f"machine: {os.cpu_count()} cores; torch {torch.__version__}; resolution {args.resolution}", flush=True)
    sph, mpm = {}, {}
    for B in args.batches:
        sph[B] = bench("sph", args.resolution, B, args.steps)
        mpm[B] = bench("mpm", args.resolution, B, args.steps)
        print(f"B={B}: SPH / MPM env-steps/s = {sph[B]['env_steps_per_s'] / mpm[B]['env_steps_per_s']:.3f}; "
              f"particle-steps/s = {sph[B]['particle_steps_per_s'] / mpm[B]['particle_steps_per_s']:.3f}", flush=True)
    print(json.dumps({
        "resolution": args.resolution,
        "particles_per_scene": sph[args.batches[0]]["particles_per_scene"],
        "sph_substeps_per_control_step": sph[args.batches[0]]["substeps"],
        "mpm_substeps_per_control_step": mpm[args.batches[0]]["substeps"],
        "particle_steps_per_s": {str(b): round(v["particle_steps_per_s"]) for b, v in sph.items()},
        "env_steps_per_s": {str(b): round(v["env_steps_per_s"], 4) for b, v in sph.items()},
        "mpm_particle_steps_per_s": {str(b): round(v["particle_steps_per_s"]) for b, v in mpm.items()},
        "mpm_env_steps_per_s": {str(b): round(v["env_steps_per_s"], 4) for b, v in mpm.items()},
        "ratio_vs_mpm": {str(b): round(sph[b]["env_steps_per_s"] / mpm[b]["env_steps_per_s"], 4) for b in sph},
    }))


if __name__ == "__main__":
    main()
