"""What the 2D and 3D initial layouts share (pure torch): floating balls, cut-out water, hydrostatic J.

Both dimensions start the same way: balls float at their Archimedes depth on
the pool or rest on its floor, the water lattice loses the particles inside
a ball, the kept particles are packed to the front of each scene's slots, and
each particle's volume ratio J carries the pressure of the water above it so
the pool starts at rest. Only the shapes (discs or spheres, a rectangle or a
box of water) differ; those stay in each dimension's layout module.
"""
from __future__ import annotations

from typing import Callable

import torch


def floating_depth(immersed: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], target: torch.Tensor,
                   radius: torch.Tensor) -> torch.Tensor:
    """Depth of a ball's lowest point under the waterline at which ``immersed(depth, radius)`` reaches ``target``.

    ``immersed`` grows with depth from 0 to its value at ``2 * radius`` (a
    disc's submerged area fraction, a sphere's cap volume); bisection, 40 halvings.
    """
    lo = torch.zeros_like(target)
    hi = 2.0 * radius
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        below = immersed(mid, radius) < target
        lo = torch.where(below, mid, lo)
        hi = torch.where(below, hi, mid)
    return 0.5 * (lo + hi)


def ball_centres(params, dims: int, draw: Callable[[int, int], torch.Tensor]) -> torch.Tensor:
    """(n, max_balls, dims) initial ball centres: ``params.ball_position`` when given, else drawn per scene.

    ``draw(s, k)`` returns the (k, dims) centres of the ``k`` balls of scene
    ``s``; empty slots stay at zero.
    """
    if params.ball_position is not None:
        return params.ball_position.clone()
    pos = torch.zeros(params.n, params.max_balls, dims)
    for s in range(params.n):
        k = int(params.num_balls[s])
        if k:
            pos[s, :k] = draw(s, k)
    return pos


def resting_height(floor: float, level: torch.Tensor, depth: torch.Tensor, radius: torch.Tensor,
                   ratio: torch.Tensor) -> torch.Tensor:
    """Centre height of balls that float with their lowest point ``depth`` under ``level``, or lie on the floor.

    A ball denser than water (``ratio`` >= 1), or one whose floating position
    would put it through the floor, rests a millimetre above the floor.
    """
    floor_y = floor + radius + 1e-3
    float_y = level - depth + radius
    return torch.where(ratio < 1.0, torch.maximum(float_y, floor_y), floor_y)


def outside_balls(points: torch.Tensor, centres: torch.Tensor, radius: torch.Tensor, present: torch.Tensor,
                  margin: float) -> torch.Tensor:
    """(n, M) bool: water point m of scene s lies farther than radius + ``margin`` from every present ball.

    ``points`` (n, M, D), ``centres`` (n, N, D), ``radius`` and ``present`` (n, N).
    """
    d = (points[:, :, None, :] - centres[:, None, :, :]).norm(dim=-1)
    return ~((d < radius[:, None, :] + margin) & present[:, None, :]).any(-1)


def pack_kept(points: torch.Tensor, keep: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The kept points of each scene moved to the front of its rows (in lattice order), and their counts."""
    counts = keep.sum(-1)
    order = torch.argsort((~keep).to(torch.int8), dim=1, stable=True)
    packed = torch.gather(points, 1, order[..., None].expand(-1, -1, points.shape[-1]))
    return packed, counts


def hydrostatic_J(height: torch.Tensor, level: torch.Tensor, gravity: torch.Tensor, stiffness: torch.Tensor,
                  counts: torch.Tensor, in_pool: torch.Tensor | None = None) -> torch.Tensor:
    """(n, M) volume ratio J whose pressure ``stiffness * (1 - J)`` is the weight of the water above.

    ``height`` (n, M) of the packed particles, ``level`` (n,) the free
    surface; ``in_pool`` (n, M) limits the compression to the pool's
    particles (others start at J = 1), as do the particle ``counts``: the
    slots past them are not water. J stays in [0.5, 1].
    """
    depth_below = (level[:, None] - height).clamp_min(0.0)
    J = 1.0 - gravity[:, None] * depth_below / stiffness[:, None]
    if in_pool is not None:
        J = torch.where(in_pool, J, torch.ones_like(depth_below))
    J = J.clamp(0.5, 1.0)
    valid = torch.arange(height.shape[1])[None, :] < counts[:, None]
    return torch.where(valid, J, torch.ones_like(J))
