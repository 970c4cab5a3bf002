"""Headless orthographic rendering of 3D scenes to RGB frames (torch only, no window, no GPU).

Water particles are splatted into a density image shaded by depth, balls are
drawn as shaded spheres far-to-near (with a mark that turns with their
orientation), spouts as nozzles with their jet direction, and the keys,
strainer and cuboid as outlines. Views: ``"front"`` (x right, y up),
``"top"`` (x right, z up) and ``"side"`` (z right, y up). Frames are
(H, W, 3) uint8 tensors; :func:`torchrl_fluid.utils.video.save_video` writes
them as MP4 or GIF.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from ..core.palette import BACKGROUND, WATER, WALL, ball_colour

SPOUT = (225, 225, 232)
KEY = (240, 236, 220)
KEY_HIT = (255, 170, 60)
STRAINER = (150, 160, 175)
CUBOID = (120, 220, 140)
VIEWS = {"front": (0, 1, 2), "top": (0, 2, 1), "side": (2, 1, 0)}  # (u axis, v axis, depth axis)


def _quat_rotate(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4) = (w, x, y, z)."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * torch.cross(u, v, dim=-1)
    return v + w * t + torch.cross(u, t, dim=-1)


def render_frame_3d(
    particles: torch.Tensor,
    balls: torch.Tensor,
    ball_radius: torch.Tensor,
    domain: tuple[float, float, float],
    spout_position: torch.Tensor | None = None,
    spout_direction: torch.Tensor | None = None,
    key_boxes: list | None = None,
    key_lit: list | None = None,
    strainer_height: float | None = None,
    cuboid: torch.Tensor | None = None,
    size: int = 480,
    view: str = "front",
    wall: float = 0.0,
    ball_colours: list | None = None,
    particle_spacing: float = 0.0,
) -> torch.Tensor:
    """Draw one scene.

    Args:
        particles: (P, 3) water positions. balls: (K, >=7) rows starting
            (x, y, z, qw, qx, qy, qz). ball_radius: (K,).
        domain: (Lx, Ly, Lz) of the box.
        spout_position / spout_direction: (S, 3) nozzles and jet directions.
        key_boxes: list of (x0, y0, z0, x1, y1, z1); key_lit: which keys to
            highlight (e.g. hit in the last step).
        strainer_height: y of the strainer; cuboid: (6,) box outline.
        size: image width in pixels; view: "front", "top" or "side".
        wall: wall thickness to shade.
        particle_spacing: the particles' lattice spacing, so the splat closes the gaps between them.
    """
    if view not in VIEWS:
        raise ValueError(f"view must be one of {sorted(VIEWS)}; got {view!r}")
    if not (isinstance(size, int) and 16 <= size <= 4096):
        raise ValueError(f"size must be an int in [16, 4096]; got {size!r}")
    ua, va, da = VIEWS[view]
    Lu, Lv = float(domain[ua]), float(domain[va])
    W = size
    H = max(int(round(size * Lv / Lu)), 1)
    sc = W / Lu
    img = torch.empty(H, W, 3)
    img[:] = torch.tensor(BACKGROUND, dtype=torch.float32)
    ys = (H - 1 - torch.arange(H, dtype=torch.float32) + 0.5) / sc
    xs = (torch.arange(W, dtype=torch.float32) + 0.5) / sc
    gv, gu = torch.meshgrid(ys, xs, indexing="ij")

    def paint(mask_alpha, colour):
        nonlocal img
        a = mask_alpha.clamp(0.0, 1.0).unsqueeze(-1)
        img = img * (1 - a) + torch.tensor(colour, dtype=torch.float32) * a

    if wall > 0:
        inside = (gu > wall) & (gu < Lu - wall) & (gv > wall) & (gv < Lv - wall)
        paint((~inside).float(), WALL)
    # water: density splat, brighter where nearer the camera
    if particles.numel():
        u = (particles[:, ua] * sc).long().clamp(0, W - 1)
        v = (H - 1 - (particles[:, va] * sc).long()).clamp(0, H - 1)
        flat = v * W + u
        dens = torch.bincount(flat, minlength=H * W).float()
        near = 1.0 - particles[:, da] / float(domain[da])
        shade = torch.bincount(flat, weights=near.float(), minlength=H * W) / dens.clamp_min(1.0)
        ks = max(3, int(particle_spacing * sc * 1.5) | 1)  # odd kernel about 1.5 spacings wide
        dens = F.avg_pool2d(dens.view(1, 1, H, W), ks, stride=1, padding=ks // 2).view(H, W)
        shade = F.avg_pool2d(shade.view(1, 1, H, W), ks, stride=1, padding=ks // 2).view(H, W)
        if (dens > 0).any():
            alpha = (dens / dens[dens > 0].median().clamp_min(1e-6)).clamp(0.0, 1.0)
            base = torch.tensor(WATER, dtype=torch.float32)
            colour = base * (0.6 + 0.6 * shade.clamp(0, 1).unsqueeze(-1) / shade.max().clamp_min(1e-6))
            a = alpha.unsqueeze(-1)
            img = img * (1 - a) + colour.clamp(0, 255) * a
    if strainer_height is not None and view != "top":
        band = (gv - strainer_height).abs() < 0.6 / sc + 0.002
        dashes = ((gu * sc / 6).floor() % 2) == 0
        paint((band & dashes).float(), STRAINER)
    if cuboid is not None:
        lo = (float(cuboid[ua]), float(cuboid[va]))
        hi = (float(cuboid[ua + 3]), float(cuboid[va + 3]))
        t = 1.0 / sc
        inside = (gu >= lo[0]) & (gu <= hi[0]) & (gv >= lo[1]) & (gv <= hi[1])
        inner = (gu >= lo[0] + t) & (gu <= hi[0] - t) & (gv >= lo[1] + t) & (gv <= hi[1] - t)
        paint((inside & ~inner).float(), CUBOID)
    for kk, box in enumerate(key_boxes or []):
        inside = (gu >= box[ua]) & (gu <= box[ua + 3]) & (gv >= box[va]) & (gv <= box[va + 3])
        lit = key_lit is not None and kk < len(key_lit) and bool(key_lit[kk])
        # seen from above the keys would hide the scene: draw them translucent there
        paint(inside.float() * (0.25 if view == "top" else 0.9), KEY_HIT if lit else KEY)
    if spout_position is not None:
        for s in range(spout_position.shape[0]):
            p, d = spout_position[s].float(), spout_direction[s].float()
            a = torch.tensor([p[ua], p[va]])
            b = a + 0.06 * torch.tensor([d[ua], d[va]])
            ab = b - a
            pix = torch.stack([gu, gv], -1)
            t = (((pix - a) * ab).sum(-1) / (ab * ab).sum().clamp_min(1e-12)).clamp(0, 1)
            dist = (pix - (a + t.unsqueeze(-1) * ab)).norm(dim=-1)
            paint((0.5 - (dist - 0.012) * sc).clamp(0, 1), SPOUT)
    # balls, far to near
    if balls.numel():
        order = torch.argsort(balls[:, da], descending=True)
        for k in order.tolist():
            c = balls[k]
            r = float(ball_radius[k])
            colour = torch.tensor(ball_colours[k] if ball_colours is not None else ball_colour(k), dtype=torch.float32)
            du, dv = gu - float(c[ua]), gv - float(c[va])
            rho2 = (du * du + dv * dv) / (r * r)
            cover = (0.5 - (rho2.sqrt() - 1.0) * r * sc).clamp(0, 1)
            nz = (1.0 - rho2.clamp(max=1.0)).sqrt()
            lit = (0.35 + 0.65 * (nz * 0.8 + 0.2 * (dv / r).clamp(-1, 1) * 0.5 + 0.1)).clamp(0, 1.1)
            a = cover.unsqueeze(-1)
            img = img * (1 - a) + (colour * lit.unsqueeze(-1)).clamp(0, 255) * a
            # orientation mark: the ball's body x axis, where it faces the camera
            axis = _quat_rotate(c[3:7].float(), torch.tensor([1.0, 0.0, 0.0]))
            if float(axis[da]) <= 0.0:  # towards the camera (smaller depth is nearer)
                mu, mv = float(c[ua]) + 0.6 * r * float(axis[ua]), float(c[va]) + 0.6 * r * float(axis[va])
                dm = ((gu - mu) ** 2 + (gv - mv) ** 2).sqrt()
                paint(((0.5 - (dm - 0.18 * r) * sc).clamp(0, 1) * 0.6), (30, 30, 30))
    return img.round().clamp(0, 255).to(torch.uint8)


def render_scene_3d(sim, scene: int = 0, size: int = 480, view: str = "front") -> torch.Tensor:
    """Frame of scene ``scene`` of an :class:`~torchrl_fluid.sim.mpm3d.simulator.MPMSimulator3D`."""
    if not (isinstance(scene, int) and 0 <= scene < sim.B):
        raise ValueError(f"scene must be an int in [0, {sim.B - 1}]; got {scene!r}")
    x, _, mask = sim.particles()
    st = sim.state(grid=False)
    keep = st.ball_mask[scene]
    p = sim.params
    cub = p.cuboid[scene] if p.cuboid is not None and bool(p.cuboid_enabled[scene]) else None
    lit = (st.key_hits[scene].sum(-1) > 0).tolist() if sim.K else None
    return render_frame_3d(
        x[scene][mask[scene]],
        st.balls[scene][keep],
        st.ball_radius[scene][keep],
        tuple(float(v) for v in sim.cfg.domain),
        spout_position=st.spout_position[scene] if sim.S else None,
        spout_direction=st.spout_direction[scene] if sim.S else None,
        key_boxes=sim.cfg.key_boxes,
        key_lit=lit,
        strainer_height=sim.cfg.strainer_height,
        cuboid=cub,
        size=size,
        view=view,
        wall=sim.wall_lo[0],
        ball_colours=[ball_colour(k) for k in torch.nonzero(keep).flatten().tolist()],
        particle_spacing=sim.h,
    )
