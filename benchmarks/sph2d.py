"""Throughput of the 2D SPH simulator against the MPM one, at the paper's SPH size (~54K particles).

Measures, in one run on this machine, for each batch size (default 1 and 8):
* SPHSimulator2D: particle-steps/s (water particles x substeps per wall second)
  and env-steps/s (0.012 s control steps per wall second, summed over scenes);
* MPMSimulator2D at the same resolution, which lays out the same particle
  lattice and so the same particle count: its particle-substeps/s and env-steps/s.

Both run the scoop scene (5 balls, density ratio 0.7, the spoon moving under
random commands), and each timed control step includes the observation export
an env makes. The two solvers' control steps alternate (``--rounds`` of one step
each, medians reported), so a change in this machine's speed during the run
falls on both. The last line is one JSON object: ``particle_steps_per_s`` and
``env_steps_per_s`` (SPH, per batch size), the MPM numbers, ``ratio_vs_mpm``
(SPH env-steps/s over MPM env-steps/s) and ``particle_ratio_vs_mpm``.

    python benchmarks/sph2d.py [--resolution 216] [--batches 1 8] [--rounds 3] [--stiffness 800]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import torch


def build(kind: str, resolution: int, B: int, stiffness: float, **overrides):
    from torchrl_fluid.sim import MPM2DConfig, MPMSimulator2D, SceneParams2D, SPH2DConfig, SPHSimulator2D

    if kind == "sph":
        sim = SPHSimulator2D(SPH2DConfig(resolution=resolution, batch_size=B, max_balls=5, **overrides))
    else:
        sim = MPMSimulator2D(MPM2DConfig(resolution=resolution, batch_size=B, max_balls=5))
    params = SceneParams2D.default(B, max_balls=5, num_balls=5, density_ratio=0.7, stiffness=stiffness)
    sim.reset(params, generator=torch.Generator().manual_seed(0))
    return sim


def substeps_per_scene(sim) -> torch.Tensor:
    """(B,) substeps each scene takes per control step (MPM, and SPH before per-scene substeps, take the
    simulator's one count: kept so that compare_revisions.py can measure such a revision with this script)."""
    if hasattr(sim, "scene_substeps"):
        return sim.scene_substeps().double()
    return torch.full((sim.B,), float(sim.n_substeps), dtype=torch.float64)


def timed_step(sim, cmd) -> float:
    t = time.perf_counter()
    sim.step(cmd)
    sim.state(grid=True)  # the observation export an env makes after every step
    return time.perf_counter() - t


def bench(resolution: int, B: int, rounds: int, stiffness: float, **overrides) -> dict:
    sims = {kind: build(kind, resolution, B, stiffness, **overrides) for kind in ("sph", "mpm")}
    gen = torch.Generator().manual_seed(0)
    scale = torch.tensor([50.0, 50.0, 150.0])
    cmds = [(torch.rand(B, 3, generator=gen) * 2 - 1) * scale for _ in range(rounds + 1)]
    warm = {kind: timed_step(sim, cmds[0]) for kind, sim in sims.items()}  # compiles (or loads from the cache)
    times = {kind: [] for kind in sims}
    for c in cmds[1:]:
        for kind, sim in sims.items():
            times[kind].append(timed_step(sim, c))
    out = {}
    for kind, sim in sims.items():
        st = sim.state(grid=False)
        particles = st.particle_count.double()
        n_sub = substeps_per_scene(sim)
        med = statistics.median(times[kind])
        out[kind] = {
            "particles_per_scene": int(particles.sum()) // B,
            "substeps": float(n_sub.mean()),
            "particle_steps_per_s": float((particles * n_sub).sum()) / med,
            "env_steps_per_s": B / med,
            "step_s": med,
            "warmup_s": warm[kind],
        }
        o = out[kind]
        print(f"{kind:<4s} B={B:<2d} particles/scene={o['particles_per_scene']:<6d} "
              f"substeps/step={o['substeps']:<5.0f} "
              f"{o['particle_steps_per_s']:.3e} particle-steps/s  {o['env_steps_per_s']:.3f} env-steps/s "
              f"(median of {rounds} steps, {med:.2f} s each; warm-up {warm[kind]:.1f} s)", flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", type=int, default=216,
                    help="216 gives ~54K particles per scene (the paper's SPH size)")
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 8])
    ap.add_argument("--rounds", type=int, default=3, help="timed control steps per solver and batch size, alternated")
    ap.add_argument("--stiffness", type=float, default=800.0,
                    help="every scene's stiffness (800: SceneParams2D.default; 1000: the config's maximum)")
    ap.add_argument("--cfl", type=float, default=None, help="SPH2DConfig.cfl (default: the config's)")
    ap.add_argument("--fixed-substeps", action="store_true", help="SPH2DConfig.per_scene_substeps=False")
    args = ap.parse_args()
    from torchrl_fluid.sim import init_taichi

    init_taichi("cpu")
    overrides = {} if args.cfl is None else {"cfl": args.cfl}
    if args.fixed_substeps:
        overrides["per_scene_substeps"] = False
    print(f"machine: {os.cpu_count()} cores; torch {torch.__version__}; resolution {args.resolution}; "
          f"stiffness {args.stiffness}; SPH overrides {overrides}", flush=True)
    res = {}
    for B in args.batches:
        res[B] = bench(args.resolution, B, args.rounds, args.stiffness, **overrides)
        sph, mpm = res[B]["sph"], res[B]["mpm"]
        print(f"B={B}: SPH / MPM env-steps/s = {sph['env_steps_per_s'] / mpm['env_steps_per_s']:.3f}; "
              f"particle-steps/s = {sph['particle_steps_per_s'] / mpm['particle_steps_per_s']:.3f}", flush=True)
    first = res[args.batches[0]]
    print(json.dumps({
        "resolution": args.resolution,
        "stiffness": args.stiffness,
        "sph_overrides": overrides,
        "particles_per_scene": first["sph"]["particles_per_scene"],
        "sph_substeps_per_control_step": first["sph"]["substeps"],
        "mpm_substeps_per_control_step": first["mpm"]["substeps"],
        "particle_steps_per_s": {str(b): round(v["sph"]["particle_steps_per_s"]) for b, v in res.items()},
        "env_steps_per_s": {str(b): round(v["sph"]["env_steps_per_s"], 4) for b, v in res.items()},
        "mpm_particle_steps_per_s": {str(b): round(v["mpm"]["particle_steps_per_s"]) for b, v in res.items()},
        "mpm_env_steps_per_s": {str(b): round(v["mpm"]["env_steps_per_s"], 4) for b, v in res.items()},
        "ratio_vs_mpm": {str(b): round(v["sph"]["env_steps_per_s"] / v["mpm"]["env_steps_per_s"], 4)
                         for b, v in res.items()},
        "particle_ratio_vs_mpm": {str(b): round(v["sph"]["particle_steps_per_s"] / v["mpm"]["particle_steps_per_s"], 4)
                                  for b, v in res.items()},
    }))


if __name__ == "__main__":
    main()
