"""The physics layer: Taichi simulators of water with two-way coupled rigid bodies.

Nothing here imports torchrl or tensordict: the environments in
:mod:`torchrl_fluid.envs` compose these simulators.
"""
from .mpm2d.simulator import MPM2DConfig, MPMSimulator2D
from .scene2d.scenes import Scene2DConfig, TABLE9_ACCELERATION_BOUNDS, TABLE9_POSITION_BOUNDS, TABLE9_VELOCITY_BOUNDS
from .scene2d.params import PAPER_TRAIN_RANGES, VALID_RANGES, SceneParams2D
from .core.runtime import current_runtime, init_taichi
from .sph.simulator import PAPER_SPH_RANGES, SPH2DConfig, SPHSimulator2D
from .scene2d.scripted import ScriptedScoop
from .scene2d.state import SimState2D, SimulationDiverged
from .scene2d.render import render_frame
from .mpm3d.config import (
    MPM3DConfig,
    TABLE10_ACCELERATION_BOUNDS,
    TABLE10_POSITION_BOUNDS,
    TABLE10_VELOCITY_BOUNDS,
)
from .mpm3d.simulator import MPMSimulator3D
from .mpm3d.params import TRAIN_RANGES_3D, VALID_RANGES_3D, SceneParams3D
from .mpm3d.state import SimState3D
from .mpm3d.render import render_frame_3d

__all__ = [
    "Scene2DConfig", "MPM2DConfig", "MPMSimulator2D", "SPH2DConfig", "SPHSimulator2D", "PAPER_SPH_RANGES", "SceneParams2D", "SimState2D", "SimulationDiverged",
    "ScriptedScoop", "init_taichi", "current_runtime", "render_frame",
    "VALID_RANGES", "PAPER_TRAIN_RANGES",
    "TABLE9_POSITION_BOUNDS", "TABLE9_VELOCITY_BOUNDS", "TABLE9_ACCELERATION_BOUNDS",
    "MPM3DConfig", "MPMSimulator3D", "SceneParams3D", "SimState3D", "render_frame_3d",
    "VALID_RANGES_3D", "TRAIN_RANGES_3D",
    "TABLE10_POSITION_BOUNDS", "TABLE10_VELOCITY_BOUNDS", "TABLE10_ACCELERATION_BOUNDS",
]
