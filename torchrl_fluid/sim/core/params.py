"""What the 2D and 3D scene parameters share: the record base, uniform draws and the validation steps.

:class:`~torchrl_fluid.sim.scene2d.params.SceneParams2D` and
:class:`~torchrl_fluid.sim.mpm3d.params.SceneParams3D` are dataclasses of
per-scene tensors (gravity, stiffness, balls, ...) that a simulator takes at
reset without recompiling. Both draw from ranges the same way and validate in
the same steps (shapes, ball count, value ranges, the simulator's time-step
bounds, finite layouts); those steps are the functions here.
"""
from __future__ import annotations

from dataclasses import fields
from typing import Mapping

import torch

from .checks import check_range
from .records import TensorRecord


class SceneParams(TensorRecord):
    """Base of the scene-parameter dataclasses: ``gravity`` is (n,), ``density_ratio`` (n, max_balls)."""

    @property
    def n(self) -> int:
        return int(self.gravity.shape[0])

    @property
    def max_balls(self) -> int:
        return int(self.density_ratio.shape[1])


def ranges_to_draw(ranges: Mapping[str, tuple[float, float]] | None, default: Mapping[str, tuple[float, float]],
                   valid: Mapping[str, tuple[float, float]], fixed: Mapping,
                   drawn_by: Mapping[str, tuple[str, ...]] | None = None) -> dict[str, tuple[float, float]]:
    """The ranges a sampler draws from: ``ranges`` (``default`` when None) less those of the ``fixed`` parameters.

    Raises ValueError for a key outside ``valid``. ``drawn_by`` names, for a
    parameter, every range that draws it (default: the range of its own name),
    so fixing it drops all of them.
    """
    ranges = dict(default if ranges is None else ranges)
    unknown = set(ranges) - set(valid)
    if unknown:
        raise ValueError(f"unknown parameter ranges {sorted(unknown)}; valid keys: {sorted(valid)}")
    drawn_by = drawn_by or {}
    for key in fixed:
        for drawn in drawn_by.get(key, (key,)):
            ranges.pop(drawn, None)
    return ranges


def draw_uniform(ranges: Mapping[str, tuple[float, float]], key: str, shape: tuple,
                 generator: torch.Generator | None) -> torch.Tensor:
    """A tensor of ``shape`` drawn uniformly from ``ranges[key]``; ValueError when its low exceeds its high."""
    lo, hi = ranges[key]
    if lo > hi:
        raise ValueError(f"range for {key} has low > high: {(lo, hi)}")
    return lo + (hi - lo) * torch.rand(shape, generator=generator)


def cpu_copies(params) -> dict[str, torch.Tensor | None]:
    """Every field of ``params`` as a detached CPU tensor that shares no memory with the caller's (None stays)."""
    out = {}
    for f in fields(params):
        v = getattr(params, f.name)
        if v is not None and not isinstance(v, torch.Tensor):
            v = torch.as_tensor(v)
        out[f.name] = None if v is None else v.detach().cpu().clone()
    return out


def check_shapes(values: Mapping, expected: Mapping[str, tuple], context: str) -> None:
    """Each set entry of ``values`` must have its ``expected`` shape; ``context`` says what the sizes are."""
    for key, shape in expected.items():
        v = values[key]
        if v is not None and tuple(v.shape) != shape:
            raise ValueError(f"{key} must have shape {shape} ({context}); got {tuple(v.shape)}")


def checked_num_balls(num_balls: torch.Tensor, max_balls: int) -> torch.Tensor:
    """``num_balls`` as int64, each a whole number in [0, max_balls]."""
    if num_balls.is_floating_point() and not torch.equal(num_balls, num_balls.round()):
        raise ValueError(f"num_balls must be integers; got {num_balls.tolist()}")
    num_balls = num_balls.long()
    if ((num_balls < 0) | (num_balls > max_balls)).any():
        raise ValueError(f"num_balls must lie in [0, {max_balls}] (the simulator's max_balls); "
                         f"got {num_balls.tolist()}")
    return num_balls


def to_float(values: dict, keys) -> None:
    """Cast the set entries ``keys`` of ``values`` to float32 in place."""
    for key in keys:
        if values[key] is not None:
            values[key] = values[key].float()


def check_balls(values: Mapping, valid: Mapping[str, tuple[float, float]], max_balls: int,
                min_radius: float) -> torch.Tensor:
    """Range-check the density ratio and radius of the balls present; return the (n, max_balls) presence mask.

    The radius's lower bound is the larger of its valid range's and the
    simulator's resolution limit ``min_radius``.
    """
    present = torch.arange(max_balls)[None, :] < values["num_balls"][:, None]
    check_range("density_ratio", values["density_ratio"], *valid["density_ratio"], mask=present)
    lo_r, hi_r = valid["ball_radius"]
    check_range("ball_radius", values["ball_radius"], max(lo_r, min_radius), hi_r, mask=present)
    return present


def check_below_bounds(values: Mapping, bounds: Mapping[str, float | None]) -> None:
    """Each ``values[key]`` must stay <= the simulator's ``max_<key>`` (its time step is sized for it)."""
    for key, bound in bounds.items():
        if bound is not None and (values[key] > bound).any():
            raise ValueError(f"{key} must be <= the simulator's max_{key}={bound} (its time step is sized for it); "
                             f"got {values[key].max().item():.3g}. Build the simulator with a larger max_{key}.")


def check_finite(values: Mapping, keys) -> None:
    """The set entries ``keys`` (initial layouts) must be finite."""
    for key in keys:
        if values[key] is not None and not torch.isfinite(values[key]).all():
            raise ValueError(f"{key} must be finite")
