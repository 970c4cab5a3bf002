"""The 2D cubic-spline SPH kernel (Monaghan 1992), in Taichi and in torch.

Smoothing length ``h`` equals the particle spacing, so the support radius is
``2 h``. The solver's hot loops use the shapes at ``q = r / h`` without their
normalisations (:func:`cubic_shape`, :func:`cubic_grad_shape`) and multiply once
per particle; :func:`cubic_w` is the whole kernel. The torch twin is used at
reset and construction (boundary volumes, the particle mass, calibration), so
the same numbers enter the kernels and their set-up.
"""
import math

import taichi as ti
import torch

SIGMA_2D = 10.0 / (7.0 * math.pi)  # normalisation of the 2D cubic spline, times 1/h^2


@ti.func
def cubic_w(r, h):
    """W(r) of the 2D cubic spline with smoothing length h (support 2h)."""
    q = r / h
    w = 0.0
    if q < 1.0:
        w = 1.0 - 1.5 * q * q + 0.75 * q * q * q
    elif q < 2.0:
        w = 0.25 * (2.0 - q) ** 3
    return w * SIGMA_2D / (h * h)


@ti.func
def cubic_shape(q):
    """W at ``q = r / h`` without its normalisation ``SIGMA_2D / h^2`` (0 from q = 2 on).

    The hot loops sum the shape and multiply by the normalisation once per particle.
    """
    w = 0.0
    if q < 1.0:
        w = 1.0 - 1.5 * q * q + 0.75 * q * q * q
    elif q < 2.0:
        t = 2.0 - q
        w = 0.25 * t * t * t
    return w


@ti.func
def cubic_grad_shape(q):
    """(dW/dr) / r at ``q = r / h`` without its normalisation ``SIGMA_2D / h^4`` (0 from q = 2 on).

    Times ``x_ij`` it is grad W. Inside ``q < 1`` the division by r cancels, so the inner
    ring costs no division.
    """
    f = 0.0
    if q < 1.0:
        f = -3.0 + 2.25 * q
    elif q < 2.0:
        t = 2.0 - q
        f = -0.75 * t * t / q
    return f


def cubic_w_torch(r: torch.Tensor, h: float) -> torch.Tensor:
    """torch twin of :func:`cubic_w` (float64 in, float64 out)."""
    q = r / h
    w = torch.where(q < 1.0, 1.0 - 1.5 * q**2 + 0.75 * q**3, 0.25 * (2.0 - q).clamp_min(0.0) ** 3)
    return w * SIGMA_2D / (h * h)


def lattice_sum(h: float, spacing: float, rows: range = range(-2, 3)) -> float:
    """Sum of W over a square lattice of ``spacing`` seen from one of its points (rows = y offsets kept)."""
    k = torch.arange(-3, 4, dtype=torch.float64)
    gx, gy = torch.meshgrid(k, torch.tensor(list(rows), dtype=torch.float64), indexing="ij")
    r = spacing * torch.sqrt(gx**2 + gy**2)
    return float(cubic_w_torch(r, h).sum())
