"""B 3D spout scenes spread over simulators of several resolutions, stepped as one.

The 3D counterpart of :class:`~torchrl_fluid.sim.pool.SimulatorPool2D`: field
sizes fix an :class:`MPMSimulator3D`'s resolution, so the pool builds one
batched simulator per resolution up front, each with all B scene slots. Each
scene lives in exactly one of them at a time; its slots in the others are
paused and cost nothing in ``step``. Drawing another resolution at reset
moves the scene without recompiling anything.

:meth:`state` merges the scenes into one :class:`SimState3D` with the
velocity fields resampled to a common observation grid, so callers never see
which simulator holds which scene.
"""
from __future__ import annotations

from dataclasses import fields, replace
from typing import Sequence

import torch

from .core.observation import DEFAULT_OBSERVATION_GRID_3D, resample_velocity_3d
from .mpm3d.config import MPM3DConfig
from .mpm3d.params import SceneParams3D
from .mpm3d.simulator import MPMSimulator3D
from .mpm3d.state import SimState3D


class SimulatorPool3D:
    """One batched :class:`MPMSimulator3D` per resolution; each scene lives in one.

    Args:
        resolutions: cells along x of each simulator (e.g. ``(80, 100, 120)``).
        batch_size: scenes.
        max_balls: ball slots per scene.
        obs_grid: (x, y, z) cells of the velocity observation grid.
        config_kwargs: the other :class:`MPM3DConfig` fields, shared by every
            simulator (e.g. ``domain``, ``num_spouts``, ``keys``);
            ``on_divergence`` is always ``"flag"`` so a diverged scene is
            reported, not raised.
    """

    def __init__(self, resolutions: Sequence[int], batch_size: int, max_balls: int,
                 obs_grid: tuple[int, int, int] = DEFAULT_OBSERVATION_GRID_3D, config_kwargs: dict | None = None):
        resolutions = [int(r) for r in resolutions]
        if not resolutions:
            raise ValueError("resolutions must name at least one resolution")
        if len(set(resolutions)) != len(resolutions):
            raise ValueError(f"resolutions must not repeat; got {resolutions}")
        kwargs = dict(config_kwargs or {})
        for key in ("resolution", "batch_size", "max_balls"):
            if key in kwargs:
                raise ValueError(f"config_kwargs must not set {key!r}: the pool sets it")
        kwargs["on_divergence"] = "flag"
        self.resolutions = resolutions
        self.variants = resolutions
        self.B, self.N = int(batch_size), int(max_balls)
        self.obs_grid = tuple(int(v) for v in obs_grid)
        self.sims = []
        for res in resolutions:
            sim = MPMSimulator3D(MPM3DConfig(resolution=res, batch_size=self.B, max_balls=self.N, **kwargs))
            sim.reset(None)
            self.sims.append(sim)
        self.assigned = torch.zeros(self.B, dtype=torch.long)
        for sim in self.sims[1:]:
            sim.pause(None)
        cfg0 = self.sims[0].cfg
        self.cfg = cfg0
        self.num_spouts = cfg0.num_spouts
        self.num_keys = self.sims[0].K
        self.control_dt = float(cfg0.control_dt)
        self.acceleration_bounds = tuple(tuple(float(v) for v in b) for b in cfg0.spout_acceleration_bounds)

    # --------------------------------------------------------------- control
    def reset(self, params: SceneParams3D, variant: torch.Tensor, env_ids=None,
              generator: torch.Generator | None = None) -> None:
        """Reset scenes ``env_ids`` (all by default) into the simulators named by ``variant``.

        Args:
            params: parameters of the scenes being reset (first dim = their number).
            variant: (n,) index into :attr:`resolutions` per reset scene.
        """
        ids = self._ids(env_ids)
        variant = torch.as_tensor(variant, dtype=torch.long).reshape(-1)
        if variant.numel() != len(ids) or params.n != len(ids):
            raise ValueError(f"params ({params.n}) and variant ({variant.numel()}) must describe the {len(ids)} scenes being reset")
        if ((variant < 0) | (variant >= len(self.sims))).any():
            raise ValueError(f"variant indices must lie in [0, {len(self.sims) - 1}]; got {variant.tolist()}")
        ids_t = torch.as_tensor(ids, dtype=torch.long)
        for v, sim in enumerate(self.sims):
            mine = variant == v
            if mine.any():
                sim.reset(params.index(mine), env_ids=ids_t[mine], generator=generator)
            others = ids_t[~mine]
            if others.numel() and bool((self.assigned[others] == v).any()):
                sim.pause(others[self.assigned[others] == v])
        self.assigned[ids_t] = variant

    def step(self, command: torch.Tensor) -> None:
        """One control step of every scene (each in the simulator that holds it); command (B, S, 4)."""
        for v, sim in enumerate(self.sims):
            if bool((self.assigned == v).any()):
                sim.step(command)

    # ----------------------------------------------------------------- state
    def state(self, grid: bool = True) -> SimState3D:
        """Merged state of all scenes; ``grid_velocity`` on the observation grid."""
        used = [v for v in range(len(self.sims)) if bool((self.assigned == v).any())]
        states = {v: self.sims[v].state(grid=grid) for v in used}
        if grid:
            for v in used:
                states[v] = replace(states[v], grid_velocity=resample_velocity_3d(states[v].grid_velocity, self.obs_grid))
        if len(used) == 1:
            return states[used[0]]
        merged = {}
        for f in fields(SimState3D):
            value = getattr(states[used[0]], f.name)
            if value is None:
                merged[f.name] = None
                continue
            out = value.clone()
            for v in used[1:]:
                rows = self.assigned == v
                out[rows] = getattr(states[v], f.name)[rows]
            merged[f.name] = out
        return SimState3D(**merged)

    def simulator(self, scene: int) -> MPMSimulator3D:
        """The simulator that holds ``scene`` now."""
        return self.sims[int(self.assigned[scene])]

    def resolution(self) -> torch.Tensor:
        """(B,) cells along x of each scene's simulator."""
        return torch.tensor(self.resolutions, dtype=torch.long)[self.assigned]

    def scene_parameters(self, scene: int) -> dict:
        return {**self.simulator(scene).scene_parameters(scene), "resolution": self.resolutions[int(self.assigned[scene])]}

    def render(self, scene: int = 0, size: int = 480, view: str = "front"):
        return self.simulator(scene).render(scene, size=size, view=view)

    def _ids(self, env_ids) -> list[int]:
        if env_ids is None:
            return list(range(self.B))
        t = torch.as_tensor(env_ids)
        if t.dtype == torch.bool:
            return torch.nonzero(t.reshape(-1)).flatten().tolist()
        return sorted(t.reshape(-1).long().tolist())
