"""The task representation of section 4.4.1: reorder the ball rows by their task labels.

Instead of appending a task vector g to the state (a combinatorial number of
g's: 2 good balls among 10 gives 45), the rows of every per-ball entry are
permuted so that the good balls come first (stable: among equals, the original
order is kept). Every task with the same composition then maps to one state
layout, and the network only has to learn that one. The mapping is neither
learnable nor differentiable (a gather), and idempotent.

:func:`reorder_by_task` is the pure function; :class:`TaskReorder` is it as a
TorchRL transform, usable on an env (root at reset, ``"next"`` at each step),
on a replay buffer, or as the first layer of a policy (``TaskReorder`` is an
``nn.Module`` with ``forward(tensordict)``, so it goes first in a
``TensorDictSequential``).
"""
from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torchrl.envs.transforms import Transform

DEFAULT_BALL_KEYS = ("balls", "ball_mask", "in_spoon", "task")


def task_order(task: torch.Tensor, threshold: float = 0.5) -> torch.Tensor:
    """The permutation (..., N) that puts rows with ``task > threshold`` first, stably."""
    good = (task > threshold).to(torch.int8)
    return torch.sort(good, dim=-1, descending=True, stable=True).indices


def reorder_by_task(td: TensorDictBase, keys: Sequence = DEFAULT_BALL_KEYS, task_key="task",
                    threshold: float = 0.5, strict: bool = True) -> TensorDictBase:
    """Permute the ball rows of ``keys`` in ``td`` (in place) so the good balls come first.

    Args:
        td: holds ``task_key`` of shape (*batch, N) and each of ``keys`` of shape
            (*batch, N, ...); the ball dim is the one right after task's batch dims.
        keys: the per-ball entries to permute (the task itself among them).
        task_key: the labels; 1.0 good, 0.0 bad (``> threshold`` counts as good).
        strict: a key of ``keys`` missing from ``td`` raises; else it is skipped.

    Returns:
        ``td``, with the rows permuted.
    """
    task = td.get(task_key, None)
    if task is None:
        raise ValueError(f"task reordering needs {task_key!r}; the tensordict holds {list(td.keys(True, True))}")
    if task.dim() < 1:
        raise ValueError(f"{task_key!r} must have shape (*batch, N); got {tuple(task.shape)}")
    perm = task_order(task, threshold)
    nd = task.dim()
    for key in keys:
        x = td.get(key, None)
        if x is None:
            if strict:
                raise ValueError(f"task reordering: key {key!r} is missing; the tensordict holds {list(td.keys(True, True))}")
            continue
        if x.dim() < nd or x.shape[:nd] != task.shape:
            raise ValueError(
                f"per-ball key {key!r} must start with the task's shape {tuple(task.shape)} (*batch, N); got {tuple(x.shape)}")
        idx = perm.reshape(*perm.shape, *([1] * (x.dim() - nd))).expand(x.shape)
        td.set(key, torch.gather(x, nd - 1, idx))
    return td


class TaskReorder(Transform):
    """Reorder every per-ball entry so the good balls come first (section 4.4.1).

    Args:
        keys: per-ball entries (default: ``"balls", "ball_mask", "in_spoon", "task"``).
        task_key: the labels.
        threshold: labels above it are good.
        strict: raise when a key is missing (default True: a typo must not pass silently).

    Specs are unchanged (a permutation). As an env transform it acts on the
    reset output and on each step's next observation; as a module
    (``forward``) on the root of the tensordict it is given.
    """

    def __init__(self, keys: Sequence = DEFAULT_BALL_KEYS, task_key="task", threshold: float = 0.5, strict: bool = True):
        keys = list(keys)
        if task_key not in keys:
            keys.append(task_key)
        super().__init__(in_keys=keys, out_keys=keys)
        self.task_key = task_key
        self.threshold = float(threshold)
        self.strict = strict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return reorder_by_task(next_tensordict, self.in_keys, self.task_key, self.threshold, self.strict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict)

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict
