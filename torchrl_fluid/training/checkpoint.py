"""Atomic checkpoints and the random state a resumed run needs to continue exactly.

A checkpoint is one ``torch.save`` file written to a temporary name in the
same folder, flushed to disk and then renamed over the old one
(``os.replace`` is atomic on POSIX and Windows), so a run killed mid-write
leaves the previous checkpoint intact, never a truncated one.
"""
from __future__ import annotations

import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..utils.atomic import save_atomic


def save_checkpoint(payload: dict[str, Any], path: str | Path) -> Path:
    """Write ``payload`` to ``path`` atomically; returns the path."""
    return save_atomic(payload, path)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint` (a clear error if it is missing or not one)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # a file that is not a torch checkpoint
        raise ValueError(f"{path} is not a readable checkpoint: {exc}") from exc
    if not isinstance(payload, dict) or "iteration" not in payload:
        raise ValueError(f"{path} is not a torchrl_fluid training checkpoint (no 'iteration' entry)")
    return payload


def rng_state() -> dict[str, Any]:
    """The global random states (torch, numpy, python) that drive sampling and exploration."""
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore what :func:`rng_state` captured."""
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
