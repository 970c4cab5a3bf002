"""gymnasium faces of the 2D benchmarks: one scene, numpy in and out.

Registered on ``import torchrl_fluid`` as ``torchrl_fluid/Scoop2D-v0`` and
``torchrl_fluid/TargetedScoop2D-v0``::

    import gymnasium as gym, torchrl_fluid
    env = gym.make("torchrl_fluid/Scoop2D-v0", obs_grid=(64, 64))
    obs, info = env.reset(seed=0)

Keyword arguments go to the TorchRL env (see :func:`torchrl_fluid.make_env`).
The observation is a Dict of the env's policy inputs; the drawn simulator
parameters are in ``info["sim_params"]``.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from ..sim import ensure_taichi


class FluidGymEnv(gym.Env):
    """A single-scene gymnasium.Env over a batched TorchRL benchmark env.

    Args:
        name: "Scoop2D" or "TargetedScoop2D".
        render_mode: None or "rgb_array".
        **kwargs: options of :func:`torchrl_fluid.make_env`.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, name: str, render_mode: str | None = None, **kwargs):
        from .registry import make_env

        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array'; got {render_mode!r}")
        ensure_taichi("cpu")
        self.render_mode = render_mode
        self.env = make_env(name, batch_size=1, **kwargs)
        N = self.env.num_balls
        H, W = self.env.obs_grid
        self.observation_space = spaces.Dict({
            "velocity": spaces.Box(-np.inf, np.inf, (2, H, W), np.float32),
            "spoon": spaces.Box(-np.inf, np.inf, (6,), np.float32),
            "balls": spaces.Box(-np.inf, np.inf, (N, 6), np.float32),
            "ball_mask": spaces.MultiBinary(N),
            "in_spoon": spaces.MultiBinary(N),
            "task": spaces.Box(0.0, 1.0, (N,), np.float32),
        })
        self.action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self._td = None

    def _obs(self, td) -> dict:
        return {
            "velocity": td["velocity"][0].numpy().astype(np.float32),
            "spoon": td["spoon"][0].numpy().astype(np.float32),
            "balls": td["balls"][0].numpy().astype(np.float32),
            "ball_mask": td["ball_mask"][0].numpy().astype(np.int8),
            "in_spoon": td["in_spoon"][0].numpy().astype(np.int8),
            "task": td["task"][0].numpy().astype(np.float32),
        }

    def _info(self, td) -> dict:
        sp = td["sim_params"][0]
        info = {k: v.numpy() for k, v in sp.items()}
        return {"sim_params": info, "step_count": int(td["step_count"][0, 0]), "diverged": bool(td["diverged"][0, 0])}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.env.set_seed(int(seed))
        elif self._td is None:
            self.env.set_seed(int(self.np_random.integers(2**31 - 1)))
        task = (options or {}).get("task")
        if task is not None:
            from tensordict import TensorDict

            td = self.env.reset(TensorDict(task=torch.as_tensor(np.asarray(task), dtype=torch.float32).reshape(1, -1), batch_size=[1]))
        else:
            td = self.env.reset()
        self._td = td
        return self._obs(td), self._info(td)

    def step(self, action):
        if self._td is None:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action, dtype=np.float32)
        if a.shape != (3,):
            raise ValueError(f"action must have shape (3,) (spoon acceleration x, y, angle in [-1, 1]); got {a.shape}")
        td = self._td.clone()
        td.set("action", torch.from_numpy(a.copy()).reshape(1, 3))
        out = self.env.step(td).get("next")
        self._td = out
        reward = float(out["reward"][0, 0])
        return self._obs(out), reward, bool(out["terminated"][0, 0]), bool(out["truncated"][0, 0]), self._info(out)

    def render(self):
        if self.render_mode == "rgb_array":
            return self.env.render(0)
        return None
