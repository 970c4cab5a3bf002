"""gymnasium vector env throughput: one batched simulator against B single-scene envs.

``gym.make_vec(id, num_envs=B)`` on a torchrl_fluid id builds the batched
:class:`~torchrl_fluid.envs.FluidVectorEnv` (``vectorization_mode=
"vector_entry_point"``, the default for these ids): the B scenes advance in
one Taichi call. ``vectorization_mode="sync"`` builds B single-scene envs
stepped one after another, each with its own compiled simulator. Both are
built with the same options and timed in one run, alternating blocks of
steps so that drift in machine load hits both alike; each mode's time per
vector step is the median over its blocks. Episodes are long enough that no
autoreset falls inside the timing. The last line is one JSON object with
``steps_per_s`` (scene steps per second, per mode) and ``batched_over_sync``.

    python benchmarks/gym_vector.py [--env Scoop2D] [--num-envs 8] [--resolution 64] [--obs-grid 32] [--torch-threads N]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import numpy as np


def build(env_id: str, mode: str, num_envs: int, options: dict):
    import gymnasium as gym

    t = time.perf_counter()
    envs = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode=mode, **options)
    envs.reset(seed=0)
    envs.step(envs.action_space.sample())  # compile (or load from Taichi's cache)
    return envs, time.perf_counter() - t


def time_block(envs, actions) -> float:
    t = time.perf_counter()
    for a in actions:
        envs.step(a)
    return (time.perf_counter() - t) / len(actions)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="Scoop2D")
    parser.add_argument("--num-envs", type=int, default=8)
    parser.add_argument("--resolution", type=int, default=64, help="simulator grid (the CPU default of the recipes)")
    parser.add_argument("--obs-grid", type=int, default=32, help="velocity observation grid (square)")
    parser.add_argument("--steps", type=int, default=10, help="vector steps per block")
    parser.add_argument("--blocks", type=int, default=8, help="blocks per mode, alternated")
    parser.add_argument("--torch-threads", type=int, default=None,
                        help="torch's intra-op threads (default: torch's own, one per core)")
    args = parser.parse_args()

    import torch

    import torchrl_fluid

    if args.torch_threads:
        torch.set_num_threads(args.torch_threads)

    env_id = torchrl_fluid.GYM_IDS[args.env]
    options = dict(distribution={"resolutions": (args.resolution,)}, obs_grid=(args.obs_grid,) * 2,
                   max_steps=args.steps * args.blocks + 10)
    modes = ("vector_entry_point", "sync")
    envs, build_s = {}, {}
    for mode in modes:
        envs[mode], build_s[mode] = build(env_id, mode, args.num_envs, options)
    rng = np.random.default_rng(0)
    actions = [rng.uniform(-1, 1, envs[modes[0]].action_space.shape).astype(np.float32) for _ in range(args.steps)]
    times = {mode: [] for mode in modes}
    for _ in range(args.blocks):
        for mode in modes:
            times[mode].append(time_block(envs[mode], actions))
    for e in envs.values():
        e.close()
    per_s = {mode: args.num_envs / statistics.median(times[mode]) for mode in modes}
    print(f"machine: {os.cpu_count()} cores, torch threads {torch.get_num_threads()}; {args.env} at "
          f"{args.resolution}^2, observation {args.obs_grid}^2, B={args.num_envs}")
    for mode in modes:
        print(f"{mode:>18}: {per_s[mode]:8.1f} scene-steps/s ({1e3 * statistics.median(times[mode]):7.1f} ms per "
              f"vector step; built and first step in {build_s[mode]:.1f} s)")
    ratio = per_s["vector_entry_point"] / per_s["sync"]
    print(f"batched / sync: {ratio:.2f}x")
    print(json.dumps({"env": args.env, "num_envs": args.num_envs, "resolution": args.resolution,
                      "steps_per_s": {m: round(v, 2) for m, v in per_s.items()},
                      "build_s": {m: round(v, 1) for m, v in build_s.items()}, "batched_over_sync": round(ratio, 3)}))


if __name__ == "__main__":
    main()
