"""The paper's evaluation protocol (Tables 6 and 7) for trained checkpoints and the scripted baseline.

    python recipes/evaluate.py 'checkpoints={meta-RL: runs/scoop/meta_sac/X/best.pt, SAC: runs/scoop/sac_random/Y/best.pt}'
    python recipes/evaluate.py settings=[train] num_simulators=20 trials=3          # scripted baseline only
    python recipes/evaluate.py ... '+setting_overrides.res256={resolutions: [256]}' settings=[train,res256]

For every setting (the training distribution, 512^2, SPH, ...), each method
runs ``num_simulators`` unseen simulators x ``trials`` episodes; the trained
controllers adapt z online from each episode's first tuples. Writes
``results.md`` (Table 6/7 form: one row per method and setting, then the
per-simulator tables) and ``results.json``, and a video per method.
"""
from __future__ import annotations

import json
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_fluid.evaluation import (can_pair, comparison_table, evaluate, paired_difference, paired_table,
                                      record_episode, without_episodes)
from torchrl_fluid.sim import init_taichi
from torchrl_fluid.training import load_trained, make_base_env, make_scripted_policy


@hydra.main(version_base="1.3", config_path="../configs", config_name="evaluate")
def main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    init_taichi(cfg.taichi.arch, num_threads=cfg.taichi.num_threads)
    checkpoints = OmegaConf.to_container(cfg.checkpoints, resolve=True) if cfg.checkpoints else {}
    if isinstance(checkpoints, list):
        checkpoints = {Path(p).parent.name: p for p in checkpoints}
    if not checkpoints and not cfg.scripted:
        raise ValueError("nothing to evaluate: give checkpoints={label: path} and/or scripted=true")
    overrides = OmegaConf.to_container(cfg.setting_overrides, resolve=True)
    unknown = [s for s in cfg.settings if s not in overrides]
    if unknown:
        raise ValueError(f"unknown settings {unknown}; defined in setting_overrides: {sorted(overrides)}")
    settings = {s: overrides[s] for s in cfg.settings}
    B = int(cfg.batch_size)
    for path in checkpoints.values():  # a keep_best run reports best.pt's controller, not checkpoint.pt's
        kept = Path(path).parent / "best.pt"
        if Path(path).name == "checkpoint.pt" and kept.is_file():
            print(f"note: {path} holds the run's last controller; its results.json reports the kept one, {kept}")
    results, per_setting = [], {}
    for setting, dist in settings.items():
        rows = []
        for label, path in checkpoints.items():
            env, agent, _ = load_trained(path, B, distribution=dist, seed=int(cfg.seed))
            policy = agent.policy(online=True)
            with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
                res = evaluate(env, policy, int(cfg.num_simulators), int(cfg.trials), int(cfg.seed), label=f"{label} [{setting}]",
                               progress=bool(cfg.progress))
                if cfg.video:
                    record_episode(env, policy, run_dir / "videos" / f"{label}_{setting}.mp4")
            rows.append(res)
        if cfg.scripted:
            env_cfg = OmegaConf.to_container(cfg.env, resolve=True)
            if checkpoints:  # the scripted baseline on the trained runs' env
                from torchrl_fluid.training import load_checkpoint

                env_cfg = load_checkpoint(next(iter(checkpoints.values())))["config"]["env"]
            env_cfg["distribution"] = {**env_cfg.get("distribution", {}), **dist}
            env = make_base_env(env_cfg, B, int(cfg.seed))
            policy = make_scripted_policy(env)
            res = evaluate(env, policy, int(cfg.num_simulators), int(cfg.trials), int(cfg.seed), label=f"scripted [{setting}]",
                           progress=bool(cfg.progress))
            if cfg.video:
                record_episode(env, policy, run_dir / "videos" / f"scripted_{setting}.mp4")
            rows.append(res)
        per_setting[setting] = rows
        results.extend(rows)
    # each trained controller against the scripted one, on the same simulators of each setting
    pairs = [paired_difference(r, rows[-1]) for rows in per_setting.values() if cfg.scripted
             for r in rows[:-1] if can_pair(r, rows[-1])]
    text = [comparison_table(results), ""] + ([paired_table(pairs), ""] if pairs else [])
    for r in results:
        text += [f"### {r.label}", "", r.table(), ""]
    (run_dir / "results.md").write_text("\n".join(text))
    (run_dir / "results.json").write_text(json.dumps([r.summary() for r in results], indent=2))
    print(comparison_table(results))
    brief = [without_episodes(r.summary()) for r in results]
    print(json.dumps({"run_dir": str(run_dir), "results": brief, "paired": pairs}))


if __name__ == "__main__":
    main()
