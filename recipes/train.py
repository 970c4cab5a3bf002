"""Train the paper's controller on a benchmark, then evaluate it; the config names the benchmark.

    python recipes/train.py                                  # solid scooping (5.1, Table 6): configs/scoop.yaml
    python recipes/train.py experiment=sac_random            # a Table 6 baseline
    python recipes/train.py logger.mode=online taichi.arch=cuda train.env_batch_size=32
    python recipes/train.py hydra.run.dir=runs/scoop/my_run  # run again: resumes from its checkpoint
    python recipes/train.py --config-name targeted_scoop     # targeted scooping (5.2): task representation + HER
    python recipes/train.py --config-name targeted_scoop experiment=no_her   # Figure 9 ablations
    python recipes/train.py --config-name balance3d          # 3D balancing (5.3, Table 8), meta-RL
    python recipes/train.py --config-name balance3d experiment=sac_fixed3d   # Table 8's SAC baseline
    python recipes/train.py --config-name juggle3d           # 3D juggling (5.4): swaps completed
    python recipes/train.py --config-name music_player3d     # the music player (5.5): hit rate

Reads top to bottom: the config checked whole (every value, before anything is
built), runtime and seeds, logger, velocity encoder, env, agent,
replay buffer, collector, (resume), a check of the untrained controller, the
loop (collect whole episodes, extend the buffer, update, log, check on
validation simulators (keeping the best), checkpoint), then
the final evaluation protocol on unseen test simulators
beside the scripted baseline, a video and the training curves. Everything it
composes lives in :mod:`torchrl_fluid`; copy this file to change the loop.
The benchmark configs differ only in their sections: ``configs/targeted_scoop.yaml``
changes the env (TargetedScoop2D, success as the metric) and the buffer (trajectory
HER); the 3D ones the env, the observations the agent reads and the encoder
(Table 4's, on the 3D observation grid).
"""
from __future__ import annotations

import json
import random
import time
from pathlib import Path

import hydra
import numpy as np
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig
from tqdm import tqdm
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_fluid.evaluation import comparison_table, evaluate, record_episode
from torchrl_fluid.sim import init_taichi
from torchrl_fluid.training import (RunLogger, env_factory, evaluation_env_config, load_checkpoint, make_agent,
                                    make_behaviour_policy, make_buffer, make_collector, make_scripted_policy,
                                    make_training_env, make_updater, plot_curves, remote_weights_in_sync,
                                    resolve_encoder, rng_state, save_checkpoint, set_rng_state, whole_episodes)
from torchrl_fluid.training.config import TrainRecipeConfig, as_plain, parse
from torchrl_fluid.training.results import TrainingRun, printable, write_results

CURVES = ["train/episode_return", "train/metric", "train/demo_metric", "train/loss_qvalue", "train/loss_actor",
          "train/alpha", "eval/metric"]


def iteration_seed(seed: int, iteration: int) -> int:
    """The env seed of an iteration's episodes: a resumed run draws the same simulators."""
    return int(seed) * 1_000_003 + int(iteration)


def eval_env_config(cfg: TrainRecipeConfig) -> dict:
    """The env config the evaluation draws its unseen simulators from (sac_fixed: the env's ranges, unfixed)."""
    return evaluation_env_config(cfg.env, cfg.evaluation.ranges, cfg.evaluation.options)


def train(hydra_cfg: DictConfig) -> dict:
    # ---- the whole config, checked before anything is built (a ValueError lists every bad value)
    cfg = parse(TrainRecipeConfig, hydra_cfg)
    plain_cfg = as_plain(cfg)  # for the checkpoints and the logger
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    check_seed = cfg.train.eval_seed  # the checks' validation simulators (never evaluation.seed's)
    # ---- runtime and seeds
    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    init_taichi(cfg.taichi.arch, num_threads=cfg.taichi.num_threads)
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    random.seed(cfg.seed)
    ckpt_path = run_dir / "checkpoint.pt"
    ckpt = load_checkpoint(ckpt_path) if cfg.resume and ckpt_path.is_file() else None

    # ---- logger (wandb offline by default, CSV always)
    logger = RunLogger(run_dir, f"{cfg.exp_name}-{cfg.variant}", cfg.logger.backend, cfg.logger.mode,
                       cfg.logger.project, run_id=ckpt["logger_run_id"] if ckpt else None, config=plain_cfg)

    # ---- velocity encoder (pretrained into the run folder unless encoder.path is given), env, agent
    encoder_path = resolve_encoder(cfg.encoder, cfg.env, run_dir, cfg.seed)
    task_repr = cfg.algo.task_representation
    B = cfg.train.env_batch_size
    env = make_training_env(cfg.env, B, cfg.seed, encoder_path, task_repr, simulator_set=cfg.train.simulator_set)
    agent = make_agent(cfg.algo, env)
    updater = make_updater(agent, compile=cfg.train.compile)  # Adam, soft target update, critic warm-up
    buffer = make_buffer(cfg.buffer, env, agent, task_repr, cfg.seed)
    policy = agent.policy()  # meta-RL: z inferred online from each episode's first T tuples
    eval_policy = agent.policy(online=True)
    eval_env = make_training_env(eval_env_config(cfg), cfg.evaluation.batch_size, cfg.seed, encoder_path, task_repr)

    # ---- resume: networks, optimiser, alpha, buffer, RNG, counters
    iteration, frames, best = 0, 0, None  # best: (check metric, iteration) of the kept controller
    earlier_s = 0.0  # training seconds of the run's earlier processes (a resumed run counts them too)
    if ckpt:
        best = tuple(ckpt["best"]) if ckpt.get("best") else None
        agent.load_state_dict(ckpt["agent"])
        updater.optimizer.load_state_dict(ckpt["optimizer"])
        buffer.load_state_dict(ckpt["buffer"])
        iteration, frames = int(ckpt["iteration"]), int(ckpt["frames"])
        earlier_s = float(ckpt.get("train_seconds", 0.0))
        print(f"resumed {ckpt_path} at iteration {iteration} ({frames} frames)")

    # ---- collector: one whole episode per scene per batch
    workers = 1 if cfg.collector.kind == "single" else cfg.collector.num_workers
    frames_per_batch = workers * B * env.max_steps  # one whole episode per scene of every worker
    total_frames = cfg.train.total_frames
    remaining = max(total_frames - frames, frames_per_batch)
    prefill_frames = cfg.train.prefill.iterations * frames_per_batch  # demonstrations or random actions
    behaviour, random_frames = make_behaviour_policy(cfg.train.prefill, env, policy, max(prefill_frames - frames, 0),
                                                     bc_weight=cfg.algo.agent.bc_weight or 0.0)
    ray = cfg.collector.kind == "ray"  # Ray workers may run on other machines: the encoder travels in the factory
    worker_env = env_factory(cfg.env, B, cfg.seed, encoder_path, task_repr, carry_encoder=ray,
                             arch=cfg.taichi.arch if ray and cfg.collector.gpus_per_worker else "cpu",
                             num_threads=cfg.collector.cpus_per_worker if ray else 1,
                             simulator_set=cfg.train.simulator_set)
    collector = make_collector(cfg.collector, worker_env, behaviour, frames_per_batch, remaining, env=env,
                               init_random_frames=random_frames)
    if ckpt:
        set_rng_state(ckpt["rng"])  # after the collector's construction, which draws from the RNG
    collector.set_seed(iteration_seed(cfg.seed, iteration))


    def run_protocol(num_simulators, trials, label, pol, env_=eval_env, seed=cfg.evaluation.seed):
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            return evaluate(env_, pol, num_simulators=num_simulators, trials=trials, seed=seed, label=label,
                            protocol=cfg.evaluation.protocol)

    # the checks draw validation simulators (train.eval_seed), never the final protocol's, so keeping the
    # best-checked controller (train.keep_best) selects a model without looking at the test simulators
    keep_best = cfg.train.keep_best
    best_path = run_dir / "best.pt"

    def check(iteration, frames, best):
        """A short evaluation on the validation simulators; returns its mean and the (possibly new) best."""
        res = run_protocol(cfg.train.eval_simulators, 1, cfg.variant, eval_policy, seed=check_seed)
        if keep_best and (best is None or res.mean > best[0]):  # ties keep the earlier controller
            best = (float(res.mean), iteration)
            save_checkpoint({"agent": agent.state_dict(), "iteration": iteration, "frames": frames,
                             "metric": res.mean, "config": plain_cfg,
                             "encoder_path": str(encoder_path)}, best_path)  # load_trained reads it
        return res.mean, best

    # where checks are on (train.eval_every), the untrained controller is checked too (train.check_start): with
    # env.residual and algo.agent.zero_mean_init it is the base controller, which a kept controller must beat
    if cfg.train.eval_every and cfg.train.check_start and iteration == 0:
        start_metric, best = check(0, 0, best)
        logger.log_scalars({"eval/metric": start_metric}, step=0)

    # ---- the loop
    start, deadline = time.time(), time.time() + 3600.0 * cfg.train.max_wall_hours
    bar = tqdm(total=total_frames, initial=frames, unit="frames", dynamic_ncols=True, desc=f"{cfg.exp_name}/{cfg.variant}")
    t_collect = time.time()
    for batch in (collector if frames < total_frames else ()):  # a finished run only re-evaluates
        collect_s = time.time() - t_collect
        t0 = time.time()
        delivered = {"collector/workers": batch.shape[0] if batch.ndim == 3 else 1}
        batch = batch.reshape(-1, batch.shape[-1])  # (workers x scenes, steps): one trajectory per row
        delivered["collector/whole_episodes"] = whole_episodes(batch)
        stats = buffer.extend(batch)
        losses = []
        for _ in range(cfg.train.updates_per_iteration):
            sample = buffer.sample(cfg.train.num_trajectories, cfg.train.steps_per_trajectory)
            losses.append(updater.update(sample))
        update_s = time.time() - t0
        iteration += 1
        frames += batch.numel()
        if getattr(behaviour, "active", False) and frames >= prefill_frames:
            behaviour.finish()  # demonstrations done: the learner acts from the next episode on
        collector.update_policy_weights_()  # (carries the switch to multi-process workers)
        synced = remote_weights_in_sync(collector, behaviour)  # Ray: read back from every worker
        if synced is not None:
            delivered["collector/weights_in_sync"] = synced
        returns = batch["next", "reward"].sum(-2).reshape(-1)
        ends = env.episode_metric(batch[:, -1]["next"]).reshape(-1)
        shown = (batch["demonstration"][:, 0].reshape(-1) if "demonstration" in batch.keys()
                 else torch.zeros_like(returns, dtype=torch.bool))  # episodes the demonstrator acted in
        metrics = {"train/episode_return": returns[~shown], "train/metric": ends[~shown],
                   "train/demo_return": returns[shown], "train/demo_metric": ends[shown]}
        metrics = {k: float(v.mean()) for k, v in metrics.items() if v.numel()}  # the learner's, the demonstrator's
        metrics.update({
            "train/relabeled": stats["relabeled"],
            "train/buffer_trajectories": len(buffer),
            "time/collect_s": collect_s, "time/update_s": update_s, **delivered,
        })
        for key in losses[0] if losses else ():
            metrics[f"train/{key}"] = float(np.mean([m[key] for m in losses]))
        metrics["train/alpha"] = float(agent.loss_module.sac_loss.log_alpha.detach().exp())
        if cfg.train.eval_every and iteration % cfg.train.eval_every == 0:
            metrics["eval/metric"], best = check(iteration, frames, best)
        logger.log_scalars(metrics, step=frames)
        bar.update(batch.numel())
        bar.set_postfix(ret=f"{metrics.get('train/episode_return', float('nan')):.2f}",
                        metric=f"{metrics.get('train/metric', float('nan')):.2f}",
                        collect=f"{collect_s:.0f}s", update=f"{update_s:.0f}s")
        collector.set_seed(iteration_seed(cfg.seed, iteration))
        done = frames >= total_frames or time.time() > deadline
        if done or iteration % cfg.train.checkpoint_every == 0:
            save_checkpoint({
                "iteration": iteration, "frames": frames, "agent": agent.state_dict(),
                "optimizer": updater.optimizer.state_dict(), "buffer": buffer.state_dict(), "rng": rng_state(),
                "logger_run_id": logger.run_id, "config": plain_cfg,
                "encoder_path": str(encoder_path), "best": best,
                "train_seconds": earlier_s + time.time() - start,
            }, ckpt_path)
        if done:
            break
        t_collect = time.time()
    bar.close()
    collector.shutdown()
    train_hours = (earlier_s + time.time() - start) / 3600.0  # over every process of the run

    # ---- the controller to evaluate: the last one, or the best-checked one (train.keep_best)
    selected = iteration
    if keep_best and best is not None and best_path.is_file():
        kept = load_checkpoint(best_path)
        agent.load_state_dict(kept["agent"])
        selected = int(kept["iteration"])
        which = "the last" if selected == iteration else f"not the last ({iteration})"
        print(f"evaluating the controller of iteration {selected} (check {kept['metric']:.3f} on "
              f"{cfg.train.eval_simulators} validation simulators), {which}")

    # ---- final evaluation: the protocol for the agent and the scripted baseline, then both at each transfer setting
    ev = cfg.evaluation
    results = [run_protocol(ev.num_simulators, ev.trials, cfg.variant, eval_policy)]
    # the scripted baseline acts in absolute actions, so on an env without env.residual (wrapping the
    # evaluation env's own benchmark env: the same simulators, not a second compile of them)
    baseline_env = eval_env
    if ev.scripted and cfg.env.residual:
        baseline_env = make_training_env({**eval_env_config(cfg), "residual": None}, ev.batch_size, cfg.seed,
                                         encoder_path, task_repr, base_env=eval_env.base_env)
    if ev.scripted:  # a sweep evaluates the scripted baseline in one of its runs only
        results.append(run_protocol(ev.num_simulators, ev.trials, "scripted", make_scripted_policy(baseline_env),
                                    baseline_env))
    for setting in ev.transfer:
        env_cfg = eval_env_config(cfg)
        env_cfg["distribution"].update(setting)
        tenv = make_training_env(env_cfg, ev.batch_size, cfg.seed, encoder_path, task_repr)
        tag = ",".join(f"{k}={v}" for k, v in setting.items())
        results.append(run_protocol(ev.num_simulators, ev.trials, f"{cfg.variant} [{tag}]", eval_policy, tenv))
        if ev.scripted:  # the scripted baseline on the setting's same simulators, so the two are paired there too
            benv = tenv if not cfg.env.residual else make_training_env({**env_cfg, "residual": None}, ev.batch_size,
                                                                       cfg.seed, encoder_path, task_repr,
                                                                       base_env=tenv.base_env)
            results.append(run_protocol(ev.num_simulators, ev.trials, f"scripted [{tag}]",
                                        make_scripted_policy(benv), benv))
        tenv.close(raise_if_closed=False)  # its simulators go to the next env of the same configuration
    # results.md and results.json; the trained controller is paired with the scripted one on the same simulators
    run = TrainingRun(iterations=iteration, frames=frames, train_hours=round(train_hours, 3),
                      selected_iteration=selected, best_check=best[0] if best else None)
    summary = write_results(run_dir, results, training=run)
    logger.log_scalars({f"final/{r.label}": r.mean for r in results}, step=frames)

    # ---- video and curves
    if cfg.video.enabled:
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            video, _ = record_episode(eval_env, eval_policy, run_dir / "videos" / f"{cfg.variant}.mp4",
                                      size=cfg.video.size, fps=cfg.video.fps)
        logger.log_video_file("eval/video", video, step=frames)
        summary["video"] = str(video)
    if cfg.video.enabled and ev.scripted:
        scripted_video, _ = record_episode(baseline_env, make_scripted_policy(baseline_env),
                                           run_dir / "videos" / "scripted.mp4", size=cfg.video.size,
                                           fps=cfg.video.fps)
        summary["scripted_video"] = str(scripted_video)
    png = plot_curves(logger, CURVES, run_dir / "curves.png", title=f"{cfg.exp_name} / {cfg.variant}")
    summary["curves"] = str(png) if png else None
    logger.finish()
    for built in (env, eval_env):  # their simulators go to the next env of the same configuration in this process
        built.close(raise_if_closed=False)
    print(comparison_table(results))
    print(json.dumps(printable(summary)))
    return summary


@hydra.main(version_base="1.3", config_path="../configs", config_name="scoop")
def main(cfg: DictConfig) -> None:
    train(cfg)


if __name__ == "__main__":
    main()
