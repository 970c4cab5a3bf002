"""One Taichi runtime per process, started on demand.

Taichi keeps a single global program. Initialising it at import time (as many
research scripts do) makes the architecture impossible to choose and breaks
multi-process collectors, so torchrl_fluid never calls ``ti.init`` at module
level: simulators call :func:`init_taichi` when they are built, and a user who
wants another architecture or thread count calls it first.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import taichi as ti

VALID_ARCHS = ("cpu", "cuda", "gpu", "vulkan", "metal")


@dataclass(frozen=True)
class TaichiRuntime:
    """What the process-wide Taichi runtime was started with."""

    arch: str
    num_threads: int | None
    seed: int
    fast_math: bool

    @property
    def is_cpu(self) -> bool:
        return self.arch == "cpu"


_RUNTIME: TaichiRuntime | None = None
#: The ``ti.init`` arguments the runtime was started with (what :func:`reset_taichi` starts it with again).
_INIT_KWARGS: dict | None = None
#: How many times :func:`reset_taichi` restarted the runtime; a simulator is usable only in the generation it
#: was built in.
_GENERATION = 0
#: Whether anything asked for the runtime (:func:`ensure_taichi`) since it was (re)started.
_IN_USE = False


def _resolve_arch(arch: str):
    if arch not in VALID_ARCHS:
        raise ValueError(f"arch must be one of {VALID_ARCHS}, got {arch!r}")
    return getattr(ti, arch)


def init_taichi(
    arch: str = "cpu",
    num_threads: int | None = None,
    seed: int = 0,
    fast_math: bool = False,
    debug: bool = False,
) -> TaichiRuntime:
    """Start the Taichi runtime once; later calls must agree with the first.

    Args:
        arch: ``"cpu"`` (default), ``"cuda"``, ``"gpu"`` (Taichi picks one),
            ``"vulkan"`` or ``"metal"``.
        num_threads: CPU threads (``cpu_max_num_threads``); ``None`` leaves
            Taichi's default (all cores, or ``TI_CPU_MAX_NUM_THREADS``).
            One thread makes every kernel bit-reproducible.
        seed: Taichi's own random seed (the simulators draw their randomness
            in torch, so this only matters to user kernels).
        fast_math: off by default so results do not depend on the compiler's
            reassociation.
        debug: Taichi's bounds-checked debug mode (slow).

    Returns:
        The runtime in force. Calling again with the same arguments is a no-op;
        with other arguments it raises, because Taichi cannot restart under
        live fields without invalidating every simulator already built
        (:func:`reset_taichi` restarts it with the same arguments, on purpose).
    """
    global _RUNTIME, _INIT_KWARGS
    if num_threads is None and os.environ.get("TI_CPU_MAX_NUM_THREADS"):
        num_threads = int(os.environ["TI_CPU_MAX_NUM_THREADS"])
    wanted = TaichiRuntime(arch=arch, num_threads=num_threads, seed=seed, fast_math=fast_math)
    if _RUNTIME is not None:
        if _RUNTIME.arch != arch or (num_threads is not None and _RUNTIME.num_threads != num_threads):
            raise RuntimeError(
                f"Taichi is already running with {_RUNTIME}; asked for {wanted}. "
                "Call torchrl_fluid.sim.init_taichi(...) once, before building any simulator."
            )
        return _RUNTIME
    kwargs = dict(
        arch=_resolve_arch(arch),
        random_seed=seed,
        fast_math=fast_math,
        debug=debug,
        offline_cache=True,
        log_level=ti.WARN,
        default_fp=ti.f32,
        default_ip=ti.i32,
    )
    if num_threads is not None:
        if num_threads < 1:
            raise ValueError(f"num_threads must be >= 1, got {num_threads}")
        kwargs["cpu_max_num_threads"] = num_threads
    ti.init(**kwargs)
    _INIT_KWARGS = kwargs
    actual = ti.lang.impl.current_cfg().arch
    resolved = "cpu" if actual in (ti.x64, ti.arm64) else str(actual).split(".")[-1]
    _RUNTIME = TaichiRuntime(arch=resolved if arch == "gpu" else arch, num_threads=num_threads, seed=seed, fast_math=fast_math)
    return _RUNTIME


def current_runtime() -> TaichiRuntime | None:
    """The runtime started by :func:`init_taichi`, or ``None`` before it."""
    return _RUNTIME


def ensure_taichi(arch: str | None = None) -> TaichiRuntime:
    """Start the runtime with ``arch`` (default cpu) unless one is running (what every simulator calls when built)."""
    global _IN_USE
    _IN_USE = True
    if _RUNTIME is None:
        return init_taichi(arch=arch or "cpu")
    if arch is not None and arch != _RUNTIME.arch and not (arch == "gpu" and not _RUNTIME.is_cpu):
        raise RuntimeError(
            f"A simulator asked for arch={arch!r} but Taichi runs on {_RUNTIME.arch!r}; "
            "one process holds one Taichi runtime."
        )
    return _RUNTIME


def generation() -> int:
    """How many times :func:`reset_taichi` restarted the runtime (0 before the first restart)."""
    return _GENERATION


def reset_taichi() -> bool:
    """Free every Taichi field and compiled kernel and start the runtime again with the same settings.

    Taichi compiles each simulator instance's kernels anew, and its on-disk
    kernel cache serves them only to a program that allocates the same fields in
    the same order from a fresh start (the cache key holds the fields' ids). A
    process that builds simulators of many configurations one after another (a
    test suite, a sweep over resolutions) can call this between jobs: each job's
    simulators then load from the cache once any earlier job built them first,
    in about a second instead of compiling (10-15 s each on a 2-core CPU).

    Every simulator built before the call is unusable after it: its
    ``reset``/``step``/``state``/``pause`` raise a RuntimeError (its fields are
    gone), and the env pools' idle simulators are dropped, not reused. Build
    new ones.

    Returns:
        Whether the runtime was restarted: ``False`` (nothing done) when it was
        never started or nothing built a simulator since its last start.
    """
    global _GENERATION, _IN_USE
    if _RUNTIME is None or not _IN_USE:
        return False
    ti.reset()
    ti.init(**_INIT_KWARGS)
    _GENERATION += 1
    _IN_USE = False
    return True


def check_generation(built_in: int) -> None:
    """Raise when a simulator built in runtime generation ``built_in`` is used after :func:`reset_taichi`."""
    if built_in != _GENERATION:
        raise RuntimeError(
            "this simulator was built before torchrl_fluid.sim.reset_taichi() restarted Taichi, which freed its "
            "fields; build a new one"
        )
