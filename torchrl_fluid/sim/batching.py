"""Batch bookkeeping shared by the simulators: which scenes a reset names."""
from __future__ import annotations

import torch


def scene_ids(env_ids, batch_size: int) -> list[int]:
    """Sorted scene indices from ``None`` (all), a (B,) bool mask, or a list/tensor of indices.

    Raises ValueError for a mask of the wrong length, indices outside
    ``[0, batch_size)`` or repeated indices.
    """
    if env_ids is None:
        return list(range(batch_size))
    t = torch.as_tensor(env_ids)
    if t.dtype == torch.bool:
        t = t.reshape(-1)
        if t.numel() != batch_size:
            raise ValueError(f"a bool env_ids mask must have {batch_size} entries (one per scene); got {t.numel()}")
        return torch.nonzero(t).flatten().tolist()
    if t.is_floating_point():
        raise ValueError(f"env_ids must be integer indices or a bool mask; got dtype {t.dtype}")
    t = t.reshape(-1).long()
    if t.numel() and (t.min() < 0 or t.max() >= batch_size):
        raise ValueError(f"env_ids must lie in [0, {batch_size - 1}]; got {t.tolist()}")
    if t.unique().numel() != t.numel():
        raise ValueError(f"env_ids must not repeat; got {t.tolist()}")
    return sorted(t.tolist())


class PausableScenes:
    """Mixin for batched simulators with a per-scene Taichi ``active`` flag.

    Paused scenes keep their state and cost nothing in ``step``; ``reset``
    resumes them. A :class:`~torchrl_fluid.sim.pool.SimulatorPool2D` uses it to
    keep each env scene live in exactly one simulator (its episode's
    resolution and solver).
    """

    def pause(self, env_ids) -> None:
        """Stop stepping the named scenes (``None``: all) until their next reset."""
        if not self._has_reset:
            raise RuntimeError("call reset() before pause()")
        ids = self._scene_ids(env_ids)
        if ids:
            flags = self.active.to_torch()
            flags[torch.as_tensor(ids, dtype=torch.long)] = 0
            self.active.from_torch(flags)
