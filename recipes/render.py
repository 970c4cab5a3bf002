"""Render a trained controller on a high-resolution (512^2) or SPH simulator, after adapting z there.

    python recipes/render.py checkpoint=runs/scoop/meta_sac/X/best.pt                       # 512^2 MPM
    python recipes/render.py checkpoint=... solver=sph resolution=216 out=sph.mp4            # zero-shot SPH

Train at low resolution, render at high: one simulator is drawn from the
run's distribution at ``resolution`` with ``solver``; the controller first
runs ``adaptation_trajectories`` exploratory episodes on it, feeding the
first T tuples of each to its context (the paper's protocol), then acts with
the adapted z (its mean, deterministic actions) in the recorded episode.
"""
from __future__ import annotations

import json
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_fluid.evaluation import record_episode
from torchrl_fluid.sim import init_taichi
from torchrl_fluid.training import load_trained
from torchrl_fluid.training.config import RenderConfig, parse


@hydra.main(version_base="1.3", config_path="../configs", config_name="render")
def main(hydra_cfg: DictConfig) -> None:
    cfg = parse(RenderConfig, hydra_cfg)  # every value checked before anything is built
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    init_taichi(cfg.taichi.arch, num_threads=cfg.taichi.num_threads)
    torch.manual_seed(cfg.seed)
    env, agent, train_cfg = load_trained(cfg.checkpoint, 1, seed=cfg.seed,
                                         distribution={"resolutions": [cfg.resolution], "solvers": [cfg.solver]})
    # one unseen simulator, replayed for every episode below
    params, variant = env.distribution.sample(1, env.num_balls, env.num_balls,
                                              generator=torch.Generator().manual_seed(cfg.seed))
    policy = agent.policy(online=True, reset_on_init=False)  # the context spans episodes on this simulator
    policy.reset_context()
    returns = []
    with torch.no_grad():
        with set_exploration_type(ExplorationType.RANDOM):
            for _ in range(cfg.adaptation_trajectories):
                env.set_next_simulators(params, variant)
                policy.start_trajectory()
                roll = env.rollout(env.max_steps, policy, break_when_any_done=True)
                returns.append(float(roll["next", "reward"].sum()))
        if agent.context_encoder is not None and cfg.adaptation_trajectories:
            policy.online = False  # act with the adapted z; the recorded episode does not change it
        env.set_next_simulators(params, variant)
        policy.start_trajectory()
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            out = Path(cfg.out)
            video, rollout = record_episode(env, policy, out if out.is_absolute() else run_dir / out,
                                            size=cfg.size, fps=cfg.fps)
    final = rollout[-1]["next"]
    summary = {"video": str(video), "resolution": cfg.resolution, "solver": cfg.solver,
               "adaptation_returns": returns, "return": float(rollout["next", "reward"].sum()),
               env.metric_name: float(env.episode_metric(final)[0]), "steps": int(rollout.shape[0])}
    (run_dir / "render.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
