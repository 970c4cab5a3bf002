"""Training-loop throughput at the CPU default of ``recipes/train.py``, split by where the time goes.

Builds the recipe's own pieces from ``configs/scoop.yaml`` (hydra overrides on the command line): the
training env (Scoop2D, velocity encoding, task reordering, the residual over the scripted controller),
the Table 5 agent, its updater and the replay buffer. In one run on this machine it measures:

* per control step of the B scenes, alternating so that load drift hits all alike (medians):
  ``simulator`` (``pool.step`` alone), ``env_layer`` (the benchmark env's step minus the simulator),
  ``transforms`` (the training env's step minus the benchmark env's: velocity encoding, task reorder,
  init tracking and the residual), of which ``scripted`` (the scripted base controller alone) and
  ``velocity_encoding`` (the encoder on the step's field alone), and ``policy`` (actor and context
  encoder);
* ``iterations`` iterations of TorchRL's collector (one whole episode per scene each; the median), and
  ``updates`` SAC updates on
  the filled buffer at the config's batch (``train.num_trajectories`` x ``train.steps_per_trajectory``),
  each timed with its sampling from the buffer. The agent is moved past its critic warm-up
  (``algo.agent.actor_delay``) first, so these are the updates of every term that training spends its
  hours on. With ``train.compile`` (the default) the updates alternate between the compiled updater and
  an eager one of the same agent, so both figures come from one run.

The velocity encoder is an untrained one of Table 3's shape: its cost does not depend on its weights.
``env_layer`` and ``transforms`` are differences of medians of separately timed steps, so a few tenths
of a millisecond of noise remain in them; ``scripted`` and ``velocity_encoding`` are timed alone.
The last line is one JSON object: ``train_frames_per_s`` (frames per second of a whole iteration:
collection plus ``train.updates_per_iteration`` updates), ``collect_fraction_of_env`` (the collector's
frames/s over the benchmark env's steps/s alone), ``update_ms``, ``update_gemm_ms`` and ``update_gemm_gflop``
(the update's matrix products alone, :func:`gemm_share`: the floor no overhead reduction goes below) and
``split_ms``; with ``train.compile`` also ``update_eager_ms``, ``update_compiled_ms`` (``update_ms`` is the
config's), ``compile_s`` (the first compiled update) and ``compile_saving_ms`` (the paired difference's mean
and standard error).

    python benchmarks/train2d.py [--steps 20] [--updates 40] [hydra overrides, e.g. train.compile=false]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]


def timed(fn):
    start = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20, help="control steps per part in the split")
    parser.add_argument("--updates", type=int, default=40, help="SAC updates timed")
    parser.add_argument("--iterations", type=int, default=3, help="collector iterations timed (the median)")
    parser.add_argument("overrides", nargs="*", help="hydra overrides of configs/scoop.yaml")
    args = parser.parse_args()

    from hydra import compose, initialize_config_dir
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from torchrl_fluid.modules import VelocityAEConfig, VelocityAutoencoder, save_autoencoder
    from torchrl_fluid.sim import init_taichi
    from torchrl_fluid.training import make_agent, make_buffer, make_collector, make_training_env, make_updater
    from torchrl_fluid.training.config import TrainRecipeConfig, parse
    from torchrl_fluid.transforms import ResidualAction, VelocityEncoding

    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        cfg = parse(TrainRecipeConfig, compose("scoop", overrides=args.overrides))
    if cfg.torch_threads:  # as recipes/train.py does
        torch.set_num_threads(cfg.torch_threads)
    init_taichi(cfg.taichi.arch, num_threads=cfg.taichi.num_threads)
    torch.manual_seed(0)
    B, task_repr = cfg.train.env_batch_size, cfg.algo.task_representation
    with tempfile.TemporaryDirectory() as tmp:
        grid = tuple(cfg.env.obs_grid)
        encoder = save_autoencoder(VelocityAutoencoder(VelocityAEConfig.table3(grid)), Path(tmp) / "encoder.pt")
        env = make_training_env(cfg.env, B, cfg.seed, encoder, task_repr)
    base = env.base_env
    agent = make_agent(cfg.algo, env)
    updater = make_updater(agent, compile=cfg.train.compile)
    buffer = make_buffer(cfg.buffer, env, agent, task_repr, cfg.seed)
    policy = agent.policy()
    transforms = list(env.transform)
    residual = next(t for t in transforms if isinstance(t, ResidualAction))
    encoding = next(t for t in transforms if isinstance(t, VelocityEncoding))

    # ---- the split, per control step of the B scenes
    parts = {k: [] for k in ("simulator", "benchmark_env", "training_env", "scripted", "velocity_encoding", "policy")}
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        td = env.reset()
        for _ in range(2):  # compile (or load) every kernel first
            td = env.step(policy(td)).get("next")
        base_td = base.reset()
        command = torch.zeros(B, 3)
        for _ in range(args.steps):
            acted, t = timed(lambda: policy(td))
            parts["policy"].append(t)
            out, t = timed(lambda: env.step(acted))
            parts["training_env"].append(t)
            td = out.get("next")
            _, t = timed(lambda: base.pool.step(command))
            parts["simulator"].append(t)
            base_td.set("action", torch.zeros(B, 3))
            out, t = timed(lambda: base.step(base_td))
            parts["benchmark_env"].append(t)
            base_td = out.get("next")
            _, t = timed(lambda: residual.base(base_td.clone()))
            parts["scripted"].append(t)
            field = base_td.get("velocity")
            _, t = timed(lambda: encoding._encode(field))
            parts["velocity_encoding"].append(t)
    med = {k: statistics.median(v) for k, v in parts.items()}
    split_ms = {
        "simulator": med["simulator"], "env_layer": med["benchmark_env"] - med["simulator"],
        "transforms": med["training_env"] - med["benchmark_env"], "scripted": med["scripted"],
        "velocity_encoding": med["velocity_encoding"], "policy": med["policy"],
    }
    split_ms = {k: round(1e3 * v, 2) for k, v in split_ms.items()}
    env_steps_per_s = B / med["benchmark_env"]

    # ---- collector iterations (the median of several: one varies by 10-20% on a 2-core machine), then the
    # updates on the filled buffer
    frames_per_batch = B * env.max_steps
    n_iter = args.iterations
    collector = make_collector(cfg.collector, None, policy, frames_per_batch, n_iter * frames_per_batch, env=env)
    collect_times = []
    start = time.perf_counter()
    for batch in collector:
        collect_times.append(time.perf_counter() - start)
        buffer.extend(batch.reshape(-1, batch.shape[-1]))
        start = time.perf_counter()
    collector.shutdown()
    collect_s = statistics.median(collect_times)
    M, L = cfg.train.num_trajectories, cfg.train.steps_per_trajectory
    agent.num_updates.fill_(agent.config.actor_delay)  # past the critic warm-up: every term trains
    updaters = {"compiled": updater, "eager": make_updater(agent)} if updater.compiled else {"eager": updater}
    compile_s = None
    if updater.compiled:
        _, compile_s = timed(lambda: updater.update(buffer.sample(M, L)))
    for up in updaters.values():
        for _ in range(3):  # first calls allocate
            up.update(buffer.sample(M, L))
    times = alternated_times({name: (lambda up=up: up.update(buffer.sample(M, L))) for name, up in updaters.items()},
                             args.updates)
    medians = {name: statistics.median(v) for name, v in times.items()}
    update_s = medians["compiled" if updater.compiled else "eager"]
    gemm = gemm_share(lambda: updaters["eager"].update(buffer.sample(M, L)))
    collect_per_s = frames_per_batch / collect_s
    iteration_s = collect_s + cfg.train.updates_per_iteration * update_s

    print(f"machine: {os.cpu_count()} cores; torch {torch.__version__} ({torch.get_num_threads()} threads), "
          f"Taichi threads {cfg.taichi.num_threads or 'all cores'}; {cfg.env.name} at "
          f"{list(cfg.env.distribution['resolutions'])}, B={B}, observation {list(grid)}")
    print("per control step of the B scenes (ms): " + ", ".join(f"{k} {v}" for k, v in split_ms.items()))
    print(f"benchmark env alone: {env_steps_per_s:.1f} steps/s; collector: {frames_per_batch} frames in "
          f"{collect_s:.1f} s (median of {n_iter}) = {collect_per_s:.1f} frames/s ({collect_per_s / env_steps_per_s:.2f} of the env alone)")
    print(f"update on {M} x {L} tuples: {1e3 * update_s:.1f} ms (median of {args.updates}); an iteration "
          f"({cfg.train.updates_per_iteration} updates): {iteration_s:.1f} s = {frames_per_batch / iteration_s:.1f} "
          "frames/s")
    extra = {}
    if updater.compiled:
        saving = tuple(1e3 * x for x in paired_difference(times["eager"], times["compiled"]))
        print(f"compiled update {1e3 * medians['compiled']:.1f} ms against eager {1e3 * medians['eager']:.1f} ms "
              f"(alternated, medians of {args.updates}; paired saving {saving[0]:.1f} +- {saving[1]:.1f} ms); "
              f"the first compiled update took {compile_s:.1f} s")
        extra = {"update_eager_ms": round(1e3 * medians["eager"], 2),
                 "update_compiled_ms": round(1e3 * medians["compiled"], 2), "compile_s": round(compile_s, 1),
                 "compile_saving_ms": [round(saving[0], 2), round(saving[1], 2)]}
    print(f"of which matrix products (forward and backward, Table 5 widths; eager): {gemm['gflop']:.2f} GFLOP in "
          f"{gemm['ms']:.1f} ms ({gemm['gflop_per_s']:.0f} GFLOP/s, torch threads {torch.get_num_threads()}): "
          f"an update cannot be faster than that at this machine's matrix-product rate; the rest of the eager "
          f"update, {1e3 * medians['eager'] - gemm['ms']:.1f} ms, is the losses' other operations and Python")
    print(json.dumps({"train_frames_per_s": round(frames_per_batch / iteration_s, 2),
                      "collect_frames_per_s": round(collect_per_s, 2), "env_steps_per_s": round(env_steps_per_s, 2),
                      "collect_fraction_of_env": round(collect_per_s / env_steps_per_s, 3),
                      "update_ms": round(1e3 * update_s, 2), "update_gemm_ms": round(gemm["ms"], 2),
                      "update_gemm_gflop": round(gemm["gflop"], 3), **extra, "split_ms": split_ms}))


def alternated_times(calls: dict, repeats: int) -> dict[str, list[float]]:
    """Seconds of each call, ``repeats`` times each, alternated (and each order in turn): drift hits all alike."""
    times = {name: [] for name in calls}
    for i in range(repeats):
        for name in (list(calls) if i % 2 else list(calls)[::-1]):
            _, t = timed(calls[name])
            times[name].append(t)
    return times


def paired_difference(a: list[float], b: list[float]) -> tuple[float, float]:
    """Mean of ``a[i] - b[i]`` and its standard error (nan from a single pair)."""
    diff = [x - y for x, y in zip(a, b)]
    if len(diff) < 2:
        return statistics.mean(diff), float("nan")
    return statistics.mean(diff), statistics.stdev(diff) / len(diff) ** 0.5


#: The matrix products of the networks' forward and backward passes (vmap's stacked critics are bmm).
GEMM_OPS = ("aten::addmm", "aten::mm", "aten::bmm")


def gemm_share(update, repeats: int = 5) -> dict:
    """The floating-point work and time of one update's matrix products, from torch's profiler.

    Median over ``repeats`` profiled updates of the products' own CPU time (the profiler's overhead is
    in the Python around them, not in the products), with their FLOPs: the part of an update that no
    reduction of Python or tensordict overhead can remove at this machine's matrix-product rate.
    """
    from torch.profiler import ProfilerActivity, profile

    runs = []
    for _ in range(repeats):
        with profile(activities=[ProfilerActivity.CPU], with_flops=True) as prof:
            update()
        events = [e for e in prof.key_averages() if e.key in GEMM_OPS]
        runs.append((sum(e.self_cpu_time_total for e in events) / 1e3, sum(e.flops for e in events) / 1e9))
    ms = statistics.median(r[0] for r in runs)
    gflop = statistics.median(r[1] for r in runs)
    return {"ms": ms, "gflop": gflop, "gflop_per_s": gflop / (ms / 1e3)}


if __name__ == "__main__":
    main()
