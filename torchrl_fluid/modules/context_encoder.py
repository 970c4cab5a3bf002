"""The parameter (context) encoder of section 4.3: q_phi(z | b_1:T) as a product of Gaussians.

One transition tuple b = (s, a, s') maps through an MLP (Table 5: 3 x 200, ReLU)
to a diagonal Gaussian q(z | b). The first T tuples of a trajectory combine
by equation (5), q(z | b_1:T) = prod_n q(z | b_n), which for diagonal Gaussians
is again Gaussian with precision sum_n 1/sigma_n^2 and precision-weighted mean.
Because the product only adds natural parameters, further trajectories on the
same simulator accumulate by adding theirs (:class:`GaussianProduct`), which is
how z is refined at inference time. With no tuple at all, q is the prior N(0, I).
"""
from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torch import nn
from torch.distributions import Independent, Normal

from .mlp import KeyedMLP, NestedKey, key_name

MIN_VARIANCE = 1e-6


def product_of_gaussians(loc: torch.Tensor, scale: torch.Tensor, mask: torch.Tensor | None = None,
                         dim: int = -2) -> tuple[torch.Tensor, torch.Tensor]:
    """Combine diagonal Gaussians along ``dim`` (equation 5).

    Args:
        loc, scale: (..., T, D) means and standard deviations of the factors.
        mask: optional (..., T) bool; False factors are left out. A row with no
            factor gives the prior N(0, I).
        dim: the factor dim of ``loc`` (default -2).

    Returns:
        (loc, scale) of the normalised product, shape (..., D).
    """
    if loc.shape != scale.shape:
        raise ValueError(f"loc and scale must have the same shape; got {tuple(loc.shape)} and {tuple(scale.shape)}")
    precision = scale.pow(-2)
    if mask is not None:
        m = mask.to(loc.dtype).unsqueeze(-1)
        if m.shape[:-1] != loc.shape[:-1]:
            raise ValueError(f"mask must have shape {tuple(loc.shape[:-1])}; got {tuple(mask.shape)}")
        precision = precision * m
    nat1 = (precision * loc).sum(dim)
    nat2 = precision.sum(dim)
    return natural_to_moments(nat1, nat2)


def natural_to_moments(weighted_mean: torch.Tensor, precision: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(sum precision*mean, sum precision) -> (loc, scale); the prior N(0, I) where nothing was added."""
    empty = precision <= 0
    prec = torch.where(empty, torch.ones_like(precision), precision)
    loc = torch.where(empty, torch.zeros_like(weighted_mean), weighted_mean / prec)
    return loc, prec.rsqrt()


def kl_to_standard_normal(loc: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """KL(N(loc, diag scale^2) || N(0, I)), summed over the last dim (closed form)."""
    var = scale.pow(2)
    return 0.5 * (var + loc.pow(2) - 1.0 - var.log()).sum(-1)


class GaussianProduct:
    """Running natural parameters of q(z | all tuples seen so far), one row per env.

    ``add(loc, scale, mask)`` multiplies in factors; ``moments()`` gives the
    current (loc, scale); ``reset(rows)`` forgets rows (a new simulator).
    """

    def __init__(self, batch_shape: Sequence[int], dim: int, device=None):
        shape = (*batch_shape, dim)
        self.weighted_mean = torch.zeros(shape, device=device)
        self.precision = torch.zeros(shape, device=device)
        self.count = torch.zeros(tuple(batch_shape), dtype=torch.long, device=device)

    def add(self, loc: torch.Tensor, scale: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        """Multiply in one factor per row: loc, scale (*batch, D); mask (*batch,) bool."""
        if loc.shape != self.precision.shape:
            raise ValueError(f"factor must have shape {tuple(self.precision.shape)}; got {tuple(loc.shape)}")
        prec = scale.detach().pow(-2)
        if mask is not None:
            prec = prec * mask.to(prec.dtype).unsqueeze(-1)
            self.count += mask.long()
        else:
            self.count += 1
        self.weighted_mean += prec * loc.detach()
        self.precision += prec

    def reset(self, rows: torch.Tensor | None = None) -> None:
        if rows is None:
            self.weighted_mean.zero_()
            self.precision.zero_()
            self.count.zero_()
        else:
            self.weighted_mean[rows] = 0.0
            self.precision[rows] = 0.0
            self.count[rows] = 0

    def moments(self) -> tuple[torch.Tensor, torch.Tensor]:
        return natural_to_moments(self.weighted_mean, self.precision)


class ContextEncoder(nn.Module):
    """q_phi(z | s, a, s') for one tuple, and its product over the first T tuples of a trajectory.

    Args:
        obs_shapes: ordered mapping observation key -> event shape of the state
            part of a tuple (e.g. ``{"velocity_features": (64,), "spoon": (6,), "balls": (5, 6)}``).
            The tuple is (s, a, s'): these keys at the root, the action, and the
            same keys under ``"next"``.
        action_shape: event shape of the action.
        latent_dim: size of z (paper: 20).
        num_cells: hidden widths (paper, Table 5: 3 x 200).
        action_key: where the action is read.
    """

    def __init__(self, obs_shapes: dict, action_shape: Sequence[int], latent_dim: int = 20,
                 num_cells: Sequence[int] = (200, 200, 200), action_key: NestedKey = "action"):
        super().__init__()
        if latent_dim < 1:
            raise ValueError(f"latent_dim must be >= 1; got {latent_dim}")
        self.obs_keys = list(obs_shapes)
        self.action_key = action_key
        self.latent_dim = int(latent_dim)
        shapes = {("s",) + _as_tuple(k): obs_shapes[k] for k in self.obs_keys}
        shapes[("a",)] = tuple(action_shape)
        shapes.update({("s'",) + _as_tuple(k): obs_shapes[k] for k in self.obs_keys})
        self.mlp = KeyedMLP(shapes, 2 * self.latent_dim, num_cells)

    def tuple_keys(self) -> list:
        """The tensordict keys one tuple is read from."""
        return [*self.obs_keys, self.action_key, *[("next",) + _as_tuple(k) for k in self.obs_keys]]

    def tuple_params(self, context: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-tuple (loc, scale), shape (*context.batch_size, latent_dim)."""
        inputs = []
        for k in self.tuple_keys():
            x = context.get(k, None)
            if x is None:
                raise ValueError(
                    f"context tuples need key {key_name(k)!r}; the context holds "
                    f"{[key_name(x) for x in context.keys(True, True)]}")
            inputs.append(x)
        out = self.mlp(*inputs)
        loc, pre_scale = out.chunk(2, -1)
        scale = (nn.functional.softplus(pre_scale) + MIN_VARIANCE).sqrt()
        return loc, scale

    def forward(self, context: TensorDictBase, mask: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(loc, scale) of q(z | b_1:T) for a context of batch size (*B, T).

        Args:
            context: tuples, the last batch dim running over a trajectory's first T steps.
            mask: optional (*B, T) bool of valid tuples (short trajectories).
        """
        if context.batch_dims < 1:
            raise ValueError("context must have at least one batch dim (the tuples of a trajectory)")
        loc, scale = self.tuple_params(context)
        return product_of_gaussians(loc, scale, mask)

    def posterior(self, context: TensorDictBase, mask: torch.Tensor | None = None) -> Independent:
        """q(z | b_1:T) as a torch distribution (event dim: latent_dim)."""
        loc, scale = self(context, mask)
        return Independent(Normal(loc, scale), 1)


def _as_tuple(key: NestedKey) -> tuple:
    return (key,) if isinstance(key, str) else tuple(key)
