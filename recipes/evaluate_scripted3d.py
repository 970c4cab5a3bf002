"""The hand-designed controllers of the 3D benchmarks against zero flux, by the paper's protocol.

    python recipes/evaluate_scripted3d.py benchmark=Balance3D resolutions=[80,120,160]
    python recipes/evaluate_scripted3d.py benchmark=Juggle3D num_simulators=20
    python recipes/evaluate_scripted3d.py benchmark=MusicPlayer3D 'env={melodies: [twinkle, ode_to_joy]}'

For each resolution, every policy (``scripted``: the benchmark's controller of
:mod:`torchrl_fluid.envs.scripted3d`; ``zero_flux``: spouts at rest, no water)
runs ``num_simulators`` unseen simulators x ``trials`` episodes drawn with
``seed``, so the two face the same simulators and the difference is paired
simulator by simulator. The metric is the benchmark's own (Balance3D: frames
balanced; Juggle3D: swaps completed; MusicPlayer3D: hit rate). Writes
``results.md`` (the comparison, the paired differences, the per-simulator
tables) and ``results.json``.
"""
from __future__ import annotations

import json
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torchrl_fluid.envs import ENVS_3D, make_env
from torchrl_fluid.envs.scripted3d import SCRIPTED_3D, ZeroFluxPolicy
from torchrl_fluid.evaluation import comparison_table, evaluate, record_episode
from torchrl_fluid.sim import init_taichi
from torchrl_fluid.training.results import printable, write_results

POLICIES = ("scripted", "zero_flux")


def check(cfg: dict) -> None:
    """ValueError naming every bad value of the config before anything is built."""
    problems = []
    if cfg["benchmark"] not in ENVS_3D:
        problems.append(f"benchmark must be one of {sorted(ENVS_3D)}; got {cfg['benchmark']!r}")
    bad = [p for p in cfg["policies"] if p not in POLICIES]
    if bad or not cfg["policies"]:
        problems.append(f"policies must be a non-empty list of {list(POLICIES)}; got {cfg['policies']!r}")
    if not cfg["resolutions"] or not all(isinstance(r, int) and r > 0 for r in cfg["resolutions"]):
        problems.append(f"resolutions must be a non-empty list of cell counts along x; got {cfg['resolutions']!r}")
    for key in ("num_simulators", "trials", "batch_size"):
        if not isinstance(cfg[key], int) or cfg[key] < 1:
            problems.append(f"{key} must be an int >= 1; got {cfg[key]!r}")
    if not isinstance(cfg["env"], dict):
        problems.append(f"env must be a mapping of make_env options; got {cfg['env']!r}")
    if problems:
        raise ValueError("bad evaluate_scripted3d config:\n  " + "\n  ".join(problems))


def make_policy(name: str, env):
    return SCRIPTED_3D[type(env).__name__].from_env(env) if name == "scripted" else ZeroFluxPolicy()


@hydra.main(version_base="1.3", config_path="../configs", config_name="evaluate_scripted3d")
def main(hydra_cfg: DictConfig) -> None:
    cfg = OmegaConf.to_container(hydra_cfg, resolve=True)
    check(cfg)
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    init_taichi(cfg["taichi"]["arch"], num_threads=cfg["taichi"]["num_threads"])
    results = []
    for res in cfg["resolutions"]:
        options = dict(cfg["env"])
        options["distribution"] = {**options.get("distribution", {}), "resolutions": (res,)}
        env = make_env(cfg["benchmark"], batch_size=cfg["batch_size"], seed=cfg["seed"], **options)
        for name in cfg["policies"]:
            policy = make_policy(name, env)
            label = f"{'scripted' if name == 'scripted' else 'zero flux'} [res{res}]"
            with torch.no_grad():
                results.append(evaluate(env, policy, cfg["num_simulators"], cfg["trials"], cfg["seed"],
                                        label=label, progress=cfg["progress"]))
            if cfg["video"]:
                record_episode(env, policy, run_dir / "videos" / f"{name}_res{res}.mp4")
        env.close()
    summary = write_results(run_dir, results)
    print(comparison_table(results))
    print(json.dumps(printable(summary)))


if __name__ == "__main__":
    main()
