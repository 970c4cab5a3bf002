"""Shared fixtures: one Taichi CPU runtime for the whole session, seeded generators, one torch thread."""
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


@pytest.fixture
def one_thread():
    """One torch thread for the test (bit-reproducible training runs); the count is restored after."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
