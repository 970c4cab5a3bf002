"""B 3D spout scenes spread over simulators of several resolutions, stepped as one.

The 3D counterpart of :class:`~torchrl_fluid.sim.pool.SimulatorPool2D`: field
sizes fix an :class:`MPMSimulator3D`'s resolution, so the pool builds one
batched simulator per resolution up front, each with all B scene slots. Each
scene lives in exactly one of them at a time; its slots in the others are
paused and cost nothing in ``step``. Drawing another resolution at reset
moves the scene without recompiling anything.

:meth:`state` merges the scenes into one :class:`SimState3D` with the
velocity fields resampled to a common observation grid, so callers never see
which simulator holds which scene. That machinery is
:class:`~torchrl_fluid.sim.core.pool.SimulatorPoolBase`, shared with the 2D
pool; this module adds how a resolution's simulator is built.
"""
from __future__ import annotations

from typing import Sequence


from .core.observation import DEFAULT_OBSERVATION_GRID_3D, resample_velocity_3d
from .core.pool import SimulatorPoolBase
from .mpm3d.config import MPM3DConfig
from .mpm3d.simulator import MPMSimulator3D
from .mpm3d.state import SimState3D


class SimulatorPool3D(SimulatorPoolBase):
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

    The variants are the resolutions: :attr:`variants` is :attr:`resolutions`.
    """

    state_type = SimState3D
    resample = staticmethod(resample_velocity_3d)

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
        super().__init__(resolutions, batch_size, max_balls, obs_grid, options=kwargs)
        cfg0 = self.sims[0].cfg
        self.cfg = cfg0
        self.num_spouts = cfg0.num_spouts
        self.num_keys = self.sims[0].K
        self.acceleration_bounds = tuple(tuple(float(v) for v in b) for b in cfg0.spout_acceleration_bounds)

    def _build_simulator(self, resolution: int, config_kwargs: dict) -> MPMSimulator3D:
        """An :class:`MPMSimulator3D` at ``resolution``, reset to default scenes."""
        sim = MPMSimulator3D(MPM3DConfig(resolution=resolution, batch_size=self.B, max_balls=self.N, **config_kwargs))
        self._reset_to_defaults(sim)
        return sim

    def _reset_to_defaults(self, sim: MPMSimulator3D) -> None:
        sim.reset(None)

    def _variant_resolution(self, resolution: int) -> int:
        return resolution

    def render(self, scene: int = 0, size: int = 480, view: str = "front"):
        return self.simulator(scene).render(scene, size=size, view=view)
