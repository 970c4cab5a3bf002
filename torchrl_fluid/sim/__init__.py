"""The physics layer: Taichi simulators of water with two-way coupled rigid bodies.

Sub-packages by part: :mod:`.core` (what every simulator shares: the Taichi
runtime, batch bookkeeping, parameter and state records, rigid-ball contacts,
the MLS-MPM phases common to 2D and 3D), :mod:`.scene2d` (the 2D scenes both
2D solvers share: tank, balls, spoon, parameters, layouts, state, rendering,
the scripted scoop), :mod:`.mpm2d` and :mod:`.sph` (the 2D solvers),
:mod:`.mpm3d` (the 3D spout scenes); :mod:`.pool` runs several 2D solvers and
resolutions as one batch, :mod:`.pool3d` several 3D resolutions.

Nothing here imports torchrl or tensordict: the environments in
:mod:`torchrl_fluid.envs` compose these simulators.
"""
from .core.commands import check_command
from .core.divergence import DIVERGENCE_REASONS, SimulationDiverged
from .core.observation import DEFAULT_OBSERVATION_GRID, DEFAULT_OBSERVATION_GRID_3D, resample_velocity, resample_velocity_3d
from .core.runtime import current_runtime, ensure_taichi, init_taichi, reset_taichi
from .mpm2d.config import MPM2DConfig
from .mpm2d.simulator import MPMSimulator2D
from .mpm3d.config import (
    MPM3DConfig,
    TABLE10_ACCELERATION_BOUNDS,
    TABLE10_POSITION_BOUNDS,
    TABLE10_VELOCITY_BOUNDS,
)
from .mpm3d.params import TRAIN_RANGES_3D, VALID_RANGES_3D, SceneParams3D
from .mpm3d.render import render_frame_3d
from .mpm3d.simulator import MPMSimulator3D
from .mpm3d.state import SimState3D
from .pool import SimulatorPool2D
from .pool3d import SimulatorPool3D
from .scene2d.config import RESOLUTION_RANGE, Scene2DConfig, TABLE9_ACCELERATION_BOUNDS, TABLE9_POSITION_BOUNDS, TABLE9_VELOCITY_BOUNDS
from .scene2d.params import PAPER_TRAIN_RANGES, SPOON_SHAPE_KEYS, VALID_RANGES, SceneParams2D, check_density_draw
from .scene2d.render import render_frame
from .scene2d.scripted import ScriptedScoop
from .scene2d.state import SimState2D
from .sph.config import PAPER_SPH_RANGES, SPH2DConfig
from .sph.simulator import SPHSimulator2D

__all__ = [
    "Scene2DConfig", "MPM2DConfig", "MPMSimulator2D", "SPH2DConfig", "SPHSimulator2D", "PAPER_SPH_RANGES", "SceneParams2D", "SimState2D", "SimulationDiverged",
    "ScriptedScoop", "init_taichi", "current_runtime", "render_frame",
    "VALID_RANGES", "PAPER_TRAIN_RANGES",
    "TABLE9_POSITION_BOUNDS", "TABLE9_VELOCITY_BOUNDS", "TABLE9_ACCELERATION_BOUNDS",
    "MPM3DConfig", "MPMSimulator3D", "SceneParams3D", "SimState3D", "render_frame_3d",
    "VALID_RANGES_3D", "TRAIN_RANGES_3D",
    "TABLE10_POSITION_BOUNDS", "TABLE10_VELOCITY_BOUNDS", "TABLE10_ACCELERATION_BOUNDS",
    "SimulatorPool2D", "SimulatorPool3D", "RESOLUTION_RANGE", "SPOON_SHAPE_KEYS", "check_density_draw",
    "resample_velocity", "DEFAULT_OBSERVATION_GRID", "resample_velocity_3d", "DEFAULT_OBSERVATION_GRID_3D", "check_command", "DIVERGENCE_REASONS", "ensure_taichi",
    "reset_taichi",
]
