"""Pretrain the velocity autoencoder (paper 4.1, Table 3) on random-action fields of a benchmark env.

    python recipes/pretrain_encoder.py                                  # 32x32 fields of 64^2 Scoop2D
    python recipes/pretrain_encoder.py env.obs_grid=[128,128] env.distribution.resolutions=[128] \
        encoder.num_fields=80000 encoder.epochs=50 out=/data/velocity_encoder_128.pt   # the paper's size

Writes the encoder (with its config, so loading rebuilds the shapes) and a JSON
line with the held-out reconstruction error beside the zero-field baseline.
Training recipes take it as ``encoder.path=...``.
"""
from __future__ import annotations

import json
import random
from pathlib import Path

import hydra
import numpy as np
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from torchrl_fluid.sim import init_taichi
from torchrl_fluid.training import pretrain_encoder
from torchrl_fluid.training.config import PretrainEncoderConfig, parse


@hydra.main(version_base="1.3", config_path="../configs", config_name="pretrain_encoder")
def main(hydra_cfg: DictConfig) -> None:
    cfg = parse(PretrainEncoderConfig, hydra_cfg)  # every value checked before anything is built
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    init_taichi(cfg.taichi.arch, num_threads=cfg.taichi.num_threads)
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    random.seed(cfg.seed)
    out = Path(cfg.out)
    out = out if out.is_absolute() else run_dir / out
    path, history = pretrain_encoder(cfg.env, cfg.encoder, out, cfg.seed)
    summary = {"encoder": str(path), "num_fields": history["num_fields"], "epochs": len(history["train_loss"]),
               "train_loss": round(history["train_loss"][-1], 6), "val_loss": history.get("val_loss"),
               "val_zero_baseline": history.get("val_zero_baseline"), "val_explained": history.get("val_explained"),
               "num_held_out": history.get("num_held_out")}
    (run_dir / "encoder.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
