"""Headless rendering of 2D scenes to RGB frames (torch only, no window, no GPU).

Water is drawn from particle density, balls as discs with one colour each (and a
mark that shows their spin), the spoon from its signed distance. Frames are
(H, W, 3) uint8 arrays with the tank's floor at the bottom.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from ..core.palette import BACKGROUND, WATER, WALL, ball_colour
from .spoon import spoon_sdf

SPOON = (225, 225, 232)


def render_frame(
    particles: torch.Tensor,
    balls: torch.Tensor,
    ball_radius: torch.Tensor,
    spoon_pose: torch.Tensor,
    spoon_shape: torch.Tensor,
    size: int = 384,
    wall: float = 0.0,
    ball_colours: list | None = None,
) -> torch.Tensor:
    """Draw one scene.

    Args:
        particles: (P, 2) water particle positions in the unit tank.
        balls: (K, >=3) rows starting (x, y, angle) of the balls to draw.
        ball_radius: (K,).
        spoon_pose: (3,) (x, y, angle); spoon_shape: (5,).
        size: image side in pixels.
        wall: wall thickness to shade, in domain units.
        ball_colours: optional (K,) list of RGB triples.
    """
    H = W = int(size)
    img = torch.empty(H, W, 3)
    img[:] = torch.tensor(BACKGROUND, dtype=torch.float32)
    # water density image
    if particles.numel():
        ij = (particles.clamp(0.0, 1.0 - 1e-6) * torch.tensor([W, H])).long()
        flat = (H - 1 - ij[:, 1]) * W + ij[:, 0]
        dens = torch.bincount(flat, minlength=H * W).float().view(1, 1, H, W)
        dens = F.avg_pool2d(dens, 3, stride=1, padding=1)
        alpha = (dens / dens[dens > 0].median().clamp_min(1e-6)).clamp(0.0, 1.0).view(H, W, 1) if (dens > 0).any() else dens.view(H, W, 1)
        img = img * (1 - alpha) + torch.tensor(WATER, dtype=torch.float32) * alpha
    ys = (H - 1 - torch.arange(H, dtype=torch.float32) + 0.5) / H
    xs = (torch.arange(W, dtype=torch.float32) + 0.5) / W
    gy, gx = torch.meshgrid(ys, xs, indexing="ij")
    pix = torch.stack([gx, gy], -1)  # (H, W, 2)
    if wall > 0:
        inside = (gx > wall) & (gx < 1 - wall) & (gy > wall) & (gy < 1 - wall)
        img[~inside] = torch.tensor(WALL, dtype=torch.float32)
    # spoon
    d = spoon_sdf(pix[None], spoon_pose[None].float(), spoon_shape[None].float())[0]
    aa = (0.5 - d * W).clamp(0.0, 1.0).unsqueeze(-1)
    img = img * (1 - aa) + torch.tensor(SPOON, dtype=torch.float32) * aa
    # balls
    for k in range(balls.shape[0]):
        c = balls[k, :2].float()
        r = float(ball_radius[k])
        colour = torch.tensor(ball_colours[k] if ball_colours is not None else ball_colour(k), dtype=torch.float32)
        dist = (pix - c).norm(dim=-1)
        aa = (0.5 - (dist - r) * W).clamp(0.0, 1.0).unsqueeze(-1)
        img = img * (1 - aa) + colour * aa
        # a spoke that turns with the ball
        ang = float(balls[k, 2]) if balls.shape[1] > 2 else 0.0
        tip = c + 0.7 * r * torch.tensor([torch.cos(torch.tensor(ang)), torch.sin(torch.tensor(ang))])
        seg = tip - c
        t = (((pix - c) * seg).sum(-1) / (seg * seg).sum().clamp_min(1e-12)).clamp(0, 1)
        ds = (pix - (c + t.unsqueeze(-1) * seg)).norm(dim=-1)
        mark = ((0.5 - (ds - 0.12 * r) * W).clamp(0.0, 1.0) * (dist < r)).unsqueeze(-1)
        img = img * (1 - 0.6 * mark) + torch.tensor((30.0, 30.0, 30.0)) * 0.6 * mark
    return img.round().clamp(0, 255).to(torch.uint8)


def render_scene(sim, scene: int = 0, size: int = 384) -> torch.Tensor:
    """Frame of scene ``scene`` of a 2D simulator (anything with ``particles()`` and ``state()``)."""
    if not 0 <= scene < sim.B:
        raise ValueError(f"scene must lie in [0, {sim.B - 1}]; got {scene}")
    x, _, mask = sim.particles()
    st = sim.state(grid=False)
    keep = st.ball_mask[scene]
    return render_frame(
        x[scene][mask[scene]],
        st.balls[scene][keep],
        st.ball_radius[scene][keep],
        st.spoon[scene, :3],
        st.spoon_shape[scene],
        size=size,
        wall=sim.wall_lo,
        ball_colours=[ball_colour(k) for k in torch.nonzero(keep).flatten().tolist()],
    )
