"""Shared fixtures: one Taichi CPU runtime for the whole session, seeded generators, one torch thread.

Each process's Taichi and torch threads share the machine's cores between xdist's workers
(:func:`threads_per_process`): one thread each under ``make test``'s two workers on two cores.

The suite runs on two xdist workers, a whole file per worker at a time (``--dist loadfile``, so a
module's compiled simulators are shared by its tests). Files are handed out in collection order
(``--no-loadscope-reorder``: xdist would otherwise hand out the files with the most tests first),
and the longest ones are collected first (:data:`LONGEST_FIRST`, by their measured durations on a
2-core machine): the two workers then finish together instead of one idling while the other runs
a long file at the end.

Taichi is restarted (:func:`~torchrl_fluid.sim.reset_taichi`) before every test, or only before a
file's first test when the file shares fixtures broader than a test (:func:`pytest_runtest_setup`):
each test's simulators then load from Taichi's kernel cache whenever an earlier test (or the other
worker) built the same ones first, in about a second instead of the 10-15 s of a compile.
"""
import os

import pytest
import torch

from torchrl_fluid.sim import init_taichi, reset_taichi


#: The test files that take longest (tens of seconds to minutes each), longest first.
LONGEST_FIRST = (
    "tests/recipes/test_recipes.py",
    "tests/recipes/test_recipes3d.py",
    "tests/sim/test_floating_mpm.py",
    "tests/training/test_compiled_update.py",  # inductor's compile of one update: about a minute
    "tests/sim/test_physics.py",
    "tests/envs/test_scoop_envs.py",
    "tests/sim/test_sph_physics.py",
    # mostly waiting on Ray workers; after the files above, whose simulators its workers then load from
    # Taichi's cache instead of compiling them
    "tests/training/test_ray_collector.py",
    "tests/transforms/test_residual_action.py",
    "tests/metarl/test_learning.py",
    "tests/sim/test_floating_sph.py",
    "tests/sim/test_scoop_and_ranges.py",
    "tests/test_benchmarks.py",
    "tests/envs/test_gym_scripted_render.py",
    "tests/envs/test_sph_envs.py",
    "tests/sim/test_interface.py",
    "tests/envs/test_scripted3d.py",
    "tests/envs/test_music_player3d.py",
    "tests/sim3d/test_interface3d.py",
    "tests/modules/test_velocity_autoencoder.py",
    "tests/envs/test_env3d.py",
    "tests/recipes/test_compare.py",
    "tests/sim3d/test_jet3d.py",
    "tests/sim3d/test_scene3d.py",
    "tests/recipes/test_configs.py",
    "tests/evaluation/test_recording3d.py",
    "tests/envs/test_simulator_reuse.py",
    "tests/sim3d/test_tank3d.py",
)


def _file_of(item) -> str:
    """The test file (its path from the repository root) of a collected test."""
    return item.nodeid.split("::")[0]


def pytest_collection_modifyitems(config, items):
    """Collect the longest files first (a stable sort: every other file keeps its place, after them)."""
    rank = {path: i for i, path in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(_file_of(item), len(rank)))
    _FILES_SHARING_FIXTURES.update(_file_of(item) for item in items if _uses_shared_fixtures(item))


#: Test files with a fixture broader than one test (its simulators must outlive the test).
_FILES_SHARING_FIXTURES: set = set()
#: The file of the test that ran last in this process.
_LAST_FILE = [None]


def _uses_shared_fixtures(item) -> bool:
    """Whether the test uses a module-, class-, package- or session-scoped fixture of this suite."""
    defs = getattr(item, "_fixtureinfo", None)
    if defs is None:
        return False
    return any(d.scope != "function" and d.baseid != "" for chain in defs.name2fixturedefs.values() for d in chain)


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    """A fresh Taichi program before the test: before each test, or before a file's first when it shares fixtures.

    The previous file's fixtures are torn down by then (pytest finalises a module's fixtures after its
    last test), so nothing alive holds the freed fields; anything left over refuses to run.
    """
    file = _file_of(item)
    if file != _LAST_FILE[0] or file not in _FILES_SHARING_FIXTURES:
        reset_taichi()
    _LAST_FILE[0] = file


def threads_per_process() -> int:
    """The cores this process may use: all of them, shared between xdist's workers when there are several.

    Two workers with every core each would run twice as many busy threads as there are cores (Taichi's
    and torch's pools spin while they wait), which costs more than the second thread gives.
    ``TORCH_NUM_THREADS`` / ``TI_CPU_MAX_NUM_THREADS`` override it for torch / Taichi.
    """
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    return max(1, cores // max(1, workers))


def pytest_configure(config):
    threads = threads_per_process()
    init_taichi(arch="cpu", num_threads=int(os.environ.get("TI_CPU_MAX_NUM_THREADS", threads)))
    torch.set_num_threads(int(os.environ.get("TORCH_NUM_THREADS", threads)))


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
