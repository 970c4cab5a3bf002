"""Validation of the per-scene commands a simulator (or an env's action) takes: shape, dtype, finiteness, bounds."""
from __future__ import annotations

import torch


def checked_command(command, shape: tuple, what: str, meaning: str) -> torch.Tensor:
    """Validate a float command of ``shape`` (first dim: scenes), ``meaning`` saying what its dims hold.

    Raises ValueError for a non-tensor, a wrong shape, a non-float dtype or
    NaN/inf entries (naming the scenes); returns a float32 CPU copy.
    """
    if not isinstance(command, torch.Tensor):
        raise ValueError(f"{what} must be a torch.Tensor of shape {shape} = {meaning}; got {type(command).__name__}")
    if tuple(command.shape) != tuple(shape):
        raise ValueError(f"{what} must have shape {tuple(shape)} = {meaning}; got {tuple(command.shape)}")
    if not command.is_floating_point():
        raise ValueError(f"{what} must be a floating-point tensor; got {command.dtype}")
    command = command.detach().to("cpu", torch.float32)
    if not torch.isfinite(command).all():
        bad = torch.nonzero(~torch.isfinite(command).reshape(shape[0], -1).all(-1)).flatten().tolist()
        raise ValueError(f"{what} must be finite; scenes {bad} hold NaN or inf")
    return command


def check_command(command, batch_size: int, bounds, what: str = "command",
                  columns: str = "[ax, ay, a_angle]") -> torch.Tensor:
    """Validate a (B, 3) float command (see :func:`checked_command`) and clip it to ``bounds`` = ((lo...), (hi...)).

    Returns a contiguous float32 CPU copy.
    """
    command = checked_command(command, (batch_size, 3), what, f"(scenes, {columns})")
    lo = torch.tensor(bounds[0], dtype=torch.float32)
    hi = torch.tensor(bounds[1], dtype=torch.float32)
    return torch.maximum(torch.minimum(command, hi), lo).contiguous()
