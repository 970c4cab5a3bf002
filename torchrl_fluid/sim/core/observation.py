"""Velocity fields resampled onto a fixed observation grid, whatever the solver or resolution.

One velocity encoder serves every simulator because every simulator's field is
brought to the same (H, W) grid here: averaged over the covered cells when the
simulator's grid is finer (no aliasing), bilinearly interpolated when coarser.
Both grids span the unit tank, row 0 at the floor.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

DEFAULT_OBSERVATION_GRID = (128, 128)


def resample_velocity(field: torch.Tensor, size: tuple[int, int] = DEFAULT_OBSERVATION_GRID) -> torch.Tensor:
    """Resample a (B, C, H, W) (2D) field to (B, C, *size).

    Args:
        field: velocity components on a grid spanning the tank; row 0 is the floor.
        size: the observation grid (rows, columns).

    Returns:
        A float32 tensor of shape (B, C, size[0], size[1]); the input itself when
        the sizes already match.
    """
    if field.dim() != 4:
        raise ValueError(f"field must have shape (B, C, H, W); got {tuple(field.shape)}")
    size = tuple(int(s) for s in size)
    if len(size) != 2 or min(size) < 1:
        raise ValueError(f"size must be two positive ints (rows, columns); got {size}")
    h, w = field.shape[-2:]
    field = field.float()
    if (h, w) == size:
        return field
    if h >= size[0] and w >= size[1]:
        return F.adaptive_avg_pool2d(field, size)
    return F.interpolate(field, size=size, mode="bilinear", align_corners=False)


DEFAULT_OBSERVATION_GRID_3D = (20, 12, 8)


def resample_velocity_3d(field: torch.Tensor, size: tuple[int, int, int] = DEFAULT_OBSERVATION_GRID_3D) -> torch.Tensor:
    """Resample a (B, C, X, Y, Z) (3D) field to (B, C, *size), as :func:`resample_velocity` does in 2D.

    Averaged over the covered cells when the simulator's grid is finer on every
    axis, trilinearly interpolated otherwise. The default (20, 12, 8) keeps the
    5:3:2 box's aspect and divides the paper's 80x48x32 and 400x240x160 grids
    exactly (4x and 20x), so one encoder sees every resolution alike.
    """
    if field.dim() != 5:
        raise ValueError(f"field must have shape (B, C, X, Y, Z); got {tuple(field.shape)}")
    size = tuple(int(s) for s in size)
    if len(size) != 3 or min(size) < 1:
        raise ValueError(f"size must be three positive ints (cells along x, y, z); got {size}")
    shape = tuple(field.shape[-3:])
    field = field.float()
    if shape == size:
        return field
    if all(n >= s for n, s in zip(shape, size)):
        return F.adaptive_avg_pool3d(field, size)
    return F.interpolate(field, size=size, mode="trilinear", align_corners=False)
