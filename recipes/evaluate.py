"""The paper's evaluation protocol (Tables 6 and 7) for trained checkpoints and the scripted baseline.

    python recipes/evaluate.py 'checkpoints={meta-RL: runs/scoop/meta_sac/X/best.pt, SAC: runs/scoop/sac_random/Y/best.pt}'
    python recipes/evaluate.py settings=[train] num_simulators=20 trials=3          # scripted baseline only
    python recipes/evaluate.py ... '+setting_overrides.res256={resolutions: [256]}' settings=[train,res256]
    python recipes/evaluate.py env=balance3d 'checkpoints={meta: runs/balance3d/meta_sac/X/best.pt}' \\
        '+setting_overrides.res160={resolutions: [160]}' settings=[train,res160] 'options={cuboid_enabled: false}'

For every setting (the training distribution, 512^2, SPH, ...), each method
runs ``num_simulators`` unseen simulators x ``trials`` episodes; the trained
controllers adapt z online from each episode's first tuples. Writes
``results.md`` (Table 6/7 form: one row per method and setting, the paired
differences, then the per-simulator tables) and ``results.json`` (the schema
of :mod:`torchrl_fluid.training.results`, as ``recipes/train.py`` writes it),
and a video per method.
"""
from __future__ import annotations

import json
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_fluid.evaluation import comparison_table, evaluate, record_episode
from torchrl_fluid.sim import init_taichi
from torchrl_fluid.training import (load_checkpoint, load_trained, make_base_env, make_scripted_policy,
                                    refuse_other_ball_counts)
from torchrl_fluid.training.config import EvaluateConfig, as_plain, parse
from torchrl_fluid.training.config.sections import split_setting
from torchrl_fluid.training.results import printable, write_results


@hydra.main(version_base="1.3", config_path="../configs", config_name="evaluate")
def main(hydra_cfg: DictConfig) -> None:
    cfg = parse(EvaluateConfig, hydra_cfg)  # every value checked before anything is built
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    init_taichi(cfg.taichi.arch, num_threads=cfg.taichi.num_threads)
    checkpoints = cfg.labelled_checkpoints()
    settings = {s: split_setting(cfg.setting_overrides[s]) for s in cfg.settings}  # (distribution, env) overrides
    B = cfg.batch_size
    for path in checkpoints.values():  # a keep_best run reports best.pt's controller, not checkpoint.pt's
        kept = Path(path).parent / "best.pt"
        if Path(path).name == "checkpoint.pt" and kept.is_file():
            print(f"note: {path} holds the run's last controller; its results.json reports the kept one, {kept}")
    results = []
    refuse_other_ball_counts(checkpoints, settings)
    for setting, (dist, env_over) in settings.items():
        for label, path in checkpoints.items():
            env, agent, _ = load_trained(path, B, distribution=dist, seed=cfg.seed, env_overrides=env_over,
                                         options=cfg.options)
            policy = agent.policy(online=True)
            with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
                results.append(evaluate(env, policy, cfg.num_simulators, cfg.trials, cfg.seed,
                                        label=f"{label} [{setting}]", progress=cfg.progress, protocol=cfg.protocol))
                if cfg.video:
                    record_episode(env, policy, run_dir / "videos" / f"{label}_{setting}.mp4")
            env.close()  # its simulators go to the next env of the same configuration: no compile there
        if cfg.scripted:
            env_cfg = as_plain(cfg.env)
            if checkpoints:  # the scripted baseline on the trained runs' env
                env_cfg = load_checkpoint(next(iter(checkpoints.values())))["config"]["env"]
            env_cfg["distribution"] = {**env_cfg.get("distribution", {}), **dist}
            env_cfg.update(env_over)
            env_cfg["options"] = {**env_cfg.get("options", {}), **(cfg.options or {})}
            env = make_base_env(env_cfg, B, cfg.seed)
            policy = make_scripted_policy(env)
            results.append(evaluate(env, policy, cfg.num_simulators, cfg.trials, cfg.seed,
                                    label=f"scripted [{setting}]", progress=cfg.progress, protocol=cfg.protocol))
            if cfg.video:
                record_episode(env, policy, run_dir / "videos" / f"scripted_{setting}.mp4")
            env.close()
    # results.md and results.json: each trained controller paired with the scripted one on each setting's simulators
    summary = write_results(run_dir, results)
    print(comparison_table(results))
    print(json.dumps(printable(summary)))


if __name__ == "__main__":
    main()
