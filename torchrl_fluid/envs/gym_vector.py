"""A gymnasium vector env whose sub-environments are the B scenes of one batched simulator.

``gym.make_vec(id, num_envs=B)`` on a ``torchrl_fluid/...`` id builds this
(its ``vector_entry_point``): one TorchRL env with ``batch_size=B``, so the
B scenes compile one set of kernels and advance in one Taichi call, where
``vectorization_mode="sync"`` builds B single-scene envs that compile and
step one after another (``benchmarks/gym_vector.py`` measures both)::

    import gymnasium as gym, torchrl_fluid
    envs = gym.make_vec("torchrl_fluid/Scoop2D-v0", num_envs=8, obs_grid=(32, 32),
                        distribution={"resolutions": (64,)})
    obs, info = envs.reset(seed=0)
    obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())

Everything follows gymnasium 1.x's vector API: batched spaces of the single
env's spaces, infos as arrays with a ``_key`` mask, the three autoreset modes
(``NEXT_STEP`` by default; a finished scene is reset alone, the others keep
evolving), ``reset(options={"reset_mask": ...})`` and ``render`` returning one
frame per scene. The one difference from ``sync``: the B scenes draw their
simulators from one generator, so ``reset(seed=s)`` takes one int and
reproduces the whole batch (``sync`` seeds env i with ``s + i``).
"""
from __future__ import annotations

import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from tensordict import TensorDict

from ..sim import ensure_taichi
from .gym import info_entries, numpy_observation, policy_spaces


def _vector_info(info: dict, mask: np.ndarray) -> dict:
    """gymnasium's vector info of per-scene arrays: zero where ``mask`` is False, each beside its ``_key`` mask."""
    out = {}
    for key, value in info.items():
        if isinstance(value, dict):
            out[key] = _vector_info(value, mask)
        else:
            value = np.array(value)
            value[~mask] = 0
            out[key] = value
        out[f"_{key}"] = mask.copy()
    return out


def _autoreset_mode(mode) -> AutoresetMode:
    """An ``AutoresetMode`` from itself, its value ("NextStep") or its name in any case ("next_step")."""
    if isinstance(mode, AutoresetMode):
        return mode
    by_name = {m.value.lower(): m for m in AutoresetMode} | {m.name.lower().replace("_", ""): m for m in AutoresetMode}
    found = by_name.get(str(mode).lower().replace("_", ""))
    if found is None:
        raise ValueError(f"autoreset_mode must be one of {[m.value for m in AutoresetMode]} "
                         f"(or their names, e.g. 'next_step'); got {mode!r}")
    return found


class FluidVectorEnv(VectorEnv):
    """B scenes of one batched benchmark env as a ``gymnasium.vector.VectorEnv``.

    Args:
        name: a :func:`torchrl_fluid.make_env` name ("Scoop2D", "TargetedScoop2D", "Balance3D", "Juggle3D",
            "MusicPlayer3D").
        num_envs: scenes B (the sub-environments).
        render_mode: None or "rgb_array" (``render()`` gives one frame per scene).
        autoreset_mode: gymnasium's ``AutoresetMode``, its value or its name ("next_step", "same_step",
            "disabled").
        max_episode_steps: the env's ``max_steps`` (gymnasium's name for it; give one of the two).
        **kwargs: options of :func:`torchrl_fluid.make_env`.
    """

    def __init__(self, name: str, num_envs: int = 1, render_mode: str | None = None,
                 autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
                 max_episode_steps: int | None = None, **kwargs):
        from .registry import make_env

        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array'; got {render_mode!r}")
        self.autoreset_mode = _autoreset_mode(autoreset_mode)
        if max_episode_steps is not None:
            if "max_steps" in kwargs:
                raise ValueError("give max_steps or max_episode_steps, not both")
            kwargs["max_steps"] = max_episode_steps
        ensure_taichi("cpu")
        self.env = make_env(name, batch_size=num_envs, **kwargs)
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.metadata = {"render_modes": ["rgb_array"], "render_fps": 30, "autoreset_mode": self.autoreset_mode}
        self._keys, self._binary, self.single_observation_space, action_shape = policy_spaces(self.env)
        self.single_action_space = spaces.Box(-1.0, 1.0, action_shape, np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._action_shape = (self.num_envs, *action_shape)
        self._ended = np.zeros(self.num_envs, dtype=bool)  # scenes whose episode ended at the last step
        self._started = False
        self._td = None  # the last observation tensordict

    # ------------------------------------------------------------------ reset
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Reset every scene, or those of ``options["reset_mask"]``; ``options["task"]`` sets their tasks.

        ``seed`` is one int (the scenes draw from one generator) and makes the
        whole batch reproducible.
        """
        if seed is not None and not isinstance(seed, (int, np.integer)):
            raise ValueError("the B scenes of one simulator draw from one generator: seed must be one int or None; "
                             f"got {seed!r}")
        super().reset(seed=None if seed is None else int(seed))
        options = dict(options or {})
        mask = self._reset_mask(options.pop("reset_mask", None))
        if seed is not None:
            self.env.set_seed(int(seed))
        elif not self._started:
            self.env.set_seed(int(self.np_random.integers(2**31 - 1)))
        td = self._reset_td(mask, self._td, options.pop("task", None))
        if options:
            raise ValueError(f"unknown reset option(s) {sorted(options)}; valid: 'reset_mask', 'task'")
        out = self._td = self.env.reset(td)
        self._started = True
        self._ended[mask] = False
        return numpy_observation(out, self._keys, self._binary), _vector_info(self._info(out), mask)

    def _reset_mask(self, mask) -> np.ndarray:
        if mask is None:
            return np.ones(self.num_envs, dtype=bool)
        if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (self.num_envs,):
            raise ValueError(f"options['reset_mask'] must be a numpy bool array of shape ({self.num_envs},); "
                             f"got {mask!r}")
        if not mask.any():
            raise ValueError("options['reset_mask'] must mark at least one scene")
        if not self._started and not mask.all():
            raise ValueError("the first reset resets every scene; call reset() without a reset_mask first")
        return mask

    def _reset_td(self, mask: np.ndarray, last, task=None) -> TensorDict:
        """The reset tensordict: the ``last`` output (TorchRL keeps it for the scenes not reset), the mask, the task."""
        B = self.num_envs
        td = TensorDict({}, batch_size=[B]) if mask.all() else last.clone()
        td.set("_reset", torch.from_numpy(mask.copy()).reshape(B, 1))
        if task is not None:
            task = torch.as_tensor(np.asarray(task), dtype=torch.float32)
            td.set(self.env.task_key, task.expand(B, task.shape[-1]).clone() if task.ndim == 1 else task.reshape(B, -1))
        return td

    # ------------------------------------------------------------------- step
    def step(self, actions):
        """Step every scene together; scenes that ended are reset as ``autoreset_mode`` says."""
        if not self._started:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(actions, dtype=np.float32)
        if a.shape != self._action_shape:
            raise ValueError(f"actions must have shape {self._action_shape} (one row per scene: "
                             f"{self.env.action_doc}); got {a.shape}")
        if self.autoreset_mode == AutoresetMode.DISABLED and self._ended.any():
            raise RuntimeError(f"scenes {np.flatnonzero(self._ended).tolist()} ended; with autoreset_mode=disabled "
                               "reset them first: reset(options={'reset_mask': mask})")
        B = self.num_envs
        out = self.env.step(TensorDict({"action": torch.from_numpy(a.copy())}, batch_size=[B]))["next"]
        reward = out["reward"][:, 0].numpy().astype(np.float64)
        terminated = out["terminated"][:, 0].numpy().copy()
        truncated = out["truncated"][:, 0].numpy().copy()
        infos = {}
        if self.autoreset_mode == AutoresetMode.NEXT_STEP and self._ended.any():
            # the scenes that ended at the last step start anew: their reset observation, reward 0
            out = self.env.reset(self._reset_td(self._ended, out))
            reward[self._ended], terminated[self._ended], truncated[self._ended] = 0.0, False, False
        obs = numpy_observation(out, self._keys, self._binary)
        ended = terminated | truncated
        if self.autoreset_mode == AutoresetMode.SAME_STEP and ended.any():
            final_obs = np.full(B, None, dtype=object)
            for b in np.flatnonzero(ended):
                final_obs[b] = {k: v[b] for k, v in obs.items()}
            infos["final_obs"], infos["_final_obs"] = final_obs, ended.copy()
            infos["final_info"], infos["_final_info"] = _vector_info(self._info(out), ended), ended.copy()
            out = self.env.reset(self._reset_td(ended, out))
            obs = numpy_observation(out, self._keys, self._binary)
        self._td = out
        self._ended = ended if self.autoreset_mode != AutoresetMode.SAME_STEP else np.zeros(B, dtype=bool)
        infos.update(_vector_info(self._info(out), np.ones(B, dtype=bool)))
        return obs, reward, terminated, truncated, infos

    def _info(self, td) -> dict:
        return info_entries(self.env, td, self._keys)

    # ------------------------------------------------------------ render/close
    def render(self):
        """One (H, W, 3) uint8 frame per scene (``render_mode="rgb_array"``), else None."""
        if self.render_mode != "rgb_array":
            return None
        return tuple(self.env.render(b) for b in range(self.num_envs))

    def close_extras(self, **kwargs):
        """Close the TorchRL env: its compiled simulator goes to the next env of the same configuration."""
        self.env.close(raise_if_closed=False)
