"""B scenes spread over simulators of several resolutions and solvers, stepped as one.

The paper draws the resolution (and, for transfer, the solver) per episode.
Field sizes fix a Taichi simulator's resolution, so a pool keeps one batched
simulator per (solver, resolution) *variant*, each with all B scene slots. Each
scene lives in exactly one of them at a time; its slots in the others are
paused and cost nothing. Drawing another variant at reset moves the scene:
nothing is recompiled, because every simulator was built once up front.

The pool returns one merged :class:`SimState2D` with the velocity fields
resampled to a common observation grid, so callers never see which simulator
holds which scene. The moving, stepping and merging live in
:class:`~torchrl_fluid.sim.core.pool.SimulatorPoolBase`, shared with the 3D pool;
this module adds the solvers and what a (solver, resolution) variant means.
"""
from __future__ import annotations

from typing import Callable, Sequence

import torch

from .mpm2d.config import MPM2DConfig
from .mpm2d.simulator import MPMSimulator2D
from .core.observation import DEFAULT_OBSERVATION_GRID, resample_velocity
from .core.pool import SimulatorPoolBase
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


class SimulatorPool2D(SimulatorPoolBase):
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

    state_type = SimState2D
    resample = staticmethod(resample_velocity)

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
        super().__init__(variants, batch_size, max_balls, obs_grid, options=dict(solver_kwargs or {}))
        self.acceleration_bounds = self.sims[0].cfg.spoon_acceleration_bounds
        for sim in self.sims[1:]:
            if (float(sim.cfg.control_dt) != self.control_dt
                    or tuple(sim.cfg.spoon_acceleration_bounds) != tuple(self.acceleration_bounds)):
                raise ValueError("all variants must share control_dt and spoon_acceleration_bounds")

    def _build_simulator(self, variant: tuple[str, int], solver_kwargs: dict[str, dict]):
        """The solver's simulator at the variant's resolution, reset to default scenes."""
        solver, res = variant
        kwargs = {**solver_kwargs.get(solver, {}), "on_divergence": "flag"}
        sim = SOLVERS[solver](res, self.B, self.N, **kwargs)
        self._reset_to_defaults(sim)
        return sim

    def _reset_to_defaults(self, sim) -> None:
        sim.reset(SceneParams2D.default(self.B, max_balls=self.N, num_balls=min(1, self.N)))

    def _variant_resolution(self, variant: tuple[str, int]) -> int:
        return variant[1]

    def _variant_labels(self, variant: tuple[str, int]) -> dict:
        return {"solver": variant[0]}

    def pool_box(self) -> torch.Tensor:
        """(B, 4) (x0, x1, y0, y1) of each scene's initial pool; y1 is the still-water level."""
        boxes = torch.tensor([sim.pool_box() for sim in self._live_sims()], dtype=torch.float32)
        return boxes[self.assigned]

    def render(self, scene: int = 0, size: int = 384):
        return self.simulator(scene).render(scene, size=size)
