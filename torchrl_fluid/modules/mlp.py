"""MLPs over several tensordict entries, with the input shapes checked by key.

Every network of the method (actor, double Q, value, parameter encoder) is an
MLP over a concatenation of flattened observation entries (velocity features,
spoon q, balls c, task, z, action). :class:`KeyedMLP` does the flatten-and-cat
itself and checks each input's trailing shape against what it was built for,
so a mismatch between an env, a buffer and a network raises an error naming
the key instead of broadcasting or training on the wrong data.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from torch import nn

NestedKey = str | tuple


def key_name(key: NestedKey) -> str:
    """A readable name for a (possibly nested) tensordict key."""
    return key if isinstance(key, str) else "/".join(key)


def make_mlp(in_features: int, out_features: int, num_cells: Sequence[int], activation=nn.ReLU) -> nn.Sequential:
    """``Linear -> act`` for each hidden width in ``num_cells``, then a last ``Linear``."""
    if in_features < 1 or out_features < 1:
        raise ValueError(f"MLP sizes must be >= 1; got in={in_features}, out={out_features}")
    layers: list[nn.Module] = []
    width = in_features
    for cells in num_cells:
        if int(cells) < 1:
            raise ValueError(f"hidden widths must be >= 1; got {list(num_cells)}")
        layers += [nn.Linear(width, int(cells)), activation()]
        width = int(cells)
    layers.append(nn.Linear(width, out_features))
    return nn.Sequential(*layers)


class KeyedMLP(nn.Module):
    """Flatten each input's event dims, concatenate in a fixed order, apply an MLP.

    Args:
        event_shapes: ordered mapping key -> event shape (the trailing dims after
            the batch dims), e.g. ``{"balls": (5, 6), "task": (5,), "z": (20,)}``.
            The order is the argument order of :meth:`forward`.
        out_features: output width.
        num_cells: hidden widths (paper, Table 5: actor/critic 3 x 300,
            parameter encoder 3 x 200).

    Inputs may be bool (masks): they are cast to float. Batch dims are free but
    must agree across inputs.
    """

    def __init__(self, event_shapes: Mapping[NestedKey, Sequence[int]], out_features: int,
                 num_cells: Sequence[int] = (300, 300, 300), activation=nn.ReLU):
        super().__init__()
        if not event_shapes:
            raise ValueError("KeyedMLP needs at least one input key")
        self.keys = list(event_shapes)
        self.event_shapes = [tuple(int(s) for s in event_shapes[k]) for k in self.keys]
        self.in_features = sum(int(torch.Size(s).numel()) for s in self.event_shapes)
        self.net = make_mlp(self.in_features, out_features, num_cells, activation)

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        if len(inputs) != len(self.keys):
            raise ValueError(f"expected {len(self.keys)} inputs {[key_name(k) for k in self.keys]}; got {len(inputs)}")
        flat = []
        batch = None
        for key, shape, x in zip(self.keys, self.event_shapes, inputs):
            nd = len(shape)
            if x.dim() < nd or tuple(x.shape[x.dim() - nd:]) != shape:
                raise ValueError(
                    f"input {key_name(key)!r} must end with shape {shape}; got {tuple(x.shape)} "
                    "(is the network built for this env's observation spec?)")
            b = x.shape[: x.dim() - nd]
            if batch is None:
                batch = b
            elif b != batch:
                raise ValueError(
                    f"input {key_name(key)!r} has batch dims {tuple(b)} but {key_name(self.keys[0])!r} has {tuple(batch)}")
            flat.append(x.reshape(*b, -1).to(torch.get_default_dtype()))
        return self.net(torch.cat(flat, -1))


def event_shapes_from_spec(spec, keys: Sequence[NestedKey], batch_ndim: int, what: str = "network") -> dict:
    """Event shapes of ``keys`` in a (Composite) spec, raising a ValueError naming any missing key."""
    out = {}
    available = None
    for k in keys:
        try:
            leaf = spec[k]
        except KeyError:
            leaf = None
        if leaf is None:
            if available is None:
                available = [key_name(x) for x in spec.keys(True, True)]
            raise ValueError(f"{what} input {key_name(k)!r} is not in the spec; available keys: {available}")
        out[k] = tuple(leaf.shape[batch_ndim:])
    return out
