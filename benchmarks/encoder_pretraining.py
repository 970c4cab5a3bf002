"""How much of unseen simulators' velocity fields the pretrained encoder carries, per pretraining choice.

Records random-action fields of the CPU default's env once (``configs/env/scoop2d.yaml``: 64^2 MPM
Scoop2D observed at 32^2, 8 scenes at a time, 50-step episodes, seed 0), and held-out fields of
simulators never trained on (seed 7919, as the recipes' own check): 64^2 MPM, 96^2 MPM and 64^2 SPH.
Then fits Table 3's autoencoder with :func:`torchrl_fluid.modules.pretrain.pretrain_autoencoder` once
per variant below, each on the first ``num_fields`` recorded fields, and prints the explained fraction
(1 - MSE / MSE of predicting zero) on each held-out set, beside a 64-component PCA of the same
training fields (a linear code of the encoder's size). Each variant changes one thing from the row
above it; ``24k_fields`` is the fit of the CPU default (``configs/encoder/pretrain.yaml``). The fields
stay fixed, so the rows differ by the fit alone; ``recipes/pretrain_encoder.py`` measures the default
on held-out simulators of its own.

The last line is one JSON object: ``{variant: {held-out set: explained fraction}}``.

    python benchmarks/encoder_pretraining.py [--variants before mirror] [--cache /tmp/fields]

Recording takes about 6 minutes on 2 cores; ``--cache DIR`` keeps the fields for a rerun. The fits
take 2 to 16 minutes each (an hour in all).
"""
from __future__ import annotations

import argparse
import copy
import json
import time
from pathlib import Path

import torch
from omegaconf import OmegaConf

ROOT = Path(__file__).resolve().parents[1]

#: name -> (num_fields, epochs, negative_slope, lr_milestones, mirror)
VARIANTS = {
    "before": (4000, 15, 0.01, (), False),
    "slope_0.2": (4000, 15, 0.2, (), False),
    "lr_drops": (4000, 15, 0.2, (0.7, 0.9), False),
    "mirror": (4000, 15, 0.2, (0.7, 0.9), True),
    "16k_fields": (16000, 10, 0.2, (0.7, 0.9), True),
    "20_epochs": (16000, 20, 0.2, (0.7, 0.9), True),
    "24k_fields": (24000, 20, 0.2, (0.7, 0.9), True),
}
HELD_OUT = {"mpm64": ({}, 800), "mpm96": ({"resolutions": [96]}, 800), "sph64": ({"solvers": ["sph"]}, 400)}


def record(cache: Path | None, num_fields: int) -> dict[str, torch.Tensor]:
    from torchrl_fluid.training.factories import HELD_OUT_SEED_OFFSET, make_base_env
    from torchrl_fluid.training.velocity_fields import env_velocity_fields

    base = OmegaConf.to_container(OmegaConf.load(ROOT / "configs/env/scoop2d.yaml"))
    wanted = {"train": ({}, num_fields, 0)} | {k: (d, n, HELD_OUT_SEED_OFFSET) for k, (d, n) in HELD_OUT.items()}
    out = {}
    for name, (dist, n, seed) in wanted.items():
        path = cache / f"{name}.pt" if cache else None
        kept = torch.load(path) if path and path.is_file() else None
        if kept is not None and kept.shape[0] >= n:
            out[name] = kept[:n]
            continue
        cfg = copy.deepcopy(base)
        cfg["distribution"].update(dist)
        t = time.perf_counter()
        env = make_base_env(cfg, 8, seed)
        torch.manual_seed(seed)
        out[name] = env_velocity_fields(env, n, episode_steps=50)
        env.close()
        print(f"recorded {n} {name} fields in {time.perf_counter() - t:.0f} s", flush=True)
        if path:
            path.parent.mkdir(parents=True, exist_ok=True)
            torch.save(out[name], path)
    return out


def explained(predict, fields: torch.Tensor) -> float:
    with torch.no_grad():
        return 1.0 - float((predict(fields) - fields).pow(2).mean()) / float(fields.pow(2).mean())


def project(fields: torch.Tensor, basis: torch.Tensor) -> torch.Tensor:
    """``fields`` projected onto the span of ``basis`` (K, C * H * W): a K-component linear code."""
    flat = fields.reshape(fields.shape[0], -1)
    return (flat @ basis.T @ basis).reshape(fields.shape)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--cache", type=Path, default=None, help="folder to keep the recorded fields in")
    args = ap.parse_args()
    from torchrl_fluid.modules import VelocityAEConfig
    from torchrl_fluid.modules.pretrain import pretrain_autoencoder
    from torchrl_fluid.sim import init_taichi

    init_taichi("cpu")
    chosen = {k: VARIANTS[k] for k in args.variants}
    fields = record(args.cache, max(v[0] for v in chosen.values()))
    held = {k: fields[k].float() for k in HELD_OUT}
    results = {}
    for name, (n, epochs, slope, milestones, mirror) in chosen.items():
        train = fields["train"][:n].float()
        pca = results.setdefault("pca64", {})
        if n not in pca:
            basis = torch.linalg.svd(train.reshape(n, -1), full_matrices=False)[2][:64]
            pca[n] = {k: round(explained(lambda u: project(u, basis), v), 3) for k, v in held.items()}
        t = time.perf_counter()
        gen = torch.Generator().manual_seed(0)
        torch.manual_seed(0)
        arch = VelocityAEConfig(**{**VelocityAEConfig.table3((32, 32)).to_dict(), "negative_slope": slope})
        model, _ = pretrain_autoencoder(train, arch, epochs=epochs, generator=gen, val_fraction=0.0,
                                        lr_milestones=milestones, mirror=mirror)
        model.eval()
        results[name] = {k: round(explained(model, v), 3) for k, v in held.items()}
        print(f"{name:<11s} {n:>6d} fields {epochs:>3d} epochs slope {slope:<4} lr drops {list(milestones)!s:<11s} "
              f"mirror {mirror!s:<5s}: " + "  ".join(f"{k} {v:.3f}" for k, v in results[name].items())
              + f"  ({time.perf_counter() - t:.0f} s)", flush=True)
    for n, row in results["pca64"].items():
        print(f"PCA-64 of {n} fields: " + "  ".join(f"{k} {v:.3f}" for k, v in row.items()))
    results["pca64"] = {str(n): row for n, row in results["pca64"].items()}
    print(json.dumps(results))


if __name__ == "__main__":
    main()
