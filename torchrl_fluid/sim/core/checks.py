"""Checks of settings and parameter values that every simulator's config and parameters share.

Each raises a ValueError that names the setting, what it was and what is
valid, so a bad config fails when it is built rather than deep in a kernel.
"""
from __future__ import annotations

from typing import Mapping

import torch


def need(cond: bool, msg: str) -> None:
    """Raise ValueError(msg) unless ``cond``: one line per checked setting."""
    if not cond:
        raise ValueError(msg)


def check_range(name: str, value: torch.Tensor, low: float, high: float, mask: torch.Tensor | None = None) -> None:
    """Raise ValueError naming ``name`` if any (masked) entry is non-finite or outside [low, high]."""
    v = value if mask is None else value[mask]
    if v.numel() == 0:
        return
    if not torch.isfinite(v).all():
        raise ValueError(f"{name} must be finite; got {v[~torch.isfinite(v)].flatten()[:4].tolist()}")
    bad = (v < low) | (v > high)
    if bad.any():
        raise ValueError(f"{name} must lie in [{low}, {high}]; got {v[bad].flatten()[:4].tolist()}")


def check_bounds(name: str, bounds, axes: tuple[str, str, str]) -> None:
    """``bounds`` must be ((lo, lo, lo), (hi, hi, hi)) over the three ``axes`` of a pose, with lo <= hi."""
    ok = len(bounds) == 2 and all(len(x) == 3 for x in bounds) and all(lo <= hi for lo, hi in zip(*bounds))
    lo_names = ", ".join(f"lo_{a}" for a in axes)
    hi_names = ", ".join(f"hi_{a}" for a in axes)
    need(ok, f"{name} must be (({lo_names}), ({hi_names})) with lo <= hi; got {bounds!r}")


def check_batch_settings(cfg, max_balls_limit: int) -> None:
    """``batch_size`` >= 1 and ``max_balls`` in [0, max_balls_limit]: the sizes of a simulator's fields."""
    need(isinstance(cfg.batch_size, int) and cfg.batch_size >= 1,
         f"batch_size must be an int >= 1; got {cfg.batch_size!r}")
    need(isinstance(cfg.max_balls, int) and 0 <= cfg.max_balls <= max_balls_limit,
         f"max_balls must be an int in [0, {max_balls_limit}]; got {cfg.max_balls!r}")


def check_time_step_settings(cfg, valid_ranges: Mapping[str, tuple[float, float]]) -> None:
    """``control_dt`` and the largest stiffness and gravity the substep count is sized for."""
    need(0.0 < cfg.control_dt <= 0.1, f"control_dt must lie in (0, 0.1] seconds; got {cfg.control_dt}")
    s_lo, s_hi = valid_ranges["stiffness"]
    need(s_lo <= cfg.max_stiffness <= s_hi, f"max_stiffness must lie in [{s_lo}, {s_hi}]; got {cfg.max_stiffness}")
    g_hi = valid_ranges["gravity"][1]
    need(0.0 < cfg.max_gravity <= g_hi, f"max_gravity must lie in (0, {g_hi}]; got {cfg.max_gravity}")


def check_contact_settings(cfg) -> None:
    """Rigid contacts (restitution, friction), the divergence policy and the wall thickness."""
    need(0.0 <= cfg.restitution <= 1.0, f"restitution must lie in [0, 1]; got {cfg.restitution}")
    need(0.0 <= cfg.friction <= 2.0, f"friction must lie in [0, 2]; got {cfg.friction}")
    need(cfg.on_divergence in ("raise", "flag"), f"on_divergence must be 'raise' or 'flag'; got {cfg.on_divergence!r}")
    need(isinstance(cfg.boundary_cells, int) and 2 <= cfg.boundary_cells <= 8,
         f"boundary_cells must be an int in [2, 8]; got {cfg.boundary_cells!r}")
