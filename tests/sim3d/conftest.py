"""Simulators shared by the tests of a 3D test file (built once per file; Taichi restarts between files)."""
import pytest

from torchrl_fluid.sim import MPMSimulator3D

from .helpers3d import tank_config


@pytest.fixture(scope="module")
def tank():
    """The small closed tank of helpers3d.TANK (2 scenes, 1 ball slot, no spouts)."""
    return MPMSimulator3D(tank_config())


@pytest.fixture(scope="module")
def scene_sim():
    """The paper's 1.6 x 0.96 x 0.64 m box at 40x24x16 (4 cm cells): two spouts, strainer, 7 keys."""
    from torchrl_fluid.sim import MPM3DConfig

    from .helpers3d import STRAINER

    cfg = MPM3DConfig(resolution=40, batch_size=2, max_balls=3, num_spouts=2, strainer_height=STRAINER, keys=True)
    return MPMSimulator3D(cfg)
