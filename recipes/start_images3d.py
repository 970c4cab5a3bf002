"""The start state of each 3D benchmark as a PNG (front view above the top view), for the docs.

    python recipes/start_images3d.py [--out docs/img] [--resolution 80] [--steps 40] [--size 640]

Each benchmark is reset with seed 0 at ``--resolution`` cells along x and run
``--steps`` control steps with its scripted controller, so the jets show; the
front (x-y) and top (x-z) views of scene 0 are stacked into
``<out>/<benchmark>_start.png`` (balance3d, juggle3d, music_player3d).
"""
from __future__ import annotations

import argparse
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import torch
from torchrl.envs.utils import step_mdp

from torchrl_fluid.envs import make_env
from torchrl_fluid.envs.scripted3d import SCRIPTED_3D

FILES = {"Balance3D": "balance3d", "Juggle3D": "juggle3d", "MusicPlayer3D": "music_player3d"}


def start_image(name: str, resolution: int, steps: int, size: int) -> np.ndarray:
    extra = {"cuboid_enabled": False} if name == "Balance3D" else {}
    env = make_env(name, batch_size=1, seed=0, distribution={"resolutions": (resolution,)}, **extra)
    policy = SCRIPTED_3D[name].from_env(env)
    td = env.reset()
    with torch.no_grad():
        for _ in range(steps):
            td = step_mdp(env.step(policy(td)))
    front, top = env.render(0, size=size), env.render(0, size=size, view="top")
    env.close()
    gap = np.full((4, size, 3), 255, np.uint8)
    return np.concatenate([front, gap, top], 0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("docs/img"))
    parser.add_argument("--resolution", type=int, default=80)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--size", type=int, default=640)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for name, stem in FILES.items():
        path = args.out / f"{stem}_start.png"
        imageio.imwrite(path, start_image(name, args.resolution, args.steps, args.size))
        print(path)


if __name__ == "__main__":
    main()
