"""Throughput of the 3D MPM simulator on the spout scene, against Taichi's own mpm3d.

Measures, in one run on this machine:
* particle-substeps/s and env-steps/s (0.004 s control steps) of MPMSimulator3D
  at 80x48x32 (the paper's training grid) with two spouts at full flux moving
  under random accelerations, three balls, the strainer and the seven keys,
  for batch sizes 1 and 4, after a warm-up that fills the jets;
* the particle-substeps/s of the physics of Taichi's
  ``examples/simulation/mpm3d.py`` (shipped in the taichi wheel: its
  ``substep`` kernel, loaded without its GUI, on the CPU) with the same
  particle count as one of our scenes, in a subprocess (its own Taichi runtime).

On a shared machine the two alternate for ``--rounds`` rounds and each keeps
its best round. The last line is one JSON object with
``particle_substeps_per_s``, ``env_steps_per_s`` (per batch size),
``mpm3d_particle_substeps_per_s`` and ``ratio_vs_mpm3d`` (ours at the largest
batch over mpm3d).

    python benchmarks/sim3d.py [--steps 15] [--rounds 3] [--warmup 120] [--batches 1 4] [--resolution 80]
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

MPM3D_RUNNER = textwrap.dedent(
    """
    import sys, time
    import taichi
    from pathlib import Path
    n_particles, n_grid, substeps = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
    src = (Path(taichi.__file__).parent / "examples" / "simulation" / "mpm3d.py").read_text()
    physics = src.split("def T(a):")[0]                          # everything before the viewer
    physics = physics.replace("ti.init(arch=ti.gpu)", "ti.init(arch=ti.cpu, offline_cache=False)")
    physics = physics.replace("dim, n_grid, steps, dt = 3, 32, 25, 4e-4", f"dim, n_grid, steps, dt = 3, {n_grid}, 25, 4e-4")
    physics = physics.replace("n_particles = n_grid**dim // 2 ** (dim - 1)", f"n_particles = {n_particles}")
    import importlib.util, tempfile
    path = Path(tempfile.mkdtemp()) / "mpm3d_physics.py"   # Taichi reads kernel source from files
    path.write_text(physics)
    spec = importlib.util.spec_from_file_location("mpm3d_physics", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    ns = vars(module)
    assert ns["n_particles"] == n_particles and ns["n_grid"] == n_grid
    ns["init"]()
    for _ in range(20): ns["substep"]()                          # compile and warm up
    ns["ti"].sync()
    t = time.perf_counter()
    for _ in range(substeps): ns["substep"]()
    ns["ti"].sync()
    dt = time.perf_counter() - t
    print(n_particles * substeps / dt)
    """
)


class OurScene:
    """One batched simulator on the benchmark scene, warmed up, timed on demand."""

    def __init__(self, resolution: int, B: int, warmup: int):
        from torchrl_fluid.sim import MPM3DConfig, MPMSimulator3D, SceneParams3D

        self.B = B
        self.sim = MPMSimulator3D(MPM3DConfig(resolution=resolution, batch_size=B, max_balls=3, num_spouts=2,
                                              strainer_height=0.2, keys=True))
        self.gen = torch.Generator().manual_seed(0)
        self.sim.reset(SceneParams3D.default(B, max_balls=3, num_balls=3, density_ratio=0.7), generator=self.gen)
        t0 = time.perf_counter()
        self.sim.step(self.command())  # compile / load from cache
        self.compile_s = time.perf_counter() - t0
        for _ in range(warmup // 10):
            self.sim.step(self.command(), n_steps=10)  # fill the jets: particle count near its steady state

    def command(self) -> torch.Tensor:
        c = torch.zeros(self.B, 2, 4)
        c[..., :3] = (torch.rand(self.B, 2, 3, generator=self.gen) * 2 - 1) * torch.tensor([300.0, 200.0, 0.0])
        c[..., 3] = 1.0
        return c

    def time(self, steps: int) -> tuple[float, float, int]:
        """(particle-substeps/s, env-steps/s, mean live particles per scene) over ``steps`` control steps."""
        cmds = [self.command() for _ in range(steps)]
        n0 = int(self.sim.state(grid=False).particle_count.sum())
        t = time.perf_counter()
        for c in cmds:
            self.sim.step(c)
        dt = time.perf_counter() - t
        n1 = int(self.sim.state(grid=False).particle_count.sum())
        particles = 0.5 * (n0 + n1)
        return particles * self.sim.n_substeps * steps / dt, self.B * steps / dt, int(particles / self.B)


def bench_mpm3d(n_particles: int, n_grid: int, substeps: int) -> float:
    out = subprocess.run([sys.executable, "-c", MPM3D_RUNNER, str(n_particles), str(n_grid), str(substeps)],
                         capture_output=True, text=True, env=dict(os.environ), check=True)
    return float(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", type=int, default=80, help="cells along x (80 gives 80x48x32)")
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 4])
    ap.add_argument("--steps", type=int, default=15, help="timed control steps per batch size and round")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds of ours and mpm3d; best of each")
    ap.add_argument("--warmup", type=int, default=120, help="control steps before timing (jets fill up)")
    ap.add_argument("--mpm3d-grid", type=int, default=32,
                    help="mpm3d's n_grid, a power of two (its loop_config needs one); 32 is the example's own")
    ap.add_argument("--mpm3d-substeps", type=int, default=150)
    args = ap.parse_args()
    from torchrl_fluid.sim import init_taichi

    init_taichi("cpu")
    print(f"machine: {os.cpu_count()} cores; torch {torch.__version__}; load average {os.getloadavg()[0]:.1f}", flush=True)
    scenes = {B: OurScene(args.resolution, B, args.warmup) for B in args.batches}
    sim = scenes[args.batches[0]].sim
    # The machine may be shared: ours and mpm3d alternate, and each keeps its best round.
    best = {B: (0.0, 0.0, 0) for B in args.batches}
    ref = 0.0
    for r in range(args.rounds):
        for B, scene in scenes.items():
            got = scene.time(args.steps)
            if got[0] > best[B][0]:
                best[B] = got
        per_scene = best[max(args.batches)][2]
        ref = max(ref, bench_mpm3d(per_scene, args.mpm3d_grid, args.mpm3d_substeps))
        print(f"round {r}: " + "  ".join(f"B={B} {best[B][0]:.3e}" for B in args.batches) + f"  mpm3d {ref:.3e}", flush=True)
    pss = {B: v[0] for B, v in best.items()}
    eps = {B: v[1] for B, v in best.items()}
    for B, scene in scenes.items():
        print(f"ours  B={B:<2d} grid={'x'.join(map(str, sim.grid_shape))} particles/scene={best[B][2]:<6d} "
              f"substeps/step={sim.n_substeps:<3d} {pss[B]:.3e} particle-substeps/s  {eps[B]:.2f} env-steps/s "
              f"(first step incl. compile {scene.compile_s:.1f} s)", flush=True)
    per_scene = best[max(args.batches)][2]
    print(f"mpm3d (taichi example physics, cpu, {per_scene} particles, {args.mpm3d_grid}^3 grid) "
          f"{ref:.3e} particle-substeps/s", flush=True)
    top = max(args.batches)
    ratio = pss[top] / ref
    print(f"ratio vs mpm3d at B={top}: {ratio:.2f}x (goal >= 3x); at B={min(args.batches)}: "
          f"{pss[min(args.batches)] / ref:.2f}x", flush=True)
    print(json.dumps({
        "resolution": "x".join(map(str, sim.grid_shape)),
        "particles_per_scene": per_scene,
        "substeps_per_control_step": sim.n_substeps,
        "control_dt": sim.cfg.control_dt,
        "particle_substeps_per_s": {str(b): round(v) for b, v in pss.items()},
        "env_steps_per_s": {str(b): round(v, 3) for b, v in eps.items()},
        "mpm3d_particle_substeps_per_s": round(ref),
        "ratio_vs_mpm3d": round(ratio, 3),
        "ratio_batch_size": top,
    }))


if __name__ == "__main__":
    main()
