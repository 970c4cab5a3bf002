"""Boundary particles of the 2D SPH scenes (Akinci et al. 2012), sampled in torch.

Rigid surfaces act on the water through layers of boundary particles: the
tank's walls, each ball and the spoon. Each boundary particle carries a
volume-like mass ``psi = gamma * rho0 / sum_k W_bk`` (sum over the particles
of its own body), so a densely or sparsely sampled surface contributes the
same density to the water next to it. ``gamma`` calibrates that contribution
on a flat wall against the water lattice: with it a lattice at rest next to a
wall has exactly the rest density, instead of Akinci's few percent too much.

Layers sit half a particle spacing (and then whole spacings) inside each
surface, so water at rest keeps its particle centres half a spacing outside
it: the water's own surface then coincides with the body's, which is what
makes a floating ball displace the water its radius says (Archimedes).
"""
from __future__ import annotations

import math

import torch

from .kernels import cubic_w_torch, lattice_sum
from ..scene2d.spoon import spoon_local_points, spoon_sdf

_MAX_SPOON_THICKNESS = 0.06
_MAX_BALL_RADIUS = 0.1


def particle_mass(spacing: float, rho0: float = 1.0) -> float:
    """Mass making an infinite lattice of ``spacing`` read exactly the rest density (h = spacing)."""
    return rho0 / lattice_sum(spacing, spacing)


def psi_of(points: torch.Tensor, h: float, rho0: float = 1.0, gamma: float = 1.0, chunk: int = 2048) -> torch.Tensor:
    """psi = gamma * rho0 / sum_k W(|x_b - x_k|) over the given points of one body, (K, 2) -> (K,)."""
    pts = points.double()
    out = torch.empty(pts.shape[0], dtype=torch.float64)
    for a in range(0, pts.shape[0], chunk):
        d = torch.cdist(pts[a : a + chunk], pts)
        out[a : a + chunk] = cubic_w_torch(d, h).sum(-1)
    return (gamma * rho0 / out.clamp_min(1e-12)).float()


def wall_calibration(spacing: float, layers: int, rho0: float = 1.0) -> float:
    """gamma making the first water row beside a flat, ``layers``-deep wall read the rest density."""
    s = spacing
    m = particle_mass(s, rho0)
    k = torch.arange(-12, 13, dtype=torch.float64) * s
    wall = torch.stack(torch.meshgrid(k, -s / 2 - s * torch.arange(layers, dtype=torch.float64), indexing="ij"), -1).reshape(-1, 2)
    fluid = torch.stack(torch.meshgrid(k, s / 2 + s * torch.arange(4, dtype=torch.float64), indexing="ij"), -1).reshape(-1, 2)
    probe = torch.tensor([[0.0, s / 2]], dtype=torch.float64)
    fluid_part = m * cubic_w_torch(torch.cdist(probe, fluid), s).sum()
    psi = rho0 / cubic_w_torch(torch.cdist(wall, wall), s).sum(-1)
    wall_part = (psi * cubic_w_torch(torch.cdist(probe, wall), s)[0]).sum()
    return float((rho0 - fluid_part) / wall_part)


def wall_points(lo: float, hi: float, spacing: float, layers: int) -> torch.Tensor:
    """(K, 2) boundary particles of the tank: ``layers`` square rings outside the faces [lo, hi]^2."""
    s = spacing
    out = []
    for l in range(layers):
        a, b = lo - s / 2 - l * s, hi + s / 2 + l * s
        n = int(math.floor((b - a) / s + 1e-6)) + 1
        t = a + s * torch.arange(n, dtype=torch.float64)
        if b - t[-1] > 0.5 * s:  # close the ring at the far corner
            t = torch.cat([t, torch.tensor([b], dtype=torch.float64)])
        ones = torch.ones_like(t)
        out += [torch.stack([t, a * ones], -1), torch.stack([t, b * ones], -1),
                torch.stack([a * ones[1:-1], t[1:-1]], -1), torch.stack([b * ones[1:-1], t[1:-1]], -1)]
    return torch.cat(out).float()


def ring_radii(radius: float, spacing: float, layers: int) -> list[float]:
    """Radii of a ball's boundary rings: half a spacing inside its surface, then one spacing apart."""
    radii = []
    for l in range(layers):
        r = radius - spacing / 2 - l * spacing
        if r < -0.25 * spacing:
            break
        radii.append(max(r, 0.0))
        if r < 0.25 * spacing:
            break
    return radii


def ball_points(radius: float, spacing: float, layers: int) -> torch.Tensor:
    """(K, 2) body-frame boundary particles of a disc of ``radius``."""
    pts = []
    for r in ring_radii(radius, spacing, layers):
        if r < 0.25 * spacing:
            pts.append(torch.zeros(1, 2, dtype=torch.float64))
            continue
        n = max(3, int(round(2 * math.pi * r / spacing)))
        a = 2 * math.pi * torch.arange(n, dtype=torch.float64) / n
        pts.append(torch.stack([r * torch.cos(a), r * torch.sin(a)], -1))
    return torch.cat(pts).float()


def ball_capacity(spacing: float, layers: int) -> int:
    """Boundary slots per ball, enough for the largest valid radius."""
    return sum(max(3, int(round(2 * math.pi * r / spacing))) for r in ring_radii(_MAX_BALL_RADIUS, spacing, layers)) + 1


def spoon_points(shape: torch.Tensor, spacing: float, layers: int) -> torch.Tensor:
    """(K, 2) body-frame boundary particles of one spoon of ``shape`` (5,).

    Layer ``l`` is the contour at depth ``(l + 1/2) * spacing`` inside the union of
    the three capsules: lines parallel to each segment and circles round the four
    end points, minus the parts buried deeper inside a neighbouring capsule. A
    spoon thinner than the layers gets its centre line.
    """
    s = spacing
    shape = shape.double().reshape(5)
    t = float(shape[4])
    p = spoon_local_points(shape[None])[0]  # (4, 2): base-left, base-right, left-top, right-top
    segments = [(p[0], p[1]), (p[0], p[2]), (p[1], p[3])]
    pts = []
    for l in range(layers):
        depth = s / 2 + l * s
        e = t / 2 - depth
        if e < -0.3 * s:
            break
        layer = []
        for a, b in segments:
            length = float((b - a).norm())
            n = max(2, int(math.ceil(length / s)) + 1)
            tau = torch.linspace(0.0, 1.0, n, dtype=torch.float64)[:, None]
            line = a + tau * (b - a)
            if e < 0.3 * s:
                layer.append(line)
                continue
            u = (b - a) / max(length, 1e-12)
            nrm = torch.stack([-u[1], u[0]])
            layer += [line + e * nrm, line - e * nrm]
        if e >= 0.3 * s:
            n = max(4, int(math.ceil(2 * math.pi * e / s)))
            ang = 2 * math.pi * torch.arange(n, dtype=torch.float64) / n
            circle = e * torch.stack([torch.cos(ang), torch.sin(ang)], -1)
            layer += [q + circle for q in p]
        layer = torch.cat(layer)
        # drop what lies deeper inside the spoon than this layer (buried in a neighbouring capsule)
        sdf = spoon_sdf(layer[None].float(), torch.zeros(1, 3), shape[None].float())[0].double()
        layer = layer[sdf > -depth - 0.3 * s]
        pts.append(layer)
        if e < 0.3 * s:
            break
    pts = torch.cat(pts)
    # merge near-duplicates (where contours of two capsules meet)
    d = torch.cdist(pts, pts)
    close = torch.triu(d < 0.5 * s, diagonal=1).any(0)
    return pts[~close].float()


def spoon_capacity(spacing: float, layers: int) -> int:
    """Boundary slots for the largest valid spoon (width 0.5, height 0.25, |shear| + |flare| up to 2)."""
    from ..scene2d.params import VALID_RANGES

    w = VALID_RANGES["spoon_width"][1]
    h = VALID_RANGES["spoon_height"][1]
    lean = abs(VALID_RANGES["spoon_shear"][0]) + VALID_RANGES["spoon_flare"][1]
    wall = h * math.sqrt(1.0 + lean * lean)
    per_line = 2 * ((w + 2 * wall) / spacing + 6)
    per_circle = 4 * (2 * math.pi * (_MAX_SPOON_THICKNESS / 2) / spacing + 5)
    return int(layers * (per_line + per_circle)) + 16
