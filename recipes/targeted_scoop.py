"""Train the paper's controller on targeted scooping (section 5.2) and evaluate it as Table 7 does.

    python recipes/targeted_scoop.py                          # 4 bad balls, task representation + HER
    python recipes/targeted_scoop.py env.num_bad=6
    python recipes/targeted_scoop.py experiment=no_her        # Figure 9 ablations
    python recipes/targeted_scoop.py experiment=no_task_repr

The loop is :func:`scoop.train`'s (read it there): only the config differs
(``configs/targeted_scoop.yaml``: the TargetedScoop2D env, a trajectory-HER
buffer, success rate as the metric).
"""
from __future__ import annotations

import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scoop import train  # noqa: E402  (the shared training loop of the 2D benchmarks)


@hydra.main(version_base="1.3", config_path="../configs", config_name="targeted_scoop")
def main(cfg: DictConfig) -> None:
    train(cfg)


if __name__ == "__main__":
    main()
