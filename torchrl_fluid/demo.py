"""The main job until training lands: a scripted scoop, simulated on CPU, saved as video and PNG.

Run ``python -m torchrl_fluid.demo --help`` for options. It builds a
:class:`~torchrl_fluid.sim.MPMSimulator2D`, drives the spoon with
:class:`~torchrl_fluid.sim.ScriptedScoop`, and writes ``scoop.mp4`` (or
``.gif``), ``scoop.png`` (the last frame) and prints what ended in the spoon.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from .sim import MPM2DConfig, MPMSimulator2D, SceneParams2D, ScriptedScoop, init_taichi
from .sim.layout import pool_box
from .utils.video import save_png, save_video


def run_scripted_scoop(
    resolution: int = 96,
    steps: int = 150,
    seed: int = 0,
    density_ratio: float = 0.7,
    gravity: float = 40.0,
    stiffness: float = 800.0,
    num_balls: int = 5,
    frame_every: int = 2,
    size: int = 320,
    arch: str = "cpu",
):
    """Simulate one scripted scoop; return (frames, final SimState2D, seconds)."""
    init_taichi(arch=arch)
    cfg = MPM2DConfig(resolution=resolution, batch_size=1, max_balls=max(num_balls, 1))
    sim = MPMSimulator2D(cfg)
    params = SceneParams2D.default(1, max_balls=cfg.max_balls, num_balls=num_balls, gravity=gravity,
                                   stiffness=stiffness, density_ratio=density_ratio)
    sim.reset(params, generator=torch.Generator().manual_seed(seed))
    _, _, y0, y1 = pool_box(cfg)
    ctrl = ScriptedScoop(1, water_level=y1, floor=y0, accel_bounds=cfg.spoon_acceleration_bounds)
    frames = [sim.render(0, size=size)]
    start = time.perf_counter()
    for t in range(steps):
        sim.step(ctrl.from_state(sim.state(grid=False)))
        if (t + 1) % frame_every == 0:
            frames.append(sim.render(0, size=size))
    return frames, sim.state(grid=False), time.perf_counter() - start


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="demo_output", help="folder for scoop.mp4 and scoop.png")
    ap.add_argument("--resolution", type=int, default=96)
    ap.add_argument("--steps", type=int, default=150, help="control steps of 0.012 s")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--density-ratio", type=float, default=0.7)
    ap.add_argument("--gravity", type=float, default=40.0)
    ap.add_argument("--stiffness", type=float, default=800.0)
    ap.add_argument("--format", choices=("mp4", "gif"), default="mp4")
    ap.add_argument("--arch", default="cpu")
    args = ap.parse_args(argv)
    frames, state, seconds = run_scripted_scoop(
        resolution=args.resolution, steps=args.steps, seed=args.seed, density_ratio=args.density_ratio,
        gravity=args.gravity, stiffness=args.stiffness, arch=args.arch,
    )
    out = Path(args.out)
    video = save_video(frames, out / f"scoop.{args.format}", fps=30)
    png = save_png(frames[-1], out / "scoop.png")
    summary = {
        "video": str(video), "png": str(png), "balls_in_spoon": int(state.in_spoon.sum()),
        "control_steps": args.steps, "simulated_seconds": round(float(state.time[0]), 3),
        "wall_seconds": round(seconds, 2), "resolution": args.resolution,
    }
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
