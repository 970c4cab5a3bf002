"""Throughput of the Scoop2D env, and the cost of the env layer over raw simulator steps.

For each batch size (default 1 and 8) at the paper's resolution (128^2, MPM,
the paper's training ranges), in one run on this machine:

* ``raw``: ``env.pool.step(command)`` alone, the simulator's control step;
* ``env``: ``env.step(td)``, the same control step plus everything the env
  adds: action checks and scaling, the state export, the velocity resample
  to the observation grid, the reward, the done flags and the tensordict.

Both time the same scenes with the same random commands, alternating one
raw step and one env step so that drift in machine load hits both alike;
each side's time per step is the median over its steps. The env overhead
is ``(t_env - t_raw) / t_env``: the fraction of an env step spent outside
the simulator (goal: under 10%). The last line is one JSON object with
``env_steps_per_s`` (per batch size, summed over scenes) and
``env_overhead_fraction`` (per batch size).

    python benchmarks/envs2d.py [--resolution 128] [--batches 1 8] [--steps 6] [--blocks 2]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import torch


def bench(resolution: int, B: int, steps: int, blocks: int) -> dict:
    import torchrl_fluid

    env = torchrl_fluid.make_env("Scoop2D", batch_size=B, seed=0, distribution={"resolutions": (resolution,)})
    td = env.reset()
    gen = torch.Generator().manual_seed(0)
    actions = [torch.rand(B, 3, generator=gen) * 2 - 1 for _ in range(steps)]
    lo, hi = env._accel_lo, env._accel_hi
    commands = [lo + (a + 1.0) * 0.5 * (hi - lo) for a in actions]
    t = time.perf_counter()
    td = env.step(td.set("action", actions[0]))["next"]  # compile (or load from Taichi's cache)
    warm = time.perf_counter() - t
    raw, stepped = [], []
    for _ in range(blocks):
        for c, a in zip(commands, actions):  # alternate single steps: load drift hits both alike
            t = time.perf_counter()
            env.pool.step(c)
            raw.append(time.perf_counter() - t)
            t = time.perf_counter()
            td = env.step(td.set("action", a))["next"]
            stepped.append(time.perf_counter() - t)
    t_raw = statistics.median(raw)
    t_env = statistics.median(stepped)
    out = {
        "env_steps_per_s": B / t_env,
        "raw_steps_per_s": B / t_raw,
        "env_overhead_fraction": (t_env - t_raw) / t_env,
        "env_ms_per_step": 1e3 * t_env,
        "raw_ms_per_step": 1e3 * t_raw,
        "warmup_s": warm,
    }
    print(f"B={B:<2d} env {out['env_steps_per_s']:.3f} env-steps/s ({out['env_ms_per_step']:.1f} ms/step)  "
          f"raw sim {out['raw_steps_per_s']:.3f} steps/s ({out['raw_ms_per_step']:.1f} ms/step)  "
          f"env overhead {100 * out['env_overhead_fraction']:.2f}%  (warm-up {warm:.1f} s)", flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 8])
    ap.add_argument("--steps", type=int, default=6, help="raw/env step pairs per block")
    ap.add_argument("--blocks", type=int, default=2, help="blocks per batch size")
    args = ap.parse_args()
    from torchrl_fluid.sim import init_taichi

    init_taichi("cpu")
    torch.set_num_threads(1)
    print(f"machine: {os.cpu_count()} cores; torch {torch.__version__}; Scoop2D at {args.resolution}^2, MPM", flush=True)
    res = {B: bench(args.resolution, B, args.steps, args.blocks) for B in args.batches}
    print(json.dumps({
        "resolution": args.resolution,
        "env_steps_per_s": {str(b): round(v["env_steps_per_s"], 4) for b, v in res.items()},
        "raw_sim_steps_per_s": {str(b): round(v["raw_steps_per_s"], 4) for b, v in res.items()},
        "env_overhead_fraction": {str(b): round(v["env_overhead_fraction"], 4) for b, v in res.items()},
    }))


if __name__ == "__main__":
    main()
