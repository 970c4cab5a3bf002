"""The task representation of section 4.4.1 as a TorchRL transform: good balls first.

:func:`~torchrl_fluid.envs.tasks.reorder_by_task` is the pure function (it
lives with the envs' task labels); :class:`TaskReorder` is it as a TorchRL
transform, usable on an env (root at reset, ``"next"`` at each step), on a
replay buffer, or as the first layer of a policy (``TaskReorder`` is an
``nn.Module`` with ``forward(tensordict)``, so it goes first in a
``TensorDictSequential``).
"""
from __future__ import annotations

from collections.abc import Sequence

from tensordict import TensorDictBase
from torchrl.envs.transforms import Transform

from ..envs.tasks import DEFAULT_BALL_KEYS, reorder_by_task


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
