"""Shared fixtures: one Taichi CPU runtime for the whole session."""
import os

import pytest
import torch

from torchrl_fluid.sim import init_taichi


def pytest_configure(config):
    init_taichi(arch="cpu")
    torch.set_num_threads(int(os.environ.get("TORCH_NUM_THREADS", "2")))


@pytest.fixture
def gen():
    return torch.Generator().manual_seed(0)
