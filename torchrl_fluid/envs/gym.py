"""gymnasium face of the benchmarks: one scene, numpy in and out.

Registered on ``import torchrl_fluid`` as ``torchrl_fluid/Scoop2D-v0``,
``torchrl_fluid/TargetedScoop2D-v0``, ``torchrl_fluid/Balance3D-v0``,
``torchrl_fluid/Juggle3D-v0`` and ``torchrl_fluid/MusicPlayer3D-v0``::

    import gymnasium as gym, torchrl_fluid
    env = gym.make("torchrl_fluid/Scoop2D-v0", obs_grid=(64, 64))
    obs, info = env.reset(seed=0)

``gym.make_vec(id, num_envs=B)`` gives the batched vector env of
:mod:`.gym_vector` (B scenes of one simulator).

Keyword arguments go to the TorchRL env (see :func:`torchrl_fluid.make_env`).
The observation is a Dict of the env's policy inputs (its ``gym_keys``); the
drawn simulator parameters are in ``info["sim_params"]``.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from torchrl.data import Binary, Bounded

from ..sim import ensure_taichi


def _space(spec) -> spaces.Space:
    """The gymnasium space of one scene's entry of a TorchRL spec (batch dim dropped)."""
    shape = tuple(spec.shape[1:])
    if isinstance(spec, Binary):
        return spaces.MultiBinary(list(shape))
    if isinstance(spec, Bounded):
        low, high = float(spec.space.low.min()), float(spec.space.high.max())
        return spaces.Box(low, high, shape, np.float32)
    return spaces.Box(-np.inf, np.inf, shape, np.float32)


def policy_spaces(env) -> tuple[tuple[str, ...], set[str], spaces.Dict, tuple[int, ...]]:
    """One scene's gymnasium view of a TorchRL benchmark env.

    Returns its observation keys (the env's ``gym_keys``), the keys of those
    that are bool (MultiBinary, given as int8), the observation Dict space and
    the action shape.
    """
    spec = env.observation_spec
    keys = tuple(env.gym_keys)
    binary = {k for k in keys if isinstance(spec[k], Binary)}
    return keys, binary, spaces.Dict({k: _space(spec[k]) for k in keys}), tuple(env.action_spec.shape[1:])


def numpy_observation(td, keys, binary) -> dict:
    """The observation Dict of all scenes of ``td`` as numpy arrays (bool keys as int8)."""
    return {k: td[k].numpy().astype(np.int8 if k in binary else np.float32) for k in keys}


def info_entries(env, td, keys) -> dict:
    """Everything but the observation that ``td`` holds for its scenes, as numpy arrays with the scene dim first.

    ``sim_params`` (the drawn simulator), ``step_count``, ``diverged`` and the
    env's other observation-spec entries that are not policy inputs.
    """
    info = {"sim_params": {k: v.numpy() for k, v in td["sim_params"].items()},
            "step_count": td["step_count"][:, 0].numpy(), "diverged": td["diverged"][:, 0].numpy()}
    for key in env.observation_spec.keys():
        if key not in info and key not in keys:
            info[key] = td[key].numpy()
    return info


class FluidGymEnv(gym.Env):
    """A single-scene gymnasium.Env over a batched TorchRL benchmark env.

    The observation is a Dict of the env's ``gym_keys`` (its policy inputs),
    bool entries as int8 MultiBinary, the rest float32 Boxes; everything else
    the env writes (its ``sim_params``, step count, divergence flag, ...) is
    in ``info``.

    Args:
        name: a :func:`torchrl_fluid.make_env` name ("Scoop2D", "TargetedScoop2D", "Balance3D", "Juggle3D",
            "MusicPlayer3D").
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
        self._keys, self._binary, self.observation_space, self._action_shape = policy_spaces(self.env)
        self.action_space = spaces.Box(-1.0, 1.0, self._action_shape, np.float32)
        self._td = None

    def _obs(self, td) -> dict:
        return {k: v[0] for k, v in numpy_observation(td, self._keys, self._binary).items()}

    def _info(self, td) -> dict:
        info = info_entries(self.env, td, self._keys)
        one = {k: v[0] for k, v in info.items() if k != "sim_params"}  # the one scene's entries
        one["sim_params"] = {k: v[0] for k, v in info["sim_params"].items()}
        one["step_count"], one["diverged"] = int(one["step_count"]), bool(one["diverged"])
        return one

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.env.set_seed(int(seed))
        elif self._td is None:
            self.env.set_seed(int(self.np_random.integers(2**31 - 1)))
        task = (options or {}).get("task")
        if task is not None:
            from tensordict import TensorDict

            task = torch.as_tensor(np.asarray(task), dtype=torch.float32).reshape(1, -1)
            td = self.env.reset(TensorDict({self.env.task_key: task}, batch_size=[1]))
        else:
            td = self.env.reset()
        self._td = td
        return self._obs(td), self._info(td)

    def step(self, action):
        if self._td is None:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action, dtype=np.float32)
        if a.shape != self._action_shape:
            raise ValueError(f"action must have shape {self._action_shape} ({self.env.action_doc}); got {a.shape}")
        td = self._td.clone()
        td.set("action", torch.from_numpy(a.copy()).reshape(1, *self._action_shape))
        out = self.env.step(td).get("next")
        self._td = out
        reward = float(out["reward"][0, 0])
        return self._obs(out), reward, bool(out["terminated"][0, 0]), bool(out["truncated"][0, 0]), self._info(out)

    def render(self):
        if self.render_mode == "rgb_array":
            return self.env.render(0)
        return None

    def close(self):
        """Close the TorchRL env: its compiled simulator goes to the next env of the same configuration."""
        self.env.close(raise_if_closed=False)
