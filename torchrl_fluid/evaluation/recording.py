"""One episode of a policy as a video, in one call (the recipes' ``videos/``)."""
from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDict

from ..utils.video import save_video


@torch.no_grad()
def record_episode(env, policy, path: str | Path, scene: int = 0, max_steps: int | None = None,
                   frame_every: int = 1, size: int = 320, fps: int = 30) -> tuple[Path, TensorDict]:
    """Run one episode from a reset and write scene ``scene``'s frames to ``path`` (.mp4 or .gif).

    ``env`` is a benchmark env (it needs ``render(scene, size=...)`` and ``max_steps``).
    Returns the written path and the stacked rollout tensordict.
    """
    steps = env.max_steps if max_steps is None else int(max_steps)
    td = env.reset()
    frames = [env.render(scene, size=size)]
    tds = []
    for t in range(steps):
        td = policy(td)
        td = env.step(td)
        tds.append(td.clone())
        if (t + 1) % frame_every == 0:
            frames.append(env.render(scene, size=size))
        nxt = td.get("next")
        if bool(nxt.get("done")[scene].all()):
            break
        td = nxt.exclude("reward")  # the next step's input: observations and done flags
    written = save_video(frames, Path(path), fps=fps)
    return written, torch.stack(tds, 0)
