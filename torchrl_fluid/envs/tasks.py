"""The task representation of section 4.4.1: the ball rows ordered by their task labels.

Instead of appending a task vector g to the state (a combinatorial number of
g's: 2 good balls among 10 gives 45), the rows of every per-ball entry are
permuted so that the good balls come first (stable: among equals, the original
order is kept). Every task with the same composition then maps to one state
layout, and the network only has to learn that one. The mapping is neither
learnable nor differentiable (a gather), and idempotent.

It lives with the envs because it is a property of their task labels and
per-ball keys: the :class:`~torchrl_fluid.transforms.TaskReorder` transform
applies it to an env or a policy, and the replay buffer's trajectory HER
(:mod:`torchrl_fluid.data`) re-applies it after relabelling.
"""
from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase

#: The per-ball entries of the benchmark envs' observations.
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
