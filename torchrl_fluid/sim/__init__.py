"""The physics layer: Taichi simulators of water with two-way coupled rigid bodies.

Nothing here imports torchrl or tensordict: the environments in
:mod:`torchrl_fluid.envs` compose these simulators.
"""
from .mpm2d import (
    MPM2DConfig,
    MPMSimulator2D,
    TABLE9_ACCELERATION_BOUNDS,
    TABLE9_POSITION_BOUNDS,
    TABLE9_VELOCITY_BOUNDS,
)
from .params import PAPER_TRAIN_RANGES, VALID_RANGES, SceneParams2D
from .runtime import current_runtime, init_taichi
from .sph2d import PAPER_SPH_RANGES, SPH2DConfig, SPHSimulator2D
from .scripted import ScriptedScoop
from .state import SimState2D, SimulationDiverged
from .render2d import render_frame

__all__ = [
    "MPM2DConfig", "MPMSimulator2D", "SPH2DConfig", "SPHSimulator2D", "PAPER_SPH_RANGES", "SceneParams2D", "SimState2D", "SimulationDiverged",
    "ScriptedScoop", "init_taichi", "current_runtime", "render_frame",
    "VALID_RANGES", "PAPER_TRAIN_RANGES",
    "TABLE9_POSITION_BOUNDS", "TABLE9_VELOCITY_BOUNDS", "TABLE9_ACCELERATION_BOUNDS",
]
