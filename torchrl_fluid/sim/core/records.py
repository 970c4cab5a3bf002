"""The base of every per-scene record of tensors: scene parameters and simulator states.

Each record is a dataclass whose fields are tensors with one row per scene (or
``None`` for an optional field). What they all do with those rows (pick some
scenes, list the fields, zero the rows of diverged scenes) is written here once.
"""
from __future__ import annotations

from dataclasses import fields, replace

import torch


class TensorRecord:
    """Mixin of a dataclass of per-scene tensors (first dim = scenes; optional fields may be None)."""

    def to_dict(self) -> dict[str, torch.Tensor]:
        """The fields that are set, by name."""
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}

    def index(self, idx):
        """The same record for a subset of scenes (``idx`` indexes the first dim of every tensor)."""
        return type(self)(**{f.name: (None if getattr(self, f.name) is None else getattr(self, f.name)[idx])
                             for f in fields(self)})

    def replace(self, **changes):
        """A copy with the named fields replaced."""
        return replace(self, **changes)

    def sanitized(self, rows: torch.Tensor):
        """A copy whose float entries are zero in the scenes ``rows``, so no NaN of a diverged scene leaves."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, torch.Tensor) and v.is_floating_point():
                v = v.clone()
                v[rows] = 0.0
            out[f.name] = v
        return replace(self, **out)
