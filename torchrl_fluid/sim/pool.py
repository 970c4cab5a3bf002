"""B scenes spread over simulators of several resolutions and solvers, stepped as one.

The paper draws the resolution (and, for transfer, the solver) per episode.
Field sizes fix a Taichi simulator's resolution, so a pool keeps one batched
simulator per (solver, resolution) *variant*, each with all B scene slots. Each
scene lives in exactly one of them at a time; its slots in the others are
paused and cost nothing. Drawing another variant at reset moves the scene:
nothing is recompiled, because every simulator was built once up front.

The pool returns one merged :class:`SimState2D` with the velocity fields
resampled to a common observation grid, so callers never see which simulator
holds which scene.
"""
from __future__ import annotations

from dataclasses import fields, replace
from typing import Callable, Sequence

import torch

from .mpm2d.config import MPM2DConfig
from .mpm2d.simulator import MPMSimulator2D
from .core.observation import DEFAULT_OBSERVATION_GRID, resample_velocity
from .scene2d.params import SceneParams2D
from .scene2d.state import SimState2D

SimulatorFactory = Callable[..., object]


def _build_mpm(resolution: int, batch_size: int, max_balls: int, **kwargs):
    return MPMSimulator2D(MPM2DConfig(resolution=resolution, batch_size=batch_size, max_balls=max_balls, **kwargs))


def _build_sph(resolution: int, batch_size: int, max_balls: int, **kwargs):
    from .sph.config import SPH2DConfig
    from .sph.simulator import SPHSimulator2D

    return SPHSimulator2D(SPH2DConfig(resolution=resolution, batch_size=batch_size, max_balls=max_balls, **kwargs))


SOLVERS: dict[str, SimulatorFactory] = {"mpm": _build_mpm, "sph": _build_sph}


def register_solver(name: str, factory: SimulatorFactory) -> None:
    """Make ``factory(resolution, batch_size, max_balls, **kwargs)`` available as solver ``name``."""
    SOLVERS[name] = factory


class SimulatorPool2D:
    """One batched simulator per (solver, resolution) variant; each scene lives in one.

    Args:
        variants: the (solver, resolution) pairs an episode may draw, e.g.
            ``[("mpm", 128), ("mpm", 160)]``.
        batch_size: scenes.
        max_balls: ball slots per scene.
        obs_grid: (rows, columns) of the velocity observation grid.
        solver_kwargs: per-solver keyword arguments for its config
            (e.g. ``{"mpm": {"water_depth": 0.3}}``); ``on_divergence`` is
            always ``"flag"`` so a diverged scene is reported, not raised.
    """

    def __init__(
        self,
        variants: Sequence[tuple[str, int]],
        batch_size: int,
        max_balls: int,
        obs_grid: tuple[int, int] = DEFAULT_OBSERVATION_GRID,
        solver_kwargs: dict[str, dict] | None = None,
    ):
        variants = [(str(s), int(r)) for s, r in variants]
        if not variants:
            raise ValueError("variants must name at least one (solver, resolution) pair")
        if len(set(variants)) != len(variants):
            raise ValueError(f"variants must not repeat; got {variants}")
        for solver, _ in variants:
            if solver not in SOLVERS:
                raise ValueError(f"unknown solver {solver!r}; valid solvers: {sorted(SOLVERS)}")
        self.variants = variants
        self.B = int(batch_size)
        self.N = int(max_balls)
        self.obs_grid = tuple(int(v) for v in obs_grid)
        solver_kwargs = dict(solver_kwargs or {})
        self.sims = []
        for solver, res in variants:
            kwargs = {**solver_kwargs.get(solver, {}), "on_divergence": "flag"}
            sim = SOLVERS[solver](res, self.B, self.N, **kwargs)
            sim.reset(SceneParams2D.default(self.B, max_balls=self.N, num_balls=min(1, self.N)))
            self.sims.append(sim)
        self.assigned = torch.zeros(self.B, dtype=torch.long)
        for v in range(1, len(self.sims)):
            self.sims[v].pause(None)
        cfg0 = self.sims[0].cfg
        self.control_dt = float(cfg0.control_dt)
        self.acceleration_bounds = cfg0.spoon_acceleration_bounds
        for sim in self.sims[1:]:
            if float(sim.cfg.control_dt) != self.control_dt or tuple(sim.cfg.spoon_acceleration_bounds) != tuple(self.acceleration_bounds):
                raise ValueError("all variants must share control_dt and spoon_acceleration_bounds")

    # --------------------------------------------------------------- control
    def reset(self, params: SceneParams2D, variant: torch.Tensor, env_ids=None,
              generator: torch.Generator | None = None) -> None:
        """Reset scenes ``env_ids`` (all by default) into the variants named by ``variant``.

        Args:
            params: parameters of the scenes being reset (first dim = their number).
            variant: (n,) index into :attr:`variants` per reset scene.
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
        """One control step of every scene (each in the simulator that holds it)."""
        for v, sim in enumerate(self.sims):
            if bool((self.assigned == v).any()):
                sim.step(command)

    # ----------------------------------------------------------------- state
    def state(self, grid: bool = True) -> SimState2D:
        """Merged state of all scenes; ``grid_velocity`` on the observation grid."""
        used = [v for v in range(len(self.sims)) if bool((self.assigned == v).any())]
        states = {v: self.sims[v].state(grid=grid) for v in used}
        if grid:
            for v in used:
                states[v] = replace(states[v], grid_velocity=resample_velocity(states[v].grid_velocity, self.obs_grid))
        if len(used) == 1:
            return states[used[0]]
        first = states[used[0]]
        merged = {}
        for f in fields(SimState2D):
            value = getattr(first, f.name)
            if value is None:
                merged[f.name] = None
                continue
            out = value.clone()
            for v in used[1:]:
                rows = self.assigned == v
                out[rows] = getattr(states[v], f.name)[rows]
            merged[f.name] = out
        return SimState2D(**merged)

    def simulator(self, scene: int):
        """The simulator that holds ``scene`` now."""
        return self.sims[int(self.assigned[scene])]

    def pool_box(self) -> torch.Tensor:
        """(B, 4) (x0, x1, y0, y1) of each scene's initial pool; y1 is the still-water level."""
        boxes = torch.tensor([sim.pool_box() for sim in self.sims], dtype=torch.float32)
        return boxes[self.assigned]

    def resolution(self) -> torch.Tensor:
        """(B,) grid resolution of each scene's simulator."""
        return torch.tensor([r for _, r in self.variants], dtype=torch.long)[self.assigned]

    def scene_parameters(self, scene: int) -> dict:
        solver, res = self.variants[int(self.assigned[scene])]
        return {"solver": solver, **self.simulator(scene).scene_parameters(scene), "resolution": res}

    def render(self, scene: int = 0, size: int = 384):
        return self.simulator(scene).render(scene, size=size)

    def _ids(self, env_ids) -> list[int]:
        if env_ids is None:
            return list(range(self.B))
        t = torch.as_tensor(env_ids)
        if t.dtype == torch.bool:
            return torch.nonzero(t.reshape(-1)).flatten().tolist()
        return sorted(t.reshape(-1).long().tolist())
