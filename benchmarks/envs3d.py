"""Throughput of the 3D benchmark envs, and the cost of the env layer over the simulator.

For every 3D benchmark of the registry (``ENVS_3D``: Balance3D and whichever
others exist) and each batch size (default 1 and 4), at the paper's training
resolution (80 cells along x, i.e. 80x48x32), in one run on this machine:

* ``sim``: the simulator alone, what any env over it must pay at least:
  ``sim.step(command)`` (one control step of every scene) followed by
  ``sim.state(grid=True)`` (the balls, spouts, contacts, keys and the full
  grid velocity as torch tensors: the env observes the water velocity, so
  the grid export is part of the minimum);
* ``env``: ``env.step(td)`` on the same simulator with the same commands:
  the same control step and state export plus everything the env adds:
  action checks and scaling, the velocity resample to the observation grid,
  the task bookkeeping, the observation tensordict, the reward, the done
  flags and TorchRL's ``EnvBase.step`` around them.

The commands are the env's own scaling of uniform random actions in
[-1, 1] (``env._command(action)``). After ``--warmup`` env steps (the jets
fill, the particle count nears its steady state), one sim step and one env
step alternate for ``--steps`` pairs, so drift in machine load hits both
alike; each side's time per step is the median over its steps. The env
overhead fraction is

    (t_env - t_sim) / t_env,

the share of an env step spent outside the simulator's step and state
export (goal: under 10% at B = 4). ``env_steps_per_s`` counts scene-steps:
B / t_env. The last line is one JSON object with ``env_steps_per_s`` and
``env_overhead_fraction`` (each ``{benchmark: {batch size: value}}``), and
the per-step times in milliseconds.

    python benchmarks/envs3d.py [--envs Balance3D ...] [--batches 1 4] [--steps 10] [--warmup 200]
                                [--threads N] [--resolution 80]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import torch


def bench(name: str, B: int, resolution: int, steps: int, warmup: int) -> dict:
    import torchrl_fluid

    # long enough that no episode is truncated while timing (the raw steps do not count)
    env = torchrl_fluid.make_env(name, batch_size=B, seed=0, distribution={"resolutions": (resolution,)},
                                 max_steps=warmup + steps + 2)
    sim = env.pool.sims[0]
    gen = torch.Generator().manual_seed(0)
    A = env.action_spec.shape[-1]
    actions = [torch.rand(B, A, generator=gen) * 2 - 1 for _ in range(warmup + steps + 1)]
    t = time.perf_counter()
    td = env.reset()
    td = env.step(td.set("action", actions[0]))["next"]  # compile (or load from Taichi's cache)
    first = time.perf_counter() - t
    for a in actions[1:warmup + 1]:
        td = env.step(td.set("action", a))["next"]
    raw, stepped = [], []
    for a in actions[warmup + 1:]:
        command = env._command(a)  # the command env.step sends, computed outside the sim timing
        t = time.perf_counter()
        sim.step(command)
        sim.state(grid=True)
        raw.append(time.perf_counter() - t)
        t = time.perf_counter()
        td = env.step(td.set("action", a))["next"]
        stepped.append(time.perf_counter() - t)
    t_sim = statistics.median(raw)
    t_env = statistics.median(stepped)
    particles = sim.state(grid=False).particle_count.float().mean().item()
    out = {
        "env_steps_per_s": B / t_env,
        "sim_steps_per_s": B / t_sim,
        "env_overhead_fraction": (t_env - t_sim) / t_env,
        "env_ms_per_step": 1e3 * t_env,
        "sim_ms_per_step": 1e3 * t_sim,
        "first_step_s": first,
        "particles_per_scene": particles,
    }
    print(f"{name:<14s} B={B:<2d} env {out['env_steps_per_s']:7.2f} env-steps/s "
          f"({out['env_ms_per_step']:6.1f} ms/step)  "
          f"sim {out['sim_steps_per_s']:7.2f} steps/s ({out['sim_ms_per_step']:6.1f} ms/step)  "
          f"env overhead {100 * out['env_overhead_fraction']:5.2f}%  particles/scene {particles:.0f}  "
          f"(reset + first step {first:.1f} s)", flush=True)
    return out


def main() -> None:
    from torchrl_fluid.envs import ENVS_3D

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", nargs="+", default=sorted(ENVS_3D), choices=sorted(ENVS_3D),
                    help="3D benchmarks to time (default: all of ENVS_3D)")
    ap.add_argument("--resolution", type=int, default=80, help="cells along x (80 gives 80x48x32)")
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 4])
    ap.add_argument("--steps", type=int, default=10, help="timed sim/env step pairs per benchmark and batch size")
    ap.add_argument("--warmup", type=int, default=200,
                    help="env steps before timing (under random actions the jets fill in about 200)")
    ap.add_argument("--threads", type=int, default=None,
                    help="Taichi CPU threads (default: all cores; one scene per thread)")
    ap.add_argument("--torch-threads", type=int, default=1, help="torch intra-op threads (resample, reward)")
    args = ap.parse_args()
    if args.steps < 1 or args.warmup < 0 or min(args.batches) < 1:
        ap.error("--steps and --batches must be >= 1, --warmup >= 0")
    from torchrl_fluid.sim import init_taichi

    init_taichi("cpu", num_threads=args.threads)
    torch.set_num_threads(args.torch_threads)
    print(f"machine: {os.cpu_count()} cores; load average {os.getloadavg()[0]:.1f}; torch {torch.__version__}; "
          f"taichi threads {args.threads or 'all'}; {', '.join(args.envs)} at {args.resolution} cells along x",
          flush=True)
    res = {name: {B: bench(name, B, args.resolution, args.steps, args.warmup) for B in args.batches}
           for name in args.envs}

    def table(key: str, digits: int) -> dict:
        return {name: {str(B): round(v[key], digits) for B, v in per.items()} for name, per in res.items()}

    print(json.dumps({
        "resolution": args.resolution,
        "env_steps_per_s": table("env_steps_per_s", 3),
        "env_overhead_fraction": table("env_overhead_fraction", 4),
        "env_ms_per_step": table("env_ms_per_step", 2),
        "sim_ms_per_step": table("sim_ms_per_step", 2),
    }))


if __name__ == "__main__":
    main()
