"""What the 2D and 3D simulator pools share: B scenes spread over prebuilt simulators, stepped as one.

Field sizes fix a Taichi simulator's resolution, so a pool builds one batched
simulator per *variant* up front (a (solver, resolution) pair in 2D, a
resolution in 3D), each with all B scene slots. Each scene lives in exactly one
of them at a time; its slots in the others are paused and cost nothing. Moving a
scene at reset, stepping every simulator that holds a scene, and merging their
states (velocity resampled to one observation grid) are written here once; a
dimension's pool supplies how to build a variant's simulator, its state record
and its resampling function.

Taichi compiles a simulator's kernels for each instance (its fields are part of
the compiled code), which costs seconds per simulator on a CPU. A pool that is
done (:meth:`SimulatorPoolBase.release`, called when its env is closed, or the
pool collected) hands its simulators to the next pool of the same
configuration in the process, reset to default scenes, so building env after
env of one configuration (evaluation sweeps, checks during training, tests)
compiles once.
"""
from __future__ import annotations

import gc
import json
import weakref
from dataclasses import fields, replace
from typing import Any, Callable, ClassVar, Sequence

import torch

from .runtime import generation

#: Compiled simulators handed back by released pools, by :meth:`SimulatorPoolBase._reuse_key`.
_IDLE: dict[tuple, list] = {}
#: The pools not yet released, by the keys of their simulators (a dropped one may await collection).
_LIVE: dict[tuple, weakref.WeakSet] = {}


def _hand_back(keys: list, sims: list) -> None:
    """Put a finished pool's simulators where the next pool of their configuration finds them.

    Simulators whose fields a :func:`~torchrl_fluid.sim.core.runtime.reset_taichi` freed are dropped.
    """
    for key, sim in zip(keys, sims):
        if _usable(sim):
            _IDLE.setdefault(key, []).append(sim)
    sims.clear()


def _usable(sim) -> bool:
    """Whether ``sim`` was built in the running Taichi generation (its fields still exist)."""
    return sim._generation == generation()


class SimulatorPoolBase:
    """One batched simulator per variant; each scene lives in one (the dimension-free part of a pool).

    Subclasses set :attr:`state_type` and :attr:`resample` and implement
    :meth:`_build_simulator`; :meth:`_variant_resolution` and
    :meth:`_variant_labels` say what a variant means for :meth:`resolution`
    and :meth:`scene_parameters`.

    Args:
        variants: what an episode may draw, one entry per simulator (kept as
            :attr:`variants`, the same object).
        batch_size: scenes.
        max_balls: ball slots per scene.
        obs_grid: cells of the velocity observation grid.
        options: handed unchanged to :meth:`_build_simulator` for every variant.
    """

    #: The dataclass of a simulator's state; :meth:`state` merges one per simulator field by field.
    state_type: ClassVar[type]
    #: ``resample(field, obs_grid)``: a simulator's grid velocity on the observation grid.
    resample: ClassVar[Callable[[torch.Tensor, tuple], torch.Tensor]]

    def __init__(self, variants: Sequence, batch_size: int, max_balls: int, obs_grid: Sequence[int],
                 options: Any = None):
        self.variants = variants
        self.B = int(batch_size)
        self.N = int(max_balls)
        self.obs_grid = tuple(int(v) for v in obs_grid)
        self._options = options
        self.sims = [self._acquire(variant) for variant in variants]
        # run once: by release(), or when the pool is collected
        self._hand_back = weakref.finalize(self, _hand_back, [self._reuse_key(v) for v in variants], self.sims)
        self._hand_back.atexit = False
        for variant in variants:
            _LIVE.setdefault(self._reuse_key(variant), weakref.WeakSet()).add(self)
        # Every scene starts in the first simulator; its slots in the others stay paused until a reset moves it.
        self.assigned = torch.zeros(self.B, dtype=torch.long)
        for sim in self.sims[1:]:
            sim.pause(None)
        self.control_dt = float(self.sims[0].cfg.control_dt)

    # ------------------------------------------------------------ life cycle
    def _reuse_key(self, variant) -> tuple:
        """What fixes a variant's simulator: the pool type, the variant, B, the ball slots and the options."""
        options = json.dumps(self._options, sort_keys=True, default=repr)
        return type(self).__qualname__, repr(variant), self.B, self.N, options

    def _acquire(self, variant):
        """A simulator for ``variant``: one a released pool handed back (reset to default scenes), else a new one."""
        key = self._reuse_key(variant)
        if not _IDLE.get(key) and any(not pool.released for pool in _LIVE.get(key, ())):
            gc.collect()  # a dropped env in a reference cycle hands its simulators back only when collected
        idle = _IDLE[key] = [sim for sim in _IDLE.get(key, ()) if _usable(sim)]
        if idle:
            sim = idle.pop()
            self._reset_to_defaults(sim)
            return sim
        return self._build_simulator(variant, self._options)

    def release(self) -> None:
        """Hand the simulators to the next pool of the same configuration; this pool is unusable after.

        The next owner resets them, so a simulator taken out of this pool
        (:meth:`simulator`) must not be used after the release. Releasing twice
        is a no-op.
        """
        self.sims = None
        self._hand_back()

    @property
    def released(self) -> bool:
        """Whether :meth:`release` was called (the pool holds no simulators any more)."""
        return self.sims is None

    def _live_sims(self) -> list:
        if self.sims is None:
            raise RuntimeError("this simulator pool was released (its env was closed); build a new env")
        return self.sims

    # ----------------------------------------------------------------- hooks
    def _build_simulator(self, variant, options):
        """A reset simulator for ``variant`` with B scene slots (called once per variant, in order)."""
        raise NotImplementedError

    def _reset_to_defaults(self, sim) -> None:
        """Put a handed-back simulator's scenes in the state :meth:`_build_simulator` leaves them in."""
        raise NotImplementedError

    def _variant_resolution(self, variant) -> int:
        """The grid resolution of ``variant``'s simulator."""
        raise NotImplementedError

    def _variant_labels(self, variant) -> dict:
        """Entries that lead :meth:`scene_parameters` for a scene held by ``variant``'s simulator."""
        return {}

    # --------------------------------------------------------------- control
    def reset(self, params, variant: torch.Tensor, env_ids=None, generator: torch.Generator | None = None) -> None:
        """Reset scenes ``env_ids`` (all by default) into the variants named by ``variant``.

        Args:
            params: parameters of the scenes being reset (first dim = their number).
            variant: (n,) index into :attr:`variants` per reset scene.
        """
        sims = self._live_sims()
        ids = self._ids(env_ids)
        variant = torch.as_tensor(variant, dtype=torch.long).reshape(-1)
        if variant.numel() != len(ids) or params.n != len(ids):
            raise ValueError(f"params ({params.n}) and variant ({variant.numel()}) must describe the "
                             f"{len(ids)} scenes being reset")
        if ((variant < 0) | (variant >= len(sims))).any():
            raise ValueError(f"variant indices must lie in [0, {len(sims) - 1}]; got {variant.tolist()}")
        ids_t = torch.as_tensor(ids, dtype=torch.long)
        for v, sim in enumerate(sims):
            mine = variant == v
            if mine.any():
                sim.reset(params.index(mine), env_ids=ids_t[mine], generator=generator)
            # Scenes leaving this simulator are paused in it, so they cost nothing there.
            others = ids_t[~mine]
            if others.numel() and bool((self.assigned[others] == v).any()):
                sim.pause(others[self.assigned[others] == v])
        self.assigned[ids_t] = variant

    def step(self, command: torch.Tensor) -> None:
        """One control step of every scene (each in the simulator that holds it); ``command`` as they take it."""
        for v, sim in enumerate(self._live_sims()):
            if bool((self.assigned == v).any()):
                sim.step(command)

    # ----------------------------------------------------------------- state
    def state(self, grid: bool = True):
        """Merged state of all scenes (a :attr:`state_type`); ``grid_velocity`` on the observation grid."""
        sims = self._live_sims()
        used = [v for v in range(len(sims)) if bool((self.assigned == v).any())]
        states = {v: sims[v].state(grid=grid) for v in used}
        if grid:
            for v in used:
                states[v] = replace(states[v], grid_velocity=self.resample(states[v].grid_velocity, self.obs_grid))
        if len(used) == 1:
            return states[used[0]]
        first = states[used[0]]
        merged = {}
        for f in fields(self.state_type):
            value = getattr(first, f.name)
            if value is None:
                merged[f.name] = None
                continue
            out = value.clone()
            for v in used[1:]:
                rows = self.assigned == v
                out[rows] = getattr(states[v], f.name)[rows]
            merged[f.name] = out
        return self.state_type(**merged)

    def simulator(self, scene: int):
        """The simulator that holds ``scene`` now."""
        return self._live_sims()[int(self.assigned[scene])]

    def resolution(self) -> torch.Tensor:
        """(B,) grid resolution of each scene's simulator."""
        return torch.tensor([self._variant_resolution(v) for v in self.variants], dtype=torch.long)[self.assigned]

    def scene_parameters(self, scene: int) -> dict:
        """``scene``'s parameters as its simulator reports them, with the variant that holds it."""
        variant = self.variants[int(self.assigned[scene])]
        return {**self._variant_labels(variant), **self.simulator(scene).scene_parameters(scene),
                "resolution": self._variant_resolution(variant)}

    def _ids(self, env_ids) -> list[int]:
        """Sorted scene indices named by ``env_ids`` (None: all; a bool mask; or indices)."""
        if env_ids is None:
            return list(range(self.B))
        t = torch.as_tensor(env_ids)
        if t.dtype == torch.bool:
            return torch.nonzero(t.reshape(-1)).flatten().tolist()
        return sorted(t.reshape(-1).long().tolist())
