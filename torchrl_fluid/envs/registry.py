"""``make_env(name, ...)``: the benchmarks by name, with a clear error listing what exists."""
from __future__ import annotations

import inspect

from .base import FluidScoopEnv2D
from .scoop import Scoop2D, TargetedScoop2D

ENVS: dict[str, type] = {"Scoop2D": Scoop2D, "TargetedScoop2D": TargetedScoop2D}


def _valid_keys(cls) -> list[str]:
    keys = set()
    for klass in (cls, FluidScoopEnv2D):
        keys |= {k for k, p in inspect.signature(klass.__init__).parameters.items()
                 if k not in ("self", "kwargs", "batch_size") and p.kind != p.VAR_KEYWORD}
    keys.discard("num_balls") if cls is TargetedScoop2D else None
    return sorted(keys)


def make_env(name: str, batch_size: int = 1, seed: int | None = None, **overrides):
    """Build the benchmark env ``name`` with ``batch_size`` scenes.

    Args:
        name: one of :data:`ENVS` ("Scoop2D", "TargetedScoop2D").
        batch_size: scenes simulated together.
        seed: seeds the env's generator (simulator draws, layouts, tasks).
        **overrides: constructor arguments of the env class, e.g.
            ``distribution={"resolutions": (128, 160)}``, ``obs_grid=(64, 64)``,
            ``num_bad=6``.

    Raises:
        ValueError: unknown name (lists the valid ones) or unknown override key
            (lists the valid keys).
    """
    if name not in ENVS:
        raise ValueError(f"unknown env {name!r}; valid names: {sorted(ENVS)}")
    cls = ENVS[name]
    valid = _valid_keys(cls)
    unknown = sorted(set(overrides) - set(valid))
    if unknown:
        raise ValueError(f"unknown option(s) {unknown} for {name}; valid keys: {valid}")
    return cls(batch_size, seed=seed, **overrides)
