"""``make_env(name, ...)``: the benchmarks by name, with a clear error listing what exists."""
from __future__ import annotations

import inspect

from .balance import Balance3D
from .common import FluidEnvBase
from .juggle import Juggle3D
from .music_player import MusicPlayer3D
from .scoop import Scoop2D, TargetedScoop2D

#: The benchmarks make_env builds, by name; ENVS_2D the 2D ones (what the training recipes train on
#: today), ENVS_3D the 3D ones.
ENVS_2D: dict[str, type] = {"Scoop2D": Scoop2D, "TargetedScoop2D": TargetedScoop2D}
ENVS_3D: dict[str, type] = {"Balance3D": Balance3D, "Juggle3D": Juggle3D, "MusicPlayer3D": MusicPlayer3D}
ENVS: dict[str, type] = {**ENVS_2D, **ENVS_3D}

#: Constructor arguments a benchmark fixes itself (not options).
_NOT_OPTIONS = {
    TargetedScoop2D: {"num_balls"},
    Balance3D: {"num_balls"},
    Juggle3D: {"num_balls"},
    MusicPlayer3D: {"num_balls"},
}


def _valid_keys(cls) -> list[str]:
    """The constructor arguments of ``cls`` and of its bases up to the shared env base."""
    keys = set()
    for klass in cls.__mro__:
        if not (isinstance(klass, type) and issubclass(klass, FluidEnvBase)) or klass is FluidEnvBase:
            continue
        keys |= {k for k, p in inspect.signature(klass.__init__).parameters.items()
                 if k not in ("self", "kwargs", "batch_size") and p.kind != p.VAR_KEYWORD}
    return sorted(keys - _NOT_OPTIONS.get(cls, set()))


def valid_options(name: str) -> list[str]:
    """The option names :func:`make_env` takes for the benchmark ``name`` (ValueError for an unknown name)."""
    if name not in ENVS:
        raise ValueError(f"unknown env {name!r}; valid names: {_valid_names()}")
    return _valid_keys(ENVS[name])


def _valid_names() -> str:
    return f"{sorted(ENVS_2D)} (2D), {sorted(ENVS_3D)} (3D)"


#: Options users pass at the top level that belong to the simulator distribution, with where they go
#: (the example resolution is a valid one of the env's dimension: 2D grids of 64+, 3D multiples of 5).
_DISTRIBUTION_HINTS = {
    "solver": 'distribution={"solvers": ("sph",)}',
    "solvers": 'distribution={"solvers": ("mpm", "sph")}',
    "resolution": 'distribution={{"resolutions": ({res},)}}',
    "resolutions": 'distribution={{"resolutions": ({res},)}}',
    "ranges": 'distribution={"ranges": {"gravity": (10.0, 30.0)}}',
    "fixed": 'distribution={"fixed": {"gravity": 9.8}}',
    "gravity": 'distribution={"fixed": {"gravity": 9.8}} (or "ranges" to draw it)',
    "stiffness": 'distribution={"fixed": {"stiffness": 800.0}} (or "ranges" to draw it)',
    "density_ratio": 'distribution={"fixed": {"density_ratio": 0.8}} (or "ranges" to draw it)',
    "ball_radius": 'distribution={"fixed": {"ball_radius": 0.06}} (or "ranges" to draw it)',
}


def _hints(unknown: list[str], three_d: bool) -> str:
    """Where the distribution's options go, for the unknown keys that are one of them."""
    lines = []
    for key in unknown:
        if key in ("solver", "solvers") and three_d:
            lines.append(f"{key!r}: the 3D benchmarks have one solver (3D MLS-MPM)")
        elif key in _DISTRIBUTION_HINTS:
            where = _DISTRIBUTION_HINTS[key]
            if "{res}" in where:
                where = where.format(res=80 if three_d else 64)
            lines.append(f"{key!r} is part of the simulator distribution: pass {where}")
    return "".join(f"; {line}" for line in lines)


def make_env(name: str, batch_size: int = 1, seed: int | None = None, **overrides):
    """Build the benchmark env ``name`` with ``batch_size`` scenes.

    Args:
        name: one of :data:`ENVS` ("Scoop2D", "TargetedScoop2D"; "Balance3D", "Juggle3D", "MusicPlayer3D").
        batch_size: scenes simulated together.
        seed: seeds the env's generator (simulator draws, layouts, tasks).
        **overrides: constructor arguments of the env class, e.g.
            ``distribution={"resolutions": (128, 160)}``, ``obs_grid=(64, 64)``,
            ``num_bad=6``; for a 3D env ``distribution={"resolutions": (80,)}``,
            ``obs_grid=(20, 12, 8)``, ``cuboid_enabled=False``; for Juggle3D ``keep_steps=200``; for
            MusicPlayer3D ``script="twinkle"`` or ``melodies=[...]``.

    Raises:
        ValueError: unknown name (lists the valid ones) or unknown override key
            (lists the valid keys).
    """
    if name not in ENVS:
        raise ValueError(f"unknown env {name!r}; valid names: {_valid_names()}")
    cls = ENVS[name]
    valid = _valid_keys(cls)
    unknown = sorted(set(overrides) - set(valid))
    if unknown:
        raise ValueError(f"unknown option(s) {unknown} for {name}; valid keys: {valid}"
                         f"{_hints(unknown, three_d=name in ENVS_3D)}")
    return cls(batch_size, seed=seed, **overrides)
