"""A replay buffer of whole trajectories, with the paper's trajectory-level HER (section 4.4.2).

Why whole trajectories: the parameter encoder needs, beside each SAC tuple, the
first T tuples of the trajectory it came from (z is a property of the
simulator that produced the trajectory), and the paper's HER decides per
trajectory: relabel it with another task g', recompute every reward with the
task's pure reward function, and keep it only if its total reward rises
(Algorithm 1). TorchRL's ``HERReplayBuffer`` relabels single transitions at
sample time, which is a different algorithm.

Storage is TorchRL's: a :class:`~torchrl.data.TensorDictReplayBuffer` over a
:class:`~torchrl.data.LazyTensorStorage` whose items are trajectories of batch
``[max_length]`` (shorter ones are zero-padded, with a validity mask).
Trajectories come from ``env.rollout(...)`` (batch ``[B, K]``) or from a
``Collector(..., trajs_per_batch=n, traj_format="padded")`` batch; the
collector's ``("collector", "mask")`` is honoured.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from ..envs.tasks import DEFAULT_BALL_KEYS, reorder_by_task
from .compact import pack_trajectories, unpack_trajectories

RewardFn = Callable[[TensorDictBase, torch.Tensor], torch.Tensor]
MASK_KEY = ("collector", "mask")
TRAJ_KEY = ("collector", "traj_ids")


def _name(key) -> str:
    return key if isinstance(key, str) else "/".join(key)


def permuted_tasks(task: torch.Tensor, present: torch.Tensor | None, num: int,
                   generator: torch.Generator | None = None) -> torch.Tensor:
    """``num`` random reassignments of each trajectory's labels among its present balls.

    The composition of the task is kept (e.g. exactly 2 good balls), as the
    task representation assumes; only which balls carry which label changes.

    Args:
        task: (n, N) labels of each trajectory.
        present: (n, N) bool of occupied ball slots (absent slots keep their label), or None.
        num: relabels per trajectory.

    Returns:
        (n, num, N) candidate tasks.
    """
    n, nb = task.shape
    if present is None:
        present = torch.ones_like(task, dtype=torch.bool)
    slots = torch.arange(nb, dtype=torch.float32)
    keys = torch.rand(n, num, nb, generator=generator)
    keys = torch.where(present.unsqueeze(1), keys, 2.0 + slots)
    order = keys.argsort(-1)  # present slots shuffled, then the absent ones in index order
    src = (~present).long().argsort(dim=-1, stable=True).unsqueeze(1).expand(n, num, nb)  # present slots in index order, then absent
    labels = torch.gather(task.unsqueeze(1).expand(n, num, nb), -1, order)
    cand = torch.empty(n, num, nb, dtype=task.dtype)
    cand.scatter_(-1, src, labels)  # slot src[j] takes the label of slot order[j]
    return cand


class TrajectoryHER:
    """Relabel whole trajectories with other tasks, keeping those whose return rises (Algorithm 1).

    Args:
        reward_fn: the task's pure reward, ``reward_fn(next_td, task) -> (..., 1)``
            (e.g. ``env.reward_fn``, ``torchrl_fluid.envs.rewards.targeted_scoop_reward``).
        num_relabels: tasks g' drawn per trajectory (each accepted one is inserted).
        task_key: per-ball labels, (..., N).
        ball_keys: per-ball entries re-ordered by the task representation after
            relabelling (root and ``"next"``); ``None`` or ``()`` to skip reordering.
        present_key: occupied-slot mask used by the default task sampler.
        task_sampler: ``sampler(task (n, N), present (n, N) | None, num, generator) -> (n, num, N)``;
            default :func:`permuted_tasks`.
        reward_key: the reward entry under ``"next"``.
        generator: torch.Generator for the task draws.
    """

    def __init__(self, reward_fn: RewardFn, num_relabels: int = 4, task_key="task",
                 ball_keys: Sequence | None = DEFAULT_BALL_KEYS, present_key="ball_mask",
                 task_sampler=None, reward_key="reward", generator: torch.Generator | None = None):
        if not callable(reward_fn):
            raise ValueError("reward_fn must be callable: reward_fn(next_td, task) -> Tensor[..., 1]")
        if num_relabels < 1:
            raise ValueError(f"num_relabels must be >= 1; got {num_relabels}")
        self.reward_fn = reward_fn
        self.num_relabels = int(num_relabels)
        self.task_key = task_key
        self.ball_keys = tuple(ball_keys) if ball_keys else ()
        self.present_key = present_key
        self.task_sampler = task_sampler or permuted_tasks
        self.reward_key = reward_key
        self.generator = generator

    def relabel(self, trajs: TensorDictBase, mask: torch.Tensor) -> TensorDictBase:
        """The relabeled trajectories (n', K) whose recomputed return beats the original's.

        Args:
            trajs: (n, K) trajectories with root and ``"next"`` entries.
            mask: (n, K) bool valid steps.
        """
        n, k = trajs.batch_size
        task = trajs.get(self.task_key, None)
        if task is None:
            raise ValueError(f"HER needs the task entry {_name(self.task_key)!r} in the trajectories")
        task0 = task[:, 0]
        same = (task == task0.unsqueeze(1)).all(-1) | ~mask
        if not bool(same.all()):
            raise ValueError(f"HER relabels a trajectory's task as a whole: {_name(self.task_key)!r} must be constant "
                             "along each trajectory")
        present = trajs.get(self.present_key, None)
        present0 = None if present is None else present[:, 0].bool()
        cand = self.task_sampler(task0, present0, self.num_relabels, self.generator)
        r = cand.shape[1]
        if cand.shape != (n, r, task0.shape[-1]):
            raise ValueError(f"task_sampler must return (n, num, N) = ({n}, num, {task0.shape[-1]}); got {tuple(cand.shape)}")
        new = trajs.unsqueeze(1).expand(n, r, k).clone().reshape(n * r, k)
        g = cand.reshape(n * r, 1, -1).expand(n * r, k, cand.shape[-1]).to(task.dtype).clone()
        new.set(self.task_key, g)
        new.set(("next", self.task_key), g.clone())
        reward = self.reward_fn(new.get("next"), g)
        old_reward = trajs.get(("next", self.reward_key))
        if reward.shape != (n * r, k, *old_reward.shape[2:]):
            raise ValueError(f"reward_fn returned shape {tuple(reward.shape)}; expected {(n * r, k, *old_reward.shape[2:])} "
                             "(one reward per step, like ('next', 'reward'))")
        new.set(("next", self.reward_key), reward.to(old_reward.dtype))
        m = mask.unsqueeze(1).expand(n, r, k).reshape(n * r, k)
        new_ret = (reward.reshape(n * r, k, -1).sum(-1) * m).sum(-1)
        old_ret = (old_reward.reshape(n, k, -1).sum(-1) * mask).sum(-1).repeat_interleave(r)
        keep = new_ret > old_ret
        new = new[keep]
        if self.ball_keys and new.numel():
            reorder_by_task(new, self.ball_keys, self.task_key, strict=False)
            reorder_by_task(new.get("next"), self.ball_keys, self.task_key, strict=False)
        return new


class TrajectoryReplayBuffer:
    """Whole trajectories; samples SAC tuples together with each trajectory's first T tuples.

    Args:
        capacity: trajectories kept (FIFO beyond).
        max_length: K, the longest trajectory; shorter ones are padded.
        context_length: T, the leading tuples returned as context.
        her: a :class:`TrajectoryHER` applied at :meth:`extend`, or None.
        mask_key: validity mask of padded trajectories (created when absent).
        traj_key: where buffer-unique trajectory ids are written (every stored
            trajectory, relabeled or not, gets a fresh one).
        exclude_keys: entries dropped before storage, e.g. what the policy wrote
            while acting (``agent.transient_keys``: z, loc, scale) -- the loss
            recomputes z, a stored one would be stale.
        device: storage device.

    The first :meth:`extend` fixes the set of keys and their shapes; a later
    batch with a missing, extra or reshaped entry raises a ValueError naming it.
    """

    def __init__(self, capacity: int, max_length: int, context_length: int = 8, her: TrajectoryHER | None = None,
                 mask_key=MASK_KEY, traj_key=TRAJ_KEY, exclude_keys=(), device=None):
        if capacity < 1 or max_length < 1:
            raise ValueError(f"capacity and max_length must be >= 1; got {capacity}, {max_length}")
        if not 1 <= context_length <= max_length:
            raise ValueError(f"context_length must lie in [1, max_length={max_length}]; got {context_length}")
        self.capacity, self.max_length, self.context_length = int(capacity), int(max_length), int(context_length)
        self.her = her
        self.mask_key, self.traj_key = mask_key, traj_key
        self.exclude_keys = tuple(exclude_keys)
        self.rb = TensorDictReplayBuffer(storage=LazyTensorStorage(self.capacity, device=device or "cpu"))
        self._schema: dict | None = None
        self._next_id = 0
        self.num_inserted = 0
        self.num_relabeled = 0

    def __len__(self) -> int:
        return len(self.rb)

    # ------------------------------------------------------------------ insert
    def _check_schema(self, td: TensorDictBase) -> None:
        schema = {}
        for key in td.keys(True, True):
            key = key if isinstance(key, tuple) else (key,)
            if key in (_tuple(self.mask_key), _tuple(self.traj_key)):
                continue
            x = td.get(key)
            schema[key] = (tuple(x.shape[2:]), x.dtype)
        if self._schema is None:
            self._schema = schema
            return
        missing = sorted(_name(k) for k in set(self._schema) - set(schema))
        extra = sorted(_name(k) for k in set(schema) - set(self._schema))
        if missing or extra:
            raise ValueError(f"trajectories do not match the buffer's keys: missing {missing}, unexpected {extra}")
        for key, (shape, dtype) in schema.items():
            if (shape, dtype) != self._schema[key]:
                raise ValueError(f"entry {_name(key)!r} has per-step shape {shape} and dtype {dtype}; the buffer holds "
                                 f"{self._schema[key][0]} and {self._schema[key][1]}")

    def extend(self, trajectories: TensorDictBase) -> dict:
        """Insert complete trajectories (batch (n, K) or (K,)), then their accepted HER relabels.

        Returns:
            ``{"inserted": original count, "relabeled": HER trajectories inserted}``.
        """
        td = trajectories
        if td.batch_dims == 1:
            td = td.unsqueeze(0)
        if td.batch_dims != 2:
            raise ValueError(f"trajectories must have batch size (n, K) or (K,); got {tuple(trajectories.batch_size)}")
        if "next" not in td.keys():
            raise ValueError("trajectories need a 'next' entry (env.rollout or a Collector output)")
        n, k = td.batch_size
        if k > self.max_length:
            raise ValueError(f"trajectories of length {k} exceed max_length={self.max_length}")
        td = td.exclude(*self.exclude_keys).clone() if self.exclude_keys else td.clone()
        mask = td.get(self.mask_key, None)
        if mask is None:
            mask = torch.ones(n, k, dtype=torch.bool, device=td.device)
        else:
            mask = mask.reshape(n, k).bool()
        td.set(self.mask_key, mask)
        if k < self.max_length:
            pad = td[:, :1].expand(n, self.max_length - k).clone().zero_()
            td = torch.cat([td, pad], 1)
        mask = td.get(self.mask_key)
        keep = mask.any(-1)
        td, mask = td[keep], mask[keep]
        if not td.numel():
            return {"inserted": 0, "relabeled": 0}
        self._check_schema(td)
        batches = [td]
        relabeled = 0
        if self.her is not None:
            new = self.her.relabel(td, mask)
            relabeled = int(new.shape[0])
            if relabeled:
                batches.append(new)
        out = torch.cat(batches, 0) if len(batches) > 1 else td
        ids = torch.arange(self._next_id, self._next_id + out.shape[0], device=out.device)
        self._next_id += out.shape[0]
        out.set(self.traj_key, ids.unsqueeze(1).expand(out.batch_size).clone())
        self.rb.extend(out)
        self.num_inserted += int(td.shape[0])
        self.num_relabeled += relabeled
        return {"inserted": int(td.shape[0]), "relabeled": relabeled}

    # ------------------------------------------------------------- checkpoint
    def state_dict(self) -> dict:
        """Everything a resumed run needs, and only what is filled: the stored trajectories (packed, see
        :mod:`torchrl_fluid.data.compact`), the write cursor, ids, counters and HER's RNG.

        The preallocated capacity beyond the stored trajectories is not saved, nor what a trajectory repeats
        (next-step observations, per-episode parameters); :meth:`load_state_dict` restores it bit for bit.
        """
        her_gen = self.her.generator if self.her is not None else None
        n = len(self.rb)
        return {
            "trajectories": pack_trajectories(self.rb.storage[:n]) if n else None,
            "writer": self.rb.writer.state_dict(), "sampler": self.rb.sampler.state_dict(),
            "schema": self._schema, "next_id": self._next_id,
            "num_inserted": self.num_inserted, "num_relabeled": self.num_relabeled,
            "her_generator": her_gen.get_state() if her_gen is not None else None,
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict` into a buffer built with the same arguments.

        Also reads the earlier form, TorchRL's whole-storage ``rb`` state.
        """
        if "rb" in state:
            saved = int(state["rb"].get("_storage", {}).get("_len", 0))
            if saved > self.capacity:
                raise ValueError(f"the saved buffer holds {saved} trajectories; this buffer's capacity is {self.capacity}")
            self.rb.load_state_dict(state["rb"])
        else:
            self.rb.empty()
            if state["trajectories"] is not None:
                trajectories = unpack_trajectories(state["trajectories"])
                if trajectories.shape[0] > self.capacity or trajectories.shape[1] != self.max_length:
                    raise ValueError(f"the saved buffer holds {tuple(trajectories.shape)} (trajectories, steps); this "
                                     f"buffer takes {self.capacity} trajectories of {self.max_length} steps")
                self.rb.storage.set(torch.arange(trajectories.shape[0]), trajectories)  # at their own slots
            self.rb.writer.load_state_dict(state["writer"])
            self.rb.sampler.load_state_dict(state["sampler"])
        self._schema = state["schema"]
        self._next_id = int(state["next_id"])
        self.num_inserted = int(state["num_inserted"])
        self.num_relabeled = int(state["num_relabeled"])
        if state.get("her_generator") is not None and self.her is not None and self.her.generator is not None:
            self.her.generator.set_state(state["her_generator"])

    # ------------------------------------------------------------------ sample
    def sample(self, num_trajectories: int, steps_per_trajectory: int) -> TensorDict:
        """M trajectories: their L random valid steps and their first T tuples.

        Gathers only those steps and tuples from the storage (not the M whole trajectories first), with
        the same draws as TorchRL's ``rb.sample(M)``: the trajectories by the buffer's sampler, then the
        steps.

        Returns:
            TensorDict of batch [M] with ``"transitions"`` [M, L], ``"context"``
            [M, T] and ``"context_mask"`` [M, T] (False past a short trajectory's end); each tuple's
            ``"index"`` is its trajectory's storage slot.
        """
        if len(self) == 0:
            raise RuntimeError("the buffer is empty: extend it with trajectories first")
        if num_trajectories < 1 or steps_per_trajectory < 1:
            raise ValueError(f"num_trajectories and steps_per_trajectory must be >= 1; got "
                             f"{num_trajectories}, {steps_per_trajectory}")
        index, _ = self.rb.sampler.sample(self.rb.storage, num_trajectories)
        stored = self.rb.storage[:]  # views of the filled slots
        mask = stored.get(self.mask_key)[index]
        m = index.shape[0]
        length = mask.sum(-1, keepdim=True)
        steps = (torch.rand(m, steps_per_trajectory) * length).long().clamp_max(length - 1)
        slots = index.unsqueeze(1).expand_as(steps)
        transitions = stored[slots, steps]
        transitions.set("index", slots)
        t = self.context_length
        context = stored[index, :t]
        context.set("index", index.unsqueeze(1).expand(m, t))
        return TensorDict({
            "transitions": transitions,
            "context": context,
            "context_mask": mask[:, :t],
        }, batch_size=[m])


def _tuple(key) -> tuple:
    return (key,) if isinstance(key, str) else tuple(key)
