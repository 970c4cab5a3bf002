"""The physics layer: Taichi simulators of water with two-way coupled rigid bodies.

Nothing here imports torchrl or tensordict: the environments in
:mod:`torchrl_fluid.envs` compose these simulators.
"""
from .mpm2d import MPM2DConfig, MPMSimulator2D
from .scene2d import Scene2DConfig, TABLE9_ACCELERATION_BOUNDS, TABLE9_POSITION_BOUNDS, TABLE9_VELOCITY_BOUNDS
from .params import PAPER_TRAIN_RANGES, VALID_RANGES, SceneParams2D
from .runtime import current_runtime, init_taichi
from .sph2d import PAPER_SPH_RANGES, SPH2DConfig, SPHSimulator2D
from .scripted import ScriptedScoop
from .state import SimState2D, SimulationDiverged
from .render2d import render_frame
from .config3d import (
    MPM3DConfig,
    TABLE10_ACCELERATION_BOUNDS,
    TABLE10_POSITION_BOUNDS,
    TABLE10_VELOCITY_BOUNDS,
)
from .mpm3d import MPMSimulator3D
from .params3d import TRAIN_RANGES_3D, VALID_RANGES_3D, SceneParams3D
from .state3d import SimState3D
from .render3d import render_frame_3d

__all__ = [
    "Scene2DConfig", "MPM2DConfig", "MPMSimulator2D", "SPH2DConfig", "SPHSimulator2D", "PAPER_SPH_RANGES", "SceneParams2D", "SimState2D", "SimulationDiverged",
    "ScriptedScoop", "init_taichi", "current_runtime", "render_frame",
    "VALID_RANGES", "PAPER_TRAIN_RANGES",
    "TABLE9_POSITION_BOUNDS", "TABLE9_VELOCITY_BOUNDS", "TABLE9_ACCELERATION_BOUNDS",
    "MPM3DConfig", "MPMSimulator3D", "SceneParams3D", "SimState3D", "render_frame_3d",
    "VALID_RANGES_3D", "TRAIN_RANGES_3D",
    "TABLE10_POSITION_BOUNDS", "TABLE10_VELOCITY_BOUNDS", "TABLE10_ACCELERATION_BOUNDS",
]
