"""Geometry of the spoon, in torch (the Taichi kernels mirror these formulas).

The spoon is three capsules in its body frame, whose origin is the centre of
the base and whose +y axis points out of the bowl::

      left top                      right top
          \\                          /
           \\   (shear, flare lean    /
            \\    the two walls)     /
             +--------------------+
          (-w/2, 0)    base     (w/2, 0)

With width ``w``, wall height ``h``, ``shear`` s and ``flare`` f, the left wall
ends at ``(-w/2 + (s - f) h, h)`` and the right wall at ``(w/2 + (s + f) h, h)``.
``f = 0`` gives the paper's parallelograms (both walls lean by ``s``); ``f > 0``
opens it into a bowl. Every shape in the family varies smoothly with the four
numbers, so a per-episode draw deforms it smoothly. ``thickness`` is the
capsules' diameter.
"""
from __future__ import annotations

import torch


def spoon_local_points(shape: torch.Tensor) -> torch.Tensor:
    """(..., 5) shape -> (..., 4, 2) body-frame points: base-left, base-right, left-top, right-top."""
    w, h, s, f = shape[..., 0], shape[..., 1], shape[..., 2], shape[..., 3]
    zeros = torch.zeros_like(w)
    pts = [
        torch.stack([-w / 2, zeros], -1),
        torch.stack([w / 2, zeros], -1),
        torch.stack([-w / 2 + (s - f) * h, h], -1),
        torch.stack([w / 2 + (s + f) * h, h], -1),
    ]
    return torch.stack(pts, -2)


def to_body_frame(points: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
    """World points (B, ..., 2) into the frames of poses (B, 3)."""
    shape = (pose.shape[0],) + (1,) * (points.dim() - 2)
    c = torch.cos(pose[:, 2]).view(shape)
    s = torch.sin(pose[:, 2]).view(shape)
    d = points - pose[:, :2].view(shape + (2,))
    return torch.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)


def _segment_distance(p: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    ab = b - a
    t = ((p - a) * ab).sum(-1) / (ab * ab).sum(-1).clamp_min(1e-12)
    t = t.clamp(0.0, 1.0)
    closest = a + t.unsqueeze(-1) * ab
    return (p - closest).norm(dim=-1)


def spoon_sdf(points: torch.Tensor, pose: torch.Tensor, shape: torch.Tensor) -> torch.Tensor:
    """Signed distance of world points (B, ..., 2) to the spoons (negative inside the material)."""
    local = to_body_frame(points, pose)
    pts = spoon_local_points(shape)  # (B, 4, 2)
    view = (pose.shape[0],) + (1,) * (points.dim() - 2) + (2,)
    p0, p1, pl, pr = (pts[:, i].view(view) for i in range(4))
    d = torch.minimum(_segment_distance(local, p0, p1), torch.minimum(_segment_distance(local, p0, pl), _segment_distance(local, p1, pr)))
    half = (shape[:, 4] / 2).view(view[:-1])
    return d - half


def balls_in_spoon(ball_xy: torch.Tensor, pose: torch.Tensor, shape: torch.Tensor,
                   radius: torch.Tensor | None = None) -> torch.Tensor:
    """(B, N) bool: ball centre lies inside the open bowl, between the walls and above the base.

    A geometric test in the spoon's frame: above the base's top face, below
    the walls' tops (raised by the ball's ``radius`` when given, so a ball
    floating on the water the spoon carries, its centre at the brim, still
    counts), and between the two wall lines at that height. It holds whatever
    the spoon's angle, so a ball in an upside-down spoon counts only for as
    long as it stays there.
    """
    local = to_body_frame(ball_xy, pose)
    w, h, s, f, t = (shape[:, i : i + 1] for i in range(5))
    x, y = local[..., 0], local[..., 1]
    top = h if radius is None else h + radius
    left = -w / 2 + (s - f) * y + t / 2
    right = w / 2 + (s + f) * y - t / 2
    return (y > t / 2) & (y < top) & (x > left) & (x < right)
