"""Throughput of the 2D MPM simulator on the scoop scene, against Taichi's own mpm128.

Measures, in one run on this machine:
* particle-substeps/s and env-steps/s (0.012 s control steps) of MPMSimulator2D
  at 128^2 with 5 balls and the spoon, for batch sizes 1, 4 and 8;
* the particle-substeps/s of the physics of Taichi's ``examples/simulation/mpm128.py``
  (shipped in the taichi wheel), run headless on the CPU with the same particle
  count as one of our scenes, in a subprocess (its own Taichi runtime).

The last line is one JSON object: ``particle_substeps_per_s`` and
``env_steps_per_s`` per batch size, ``mpm128_particle_substeps_per_s`` and
``ratio_vs_mpm128`` (ours at B=8 over mpm128).

    python benchmarks/sim2d.py [--steps 4] [--batches 1 4 8] [--resolution 128]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import textwrap
import time

import torch

MPM128_RUNNER = textwrap.dedent(
    """
    import re, sys, time
    import taichi
    from pathlib import Path
    n_particles, substeps = int(sys.argv[1]), int(sys.argv[2])
    src = (Path(taichi.__file__).parent / "examples" / "simulation" / "mpm128.py").read_text()
    physics = src.split("gui = ti.GUI")[0]                      # everything before the window
    physics = physics.replace("ti.init(arch=ti.gpu)", "ti.init(arch=ti.cpu, offline_cache=False)")
    physics = re.sub(r"^print\\(.*$", "", physics, flags=re.M)
    physics = re.sub(r"n_particles, n_grid = 9000 \\* quality\\*\\*2", f"n_particles, n_grid = {n_particles}", physics)
    import importlib.util, tempfile
    # Taichi reads kernel source from files: load the patched physics from a temporary module
    path = Path(tempfile.mkdtemp()) / "mpm128_physics.py"
    path.write_text(physics)
    spec = importlib.util.spec_from_file_location("mpm128_physics", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    ns = vars(module)
    ns["reset"](); ns["gravity"][None] = [0, -1]
    for _ in range(20): ns["substep"]()                          # compile and warm up
    ns["ti"].sync()
    t = time.perf_counter()
    for _ in range(substeps): ns["substep"]()
    ns["ti"].sync()
    dt = time.perf_counter() - t
    print(n_particles * substeps / dt)
    """
)


def bench_ours(resolution: int, batches: list[int], steps: int) -> tuple[dict, dict, int, int]:
    from torchrl_fluid.sim import MPM2DConfig, MPMSimulator2D, SceneParams2D, init_taichi

    init_taichi("cpu")
    pss, eps = {}, {}
    per_scene = substeps = 0
    for B in batches:
        sim = MPMSimulator2D(MPM2DConfig(resolution=resolution, batch_size=B, max_balls=5))
        sim.reset(SceneParams2D.default(B, max_balls=5, num_balls=5, density_ratio=0.7),
                  generator=torch.Generator().manual_seed(0))
        gen = torch.Generator().manual_seed(0)
        scale = torch.tensor([50.0, 50.0, 150.0])
        cmds = [(torch.rand(B, 3, generator=gen) * 2 - 1) * scale for _ in range(steps + 1)]
        sim.step(cmds[0])  # compile / load from cache
        particles = int(sim.state(grid=False).particle_count.sum())
        t = time.perf_counter()
        for c in cmds[1:]:
            sim.step(c)
        dt = time.perf_counter() - t
        pss[B] = particles * sim.n_substeps * steps / dt
        eps[B] = B * steps / dt
        per_scene, substeps = particles // B, sim.n_substeps
        print(f"ours  B={B:<2d} particles/scene={particles // B:<6d} substeps/step={sim.n_substeps:<4d} "
              f"{pss[B]:.3e} particle-substeps/s  {eps[B]:.2f} env-steps/s", flush=True)
    return pss, eps, per_scene, substeps


def bench_mpm128(n_particles: int, substeps: int) -> tuple[float, int]:
    # mpm128's reset() splits particles in 3 equal groups; a remainder would land outside its grid
    n_particles -= n_particles % 3
    env = dict(os.environ)
    out = subprocess.run([sys.executable, "-c", MPM128_RUNNER, str(n_particles), str(substeps)],
                         capture_output=True, text=True, env=env, check=True)
    return float(out.stdout.strip().splitlines()[-1]), n_particles


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 4, 8])
    ap.add_argument("--steps", type=int, default=4, help="timed control steps per batch size")
    ap.add_argument("--mpm128-substeps", type=int, default=600)
    args = ap.parse_args()
    print(f"machine: {os.cpu_count()} cores; torch {torch.__version__}", flush=True)
    pss, eps, per_scene, substeps = bench_ours(args.resolution, args.batches, args.steps)
    ref, ref_particles = bench_mpm128(per_scene, args.mpm128_substeps)
    print(f"mpm128 (taichi example physics, cpu, {ref_particles} particles) {ref:.3e} particle-substeps/s", flush=True)
    top = max(args.batches)
    ratio = pss[top] / ref
    print(f"ratio vs mpm128 at B={top}: {ratio:.2f}x (goal >= 2.5x at B=8)", flush=True)
    print(json.dumps({
        "resolution": args.resolution,
        "particles_per_scene": per_scene,
        "substeps_per_control_step": substeps,
        "particle_substeps_per_s": {str(b): round(v) for b, v in pss.items()},
        "env_steps_per_s": {str(b): round(v, 3) for b, v in eps.items()},
        "mpm128_particles": ref_particles,
        "mpm128_particle_substeps_per_s": round(ref),
        "ratio_vs_mpm128": round(ratio, 3),
        "ratio_batch_size": top,
    }))


if __name__ == "__main__":
    main()
